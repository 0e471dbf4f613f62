//! Steps 4 and 5 of a rollout (Appendix A, Eq. 6): the returns, the REINFORCE loss with its
//! baseline, and its backpropagation, whole or in truncated windows (original-code §5.3); and the
//! supervised loss of the lever task.

use super::{Dims, ShardStats, StepRec, Trajectory, UpdatePlan};
use crate::envs::Env;
use crate::model::Controller;
use crate::nn::Var;
use crate::train::config::{BaselineConfig, Bptt, LossScale, ReturnMode};

/// Step 4's buffers: returns, baselines and the REINFORCE loss's nodes (Eq. 6).
#[derive(Default)]
pub(super) struct LossTerms {
    togo: Vec<f32>,
    bvals: Vec<f32>,
    pub(super) weights: Vec<f32>,
    pub(super) targets: Vec<u32>,
    targets_f: Vec<f32>,
    wb: Vec<f32>,
    pub(super) nodes: Vec<Var>,
    /// Each step's range of `nodes`.
    ranges: Vec<(usize, usize)>,
}

/// Step 5's buffers: truncated BPTT's passes, each chunk's range of `seeds` and the lowest
/// node it reaches.
#[derive(Default)]
pub(super) struct Passes {
    seeds: Vec<Var>,
    passes: Vec<(std::ops::Range<usize>, usize)>,
}

impl LossTerms {
    /// Step 4, Eq. 6 from the last step back: the return R_t(e, j) = the team's reward-to-go
    /// from t, averaged over the N_max slots (code) or summed (paper), times the agent's
    /// activity at t (original-code §5.2); then per step the REINFORCE terms `(b - R) log pi(a)` of
    /// every head and word, with b held constant, and the baseline's `alpha (R - b)^2`.
    /// Evaluation forms the returns' statistics only.
    pub(super) fn build(
        &mut self,
        g: &mut crate::nn::Graph<'_>,
        traj: &Trajectory,
        plan: &UpdatePlan,
        d: Dims,
        stats: &mut ShardStats,
    ) {
        let (n_ep, j_slots, t_max) = (d.n_ep, d.j_slots, d.t_max);
        let steps_run = traj.recs.len();
        let norm = match plan.loss_scale {
            LossScale::PerEpisode => plan.total_episodes as f32,
            LossScale::Sum => 1.0,
        };
        self.togo.clear();
        for e in 0..n_ep {
            self.togo
                .push(traj.terminal[e * j_slots..(e + 1) * j_slots].iter().sum());
        }
        let team_scale = match plan.returns {
            ReturnMode::SlotMean => 1.0 / j_slots as f32,
            ReturnMode::TeamSum => 1.0,
        };
        self.nodes.clear();
        self.ranges.clear();
        self.ranges.resize(steps_run, (0, 0));
        for t in (0..steps_run).rev() {
            for e in 0..n_ep {
                let base = (e * t_max + t) * j_slots;
                self.togo[e] += traj.rewards[base..base + j_slots].iter().sum::<f32>();
            }
            let rec = &traj.recs[t];
            self.step_weights(g, traj, rec, plan, (norm, team_scale), stats);
            if plan.eval {
                continue;
            }
            let start = self.nodes.len();
            self.step_terms(g, traj, rec, plan);
            self.ranges[t] = (start, self.nodes.len());
        }
    }

    /// One step's per-column weights: `(b - R) / norm` on each log-probability (0 for dead
    /// columns), R the baseline's target, and the baseline loss's weight `alpha / norm`.
    fn step_weights(
        &mut self,
        g: &crate::nn::Graph<'_>,
        traj: &Trajectory,
        rec: &StepRec,
        plan: &UpdatePlan,
        (norm, team_scale): (f32, f32),
        stats: &mut ShardStats,
    ) {
        let n_cols = rec.col_end - rec.col_start;
        self.bvals.clear();
        self.bvals
            .extend_from_slice(g.value(rec.baseline).as_slice());
        self.weights.clear();
        self.targets_f.clear();
        self.wb.clear();
        for c in 0..n_cols {
            let col = rec.col_start + c;
            let alive = traj.col_alive[col];
            let e = traj.col_ep[col] as usize;
            let r = self.togo[e] * team_scale;
            let b = match plan.baseline {
                BaselineConfig::Learned => self.bvals[c],
                BaselineConfig::MovingAverage { .. } => plan.ma_baseline,
            };
            if alive {
                stats.baseline_sq += ((r - b) as f64).powi(2);
                stats.return_sum += r as f64;
                stats.return_count += 1;
            }
            let m = if alive { 1.0 } else { 0.0 };
            // d loss / d log pi(a) = (b - R) / norm: REINFORCE with b held constant.
            self.weights.push(m * (b - r) / norm);
            self.targets_f.push(r);
            self.wb.push(m * plan.alpha / norm);
        }
    }

    /// One step's loss nodes: each head's, each word's and the gate's chosen log-probabilities weighted
    /// by [`Self::step_weights`], and the learned baseline's squared error.
    fn step_terms(
        &mut self,
        g: &mut crate::nn::Graph<'_>,
        traj: &Trajectory,
        rec: &StepRec,
        plan: &UpdatePlan,
    ) {
        let n_cols = rec.col_end - rec.col_start;
        let n_heads = rec.n_heads;
        for h in 0..rec.n_heads {
            let lp = traj.rec_vars[rec.lp_start + h];
            self.targets.clear();
            self.targets
                .extend((0..n_cols).map(|c| traj.col_act[(rec.col_start + c) * n_heads + h]));
            let chosen = g.gather(lp, &self.targets);
            self.nodes.push(g.weighted_sum(chosen, &self.weights));
        }
        for k in 0..rec.n_words {
            let wlp = traj.rec_vars[rec.lp_start + rec.n_heads + k];
            let s = rec.word_start + k * n_cols;
            let chosen = g.gather(wlp, &traj.col_words[s..s + n_cols]);
            self.nodes.push(g.weighted_sum(chosen, &self.weights));
        }
        // The communication gate is an action like the others: its drawn choice's
        // log-probability, weighted by the same (b - R).
        if let Some(glp) = rec.gate {
            let chosen = g.gather(glp, traj.gate.actions(rec.col_start, rec.col_end));
            self.nodes.push(g.weighted_sum(chosen, &self.weights));
        }
        if plan.baseline == BaselineConfig::Learned {
            self.nodes
                .push(g.sq_err(rec.baseline, &self.targets_f, &self.wb));
        }
    }
}

/// Step 5: backpropagate the loss, through the whole episode, or for recurrent modules under
/// truncated BPTT in chunks of `chunk` steps from the end, each chunk's losses flowing back
/// through at most `window` steps before its end (original-code §5.3).
pub(super) fn backward(
    g: &mut crate::nn::Graph<'_>,
    model: &Controller,
    plan: &UpdatePlan,
    traj: &Trajectory,
    loss: &LossTerms,
    p: &mut Passes,
) {
    match plan.bptt {
        Bptt::Truncated { window, chunk } if model.comm_is_delayed() && chunk > 0 => {
            // The windows overlap, so each parameter product is formed once from the summed
            // gradients of all windows instead of once per window (exact by linearity).
            // All chunks' passes run in one sweep down the tape (`backward_passes`), the
            // same as one pass after another, latest chunk first.
            g.set_defer_param_grads(true);
            p.seeds.clear();
            p.passes.clear();
            let mut end = traj.recs.len();
            while end > 0 {
                let start = end.saturating_sub(chunk);
                let first = p.seeds.len();
                for t in start..end {
                    let (a, b) = loss.ranges[t];
                    p.seeds.extend_from_slice(&loss.nodes[a..b]);
                }
                let lowest = traj.recs[window_floor(end, window)].mark;
                p.passes.push((first..p.seeds.len(), lowest));
                end = start;
            }
            g.backward_passes(&p.seeds, &p.passes);
            g.flush_param_grads();
            g.set_defer_param_grads(false);
        }
        _ => g.backward_from(&loss.nodes, 0),
    }
}

/// The first step (0-based) a truncated-BPTT pass visits for the chunk of losses ending before
/// step `end` (0-based, exclusive): the code's loop runs from the chunk's last step `end - 1`
/// down to `window` steps before it (`t_end = t_game - unroll` in `train.lua`, original-code §5.3: "40
/// down to 30"), `window + 1` steps in all, so the chunk's losses get `window - chunk + 1` to
/// `window` steps of history.
fn window_floor(end: usize, window: usize) -> usize {
    end.saturating_sub(window + 1)
}

/// Cross-entropy against the task's targets (levers: ranks), averaged over every agent of the
/// update (ClassNLL, original-code §5.7).
#[allow(clippy::too_many_arguments)]
pub(super) fn supervised_loss(
    g: &mut crate::nn::Graph<'_>,
    envs: &[Box<dyn Env>],
    rec: &StepRec,
    rec_vars: &[Var],
    targets: &mut Vec<u32>,
    weights: &mut Vec<f32>,
    plan: &UpdatePlan,
    mut stats: ShardStats,
) -> ShardStats {
    let n_cols = rec.col_end - rec.col_start;
    let j_slots = envs[0].spec().n_slots;
    targets.clear();
    let mut t = Vec::new();
    for env in envs {
        assert!(
            env.supervised_targets(&mut t),
            "this task has no supervised targets"
        );
        targets.extend_from_slice(&t);
    }
    assert_eq!(
        targets.len(),
        n_cols,
        "supervised training needs every slot alive"
    );
    let total_agents = (plan.total_episodes * j_slots) as f32;
    let chosen = g.gather(rec_vars[rec.lp_start], targets);
    stats.xent = -g.value(chosen).iter().map(|&v| v as f64).sum::<f64>();
    if plan.eval {
        return stats;
    }
    weights.clear();
    weights.resize(n_cols, -1.0 / total_agents);
    let loss = g.weighted_sum(chosen, weights);
    stats.loss = g.value(loss)[(0, 0)] as f64;
    g.backward(loss);
    stats
}

#[cfg(test)]
mod tests {
    use super::window_floor;

    /// Notes 4.3 with `--unroll 10 --unroll_freq 4` over 40 steps: the chunk of steps 37-40
    /// (1-based) is backpropagated from 40 down to 30, so its losses see 7 to 10 earlier
    /// steps; the first chunk stops at step 1.
    #[test]
    fn truncated_windows_reach_back_as_far_as_the_code() {
        // 0-based: the chunk 36..40 starts its pass at step 39 and stops at step 29.
        assert_eq!(window_floor(40, 10), 29);
        let (window, chunk) = (10, 4);
        let mut end = 40usize;
        let mut history = Vec::new();
        while end > 0 {
            let start = end.saturating_sub(chunk);
            let floor = window_floor(end, window);
            history.extend((start..end).map(|t| t - floor));
            end = start;
        }
        assert_eq!(window_floor(4, 10), 0);
        // Full chunks away from the start get 7..=10 steps of history, as the code does (original-code §5.3).
        let full: Vec<usize> = history[..28].to_vec();
        assert_eq!(*full.iter().min().unwrap(), 7);
        assert_eq!(*full.iter().max().unwrap(), 10);
    }
}
