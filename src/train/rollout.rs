//! Batched rollouts and the REINFORCE loss (Appendix A, Eq. 6; notes 4.1-4.3).
//!
//! A [`Shard`] plays its share of the update's episodes in lockstep: at every step the
//! controller is evaluated once over the agents of all its episodes (only the alive ones for a
//! feed-forward CommNet, every slot for recurrent modules), actions are sampled, the environments
//! step. After the last step the returns are formed and the loss is backpropagated through the
//! recorded tape. One shard runs per thread; their gradients are summed by the trainer.
//!
//! **Pristine slots share a column.** A recurrent slot that has never held a car sees no input,
//! sends and hears nothing and has no loss, yet its state keeps evolving from the initial value
//! (notes 3.2, point 5), and a car arriving in it inherits that state. That trajectory is the
//! same for every such slot, so by default ([`Shard::share_pristine`]) a step holds the alive and
//! once-used slots of each episode plus one representative of its untouched ones, and the state
//! is carried between steps with [`Graph::gather_cols`](crate::nn::Graph::gather_cols)
//! (the bookkeeping is `train::columns`). The
//! network's outputs on alive agents and the gradients are those of the all-slot layout (the
//! gradients up to summation order); early in the curriculum most slots are untouched, so this
//! does a fraction of the work. Recording turns it off, to show every slot.

use super::columns::SharedColumns;
use super::config::{BaselineConfig, Bptt, LossScale, Method, ReturnMode};
use super::seeds;
use crate::envs::Env;
use crate::model::{Carry, Controller, Scratch, StepBatch};
use crate::nn::{CommGraph, Tape, Var};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};

/// What a shard needs to know about the update it computes.
#[derive(Clone, Copy, Debug)]
pub struct UpdatePlan {
    pub method: Method,
    pub seed: u64,
    pub update: u64,
    /// Index of the shard's first episode in the update (for seeding).
    pub first_episode: usize,
    /// Episodes in the whole update (the loss normaliser with [`LossScale::PerEpisode`]).
    pub total_episodes: usize,
    pub alpha: f32,
    pub baseline: BaselineConfig,
    /// Current moving-average baseline value.
    pub ma_baseline: f32,
    pub returns: ReturnMode,
    pub loss_scale: LossScale,
    pub bptt: Bptt,
    /// Seeds from the evaluation stream instead of the training one; no backward pass.
    pub eval: bool,
    /// Take each head's most probable action instead of sampling (evaluation only; the code
    /// samples even at test time, notes 3.1).
    pub greedy: bool,
}

/// Per-shard totals for one update.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShardStats {
    pub episodes: usize,
    pub successes: usize,
    /// Sum over episodes of the team's total reward.
    pub reward: f64,
    /// Sum over alive (step, agent) of (R - b)^2, and their count.
    pub baseline_sq: f64,
    pub agent_steps: u64,
    /// Columns the network was evaluated on, summed over steps (alive agents, plus the dead
    /// slots a recurrent module must keep evolving).
    #[serde(default)]
    pub columns: u64,
    pub steps: u64,
    /// Sum over episodes of the steps they ran.
    pub episode_steps: u64,
    /// Sum over episodes of the mean return (for the moving-average baseline).
    pub return_sum: f64,
    pub return_count: u64,
    /// Task score summed over episodes (levers: the code's (distinct - 1)/(m - 1)).
    pub score: f64,
    pub paper_score: f64,
    /// Supervised loss summed (cross-entropy per agent).
    pub xent: f64,
    pub loss: f64,
}

impl ShardStats {
    pub fn merge(&mut self, o: &ShardStats) {
        self.episodes += o.episodes;
        self.successes += o.successes;
        self.reward += o.reward;
        self.baseline_sq += o.baseline_sq;
        self.agent_steps += o.agent_steps;
        self.columns += o.columns;
        self.steps += o.steps;
        self.episode_steps += o.episode_steps;
        self.return_sum += o.return_sum;
        self.return_count += o.return_count;
        self.score += o.score;
        self.paper_score += o.paper_score;
        self.xent += o.xent;
        self.loss += o.loss;
    }
}

/// Record of one step: where its columns are and what the network produced.
struct StepRec {
    col_start: usize,
    col_end: usize,
    /// The step's head log-probabilities are `rec_vars[lp_start..lp_start + n_heads]`, its word
    /// log-probabilities the next `n_words`.
    lp_start: usize,
    n_heads: usize,
    n_words: usize,
    baseline: Var,
    word_start: usize,
    /// Node index at the start of this step (truncated BPTT marks).
    mark: usize,
}

/// A thread's workspace: its tape, environments and buffers, all reused across updates.
pub struct Shard {
    pub tape: Tape,
    scratch: Scratch,
    pub envs: Vec<Box<dyn Env>>,
    rngs: Vec<SmallRng>,
    offsets: Vec<u32>,
    idx: Vec<u32>,
    slots: Vec<u32>,
    /// Per column, over all steps: episode, slot, action(s) chosen, alive.
    col_ep: Vec<u32>,
    col_slot: Vec<u32>,
    col_act: Vec<u32>,
    col_alive: Vec<bool>,
    col_words: Vec<u32>,
    alive_now: Vec<bool>,
    groups: Vec<std::ops::Range<usize>>,
    graph_now: CommGraph,
    graph_prev: CommGraph,
    prev_words: Vec<u32>,
    actions: Vec<usize>,
    /// rewards[(e * T + t) * J + j]
    rewards: Vec<f32>,
    step_rewards: Vec<f32>,
    terminal: Vec<f32>,
    targets: Vec<u32>,
    weights: Vec<f32>,
    targets_f: Vec<f32>,
    wb: Vec<f32>,
    recs: Vec<StepRec>,
    rec_vars: Vec<Var>,
    done: Vec<bool>,
    togo: Vec<f32>,
    bvals: Vec<f32>,
    loss_nodes: Vec<Var>,
    loss_ranges: Vec<(usize, usize)>,
    seeds: Vec<Var>,
    /// Truncated BPTT's passes: each chunk's range of `seeds` and the lowest node it reaches.
    passes: Vec<(std::ops::Range<usize>, usize)>,
    /// Forced actions (step, episode, slot, head-0 action) applied after sampling: "take the
    /// wheel". Sampling still draws as usual, so everything else in the episode stays the same
    /// as without the override up to that step.
    pub overrides: Vec<(usize, usize, usize, u32)>,
    /// Let untouched recurrent slots share one column per episode (see the module docs). On by
    /// default; off when every slot's state is wanted (recordings).
    pub share_pristine: bool,
    shared: SharedColumns,
}

impl Shard {
    pub fn new(envs: Vec<Box<dyn Env>>) -> Self {
        let n = envs.len();
        Self {
            tape: Tape::new(),
            scratch: Scratch::default(),
            envs,
            rngs: (0..n).map(|_| SmallRng::seed_from_u64(0)).collect(),
            offsets: Vec::new(),
            idx: Vec::new(),
            slots: Vec::new(),
            col_ep: Vec::new(),
            col_slot: Vec::new(),
            col_act: Vec::new(),
            col_alive: Vec::new(),
            col_words: Vec::new(),
            alive_now: Vec::new(),
            groups: Vec::new(),
            graph_now: CommGraph::default(),
            graph_prev: CommGraph::default(),
            prev_words: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            step_rewards: Vec::new(),
            terminal: Vec::new(),
            targets: Vec::new(),
            weights: Vec::new(),
            targets_f: Vec::new(),
            wb: Vec::new(),
            recs: Vec::new(),
            rec_vars: Vec::new(),
            done: Vec::new(),
            togo: Vec::new(),
            bvals: Vec::new(),
            loss_nodes: Vec::new(),
            loss_ranges: Vec::new(),
            seeds: Vec::new(),
            passes: Vec::new(),
            overrides: Vec::new(),
            share_pristine: true,
            shared: SharedColumns::default(),
        }
    }

    /// Rewards of every slot of episode `e` at step `t` of the last run.
    pub fn step_rewards(&self, e: usize, t: usize) -> &[f32] {
        let j = self.envs.first().map_or(0, |x| x.spec().n_slots);
        let tm = self.envs.first().map_or(0, |x| x.spec().max_steps);
        let base = (e * tm + t) * j;
        &self.rewards[base..base + j]
    }

    /// Terminal rewards of episode `e` in the last run.
    pub fn terminal(&self, e: usize) -> &[f32] {
        let j = self.envs.first().map_or(0, |x| x.spec().n_slots);
        &self.terminal[e * j..(e + 1) * j]
    }

    /// Play this shard's episodes and, unless evaluating, backpropagate the loss into
    /// `self.tape`'s parameter gradients (which the caller zeroes).
    pub fn run(
        &mut self,
        model: &Controller,
        plan: &UpdatePlan,
        observer: &mut dyn FnMut(StepView<'_, '_>),
    ) -> ShardStats {
        crate::nn::tensor::flush_denormals();
        let n_ep = self.envs.len();
        if n_ep == 0 {
            return ShardStats::default();
        }
        let spec = self.envs[0].spec().clone();
        let (j_slots, t_max, n_heads) = (spec.n_slots, spec.max_steps, spec.action_heads.len());
        let stream = if plan.eval {
            seeds::EVAL
        } else {
            seeds::EPISODE
        };
        for (e, env) in self.envs.iter_mut().enumerate() {
            let ge = (plan.first_episode + e) as u64;
            env.reset(seeds::derive(plan.seed, stream, plan.update, ge));
            self.rngs[e] = SmallRng::seed_from_u64(seeds::derive(
                plan.seed,
                seeds::ACTIONS + stream * 16,
                plan.update,
                ge,
            ));
        }
        let all_slots = model.needs_all_slots();
        let delayed = model.comm_is_delayed();
        let range = model.spec.cfg.comm_range;
        // Only where the columns are free to move: not the fully-connected baseline (fixed slot
        // order) nor discrete words (carried per slot).
        let share = self.share_pristine
            && all_slots
            && delayed
            && matches!(
                model.spec.cfg.kind,
                crate::model::ModelKind::CommNet | crate::model::ModelKind::Independent
            );
        self.shared.reset(n_ep, j_slots);
        for v in [
            &mut self.col_ep,
            &mut self.col_slot,
            &mut self.col_act,
            &mut self.col_words,
        ] {
            v.clear();
        }
        self.col_alive.clear();
        self.recs.clear();
        self.rewards.clear();
        self.rewards.resize(n_ep * t_max * j_slots, 0.0);
        self.graph_prev.clear();
        for _ in 0..n_ep * j_slots {
            self.graph_prev.finish_receiver(true);
        }
        self.prev_words.clear();
        self.prev_words.resize(n_ep * j_slots, 0);
        self.step_rewards.resize(j_slots, 0.0);
        self.actions.resize(j_slots * n_heads, 0);
        let mut stats = ShardStats {
            episodes: n_ep,
            ..Default::default()
        };
        let mut g = self.tape.graph(&model.params);
        let mut carry = Carry::default();
        self.done.clear();
        self.done.resize(n_ep, false);
        self.rec_vars.clear();
        for t in 0..t_max {
            // 1. Columns and observations.
            self.offsets.clear();
            self.offsets.push(0);
            self.idx.clear();
            self.slots.clear();
            self.alive_now.clear();
            self.groups.clear();
            let col_start = self.col_ep.len();
            self.shared.begin_step();
            for (e, env) in self.envs.iter().enumerate() {
                let gstart = self.slots.len();
                self.shared.begin_episode();
                for j in 0..j_slots {
                    let alive = !self.done[e] && env.active(j);
                    if !alive && !all_slots {
                        continue;
                    }
                    if share && !self.shared.admit(e, j, alive) {
                        continue;
                    }
                    if alive {
                        env.observe(j, &mut self.idx);
                    }
                    self.offsets.push(self.idx.len() as u32);
                    self.slots.push(j as u32);
                    self.alive_now.push(alive);
                    self.col_ep.push(e as u32);
                    self.col_slot.push(j as u32);
                    self.col_alive.push(alive);
                }
                self.groups.push(gstart..self.slots.len());
            }
            let n_cols = self.slots.len();
            stats.agent_steps += self.alive_now.iter().filter(|&&a| a).count() as u64;
            stats.columns += n_cols as u64;
            // 2. This step's communication graph: the alive agents of the same episode, within
            // range when local (Chebyshev distance, notes 3.2). Recurrent modules hear last
            // step's instead (built in 5.), renumbered here when the columns moved.
            if !delayed {
                let (col_ep, col_slot) = (&self.col_ep[col_start..], &self.col_slot[col_start..]);
                build_graph(
                    &mut self.graph_now,
                    &self.groups,
                    &self.alive_now,
                    range,
                    |c| self.envs[col_ep[c] as usize].position(col_slot[c] as usize),
                );
            }
            let mark = g.mark();
            if share {
                self.shared.carry_over(
                    t,
                    &mut g,
                    &mut carry,
                    &mut self.graph_prev,
                    &self.col_ep[col_start..],
                    &self.col_slot[col_start..],
                );
            }
            let graph = if delayed {
                &self.graph_prev
            } else {
                &self.graph_now
            };
            let batch = StepBatch {
                offsets: &self.offsets,
                idx: &self.idx,
                slots: &self.slots,
                graph,
                episodes: n_ep,
            };
            let col_ep = &self.col_ep[col_start..];
            let rngs = &mut self.rngs;
            let mut sample =
                |c: usize, lp: &[f32]| sample_log_probs(&mut rngs[col_ep[c] as usize], lp) as u32;
            let prev_words = if delayed && model.spec.cfg.kind == crate::model::ModelKind::Discrete
            {
                Some(&self.prev_words[..])
            } else {
                None
            };
            let out = model.step(
                &mut g,
                &batch,
                carry,
                prev_words,
                &mut self.scratch,
                &mut sample,
            );
            // 3. Sample actions per column (the code samples, even at test time, notes 3.1).
            self.col_act
                .resize(self.col_act.len() + n_cols * n_heads, 0);
            let act_base = col_start * n_heads;
            for (h, &lp) in out.log_probs.iter().enumerate() {
                let m = g.value(lp);
                let k = m.nrows();
                for c in 0..n_cols {
                    let e = self.col_ep[col_start + c] as usize;
                    let col = &m.as_slice()[c * k..(c + 1) * k];
                    // Dead slots draw nothing, so the episode's random stream does not depend
                    // on which dead slots the step holds (an action there is never applied).
                    let a = if !self.alive_now[c] {
                        0
                    } else if plan.greedy {
                        argmax(col)
                    } else {
                        sample_log_probs(&mut self.rngs[e], col)
                    };
                    self.col_act[act_base + c * n_heads + h] = a as u32;
                }
            }
            for &(ot, oe, os, oa) in &self.overrides {
                if ot == t {
                    for c in 0..n_cols {
                        if self.col_ep[col_start + c] as usize == oe
                            && self.col_slot[col_start + c] as usize == os
                        {
                            self.col_act[act_base + c * n_heads] = oa;
                        }
                    }
                }
            }
            let word_start = self.col_words.len();
            for w in &out.words {
                self.col_words.extend_from_slice(&w.words);
            }
            if delayed && let Some(w) = out.words.last() {
                self.prev_words.copy_from_slice(&w.words);
            }
            observer(StepView {
                t,
                col_ep: &self.col_ep[col_start..],
                col_slot: &self.col_slot[col_start..],
                alive: &self.alive_now,
                actions: &self.col_act[act_base..],
                graph: &g,
                out: &out,
                envs: &self.envs,
                heard: if delayed {
                    &self.graph_prev
                } else {
                    &self.graph_now
                },
            });
            let lp_start = self.rec_vars.len();
            self.rec_vars.extend_from_slice(&out.log_probs);
            self.rec_vars.extend(out.words.iter().map(|w| w.log_probs));
            self.recs.push(StepRec {
                col_start,
                col_end: col_start + n_cols,
                lp_start,
                n_heads: out.log_probs.len(),
                n_words: out.words.len(),
                baseline: out.baseline,
                word_start,
                mark,
            });
            carry = out.carry;
            self.scratch.recycle(out);
            // 4. Step the environments.
            let mut c = 0;
            for (e, env) in self.envs.iter_mut().enumerate() {
                if self.done[e] {
                    c += self.groups[e].len();
                    continue;
                }
                self.actions.iter_mut().for_each(|a| *a = 0);
                for _ in self.groups[e].clone() {
                    let j = self.col_slot[col_start + c] as usize;
                    for h in 0..n_heads {
                        self.actions[j * n_heads + h] =
                            self.col_act[act_base + c * n_heads + h] as usize;
                    }
                    c += 1;
                }
                self.step_rewards.iter_mut().for_each(|r| *r = 0.0);
                let finished = env.step(&self.actions, &mut self.step_rewards);
                let base = (e * t_max + t) * j_slots;
                self.rewards[base..base + j_slots].copy_from_slice(&self.step_rewards);
                if finished {
                    self.done[e] = true;
                }
            }
            stats.steps += 1;
            // 5. The graph the recurrent modules hear next step: this step's activity, the
            // positions after the update (notes 3.2, 4.1 step 5).
            if delayed {
                let (col_ep, col_slot) = (&self.col_ep[col_start..], &self.col_slot[col_start..]);
                build_graph(
                    &mut self.graph_prev,
                    &self.groups,
                    &self.alive_now,
                    range,
                    |c| self.envs[col_ep[c] as usize].position(col_slot[c] as usize),
                );
            }
            if self.done.iter().all(|&d| d) {
                break;
            }
        }
        let steps_run = self.recs.len();
        stats.episode_steps = (steps_run * n_ep) as u64;
        // Terminal rewards, successes and scores.
        self.terminal.resize(n_ep * j_slots, 0.0);
        for (e, env) in self.envs.iter().enumerate() {
            env.terminal_rewards(&mut self.terminal[e * j_slots..(e + 1) * j_slots]);
            stats.successes += env.success() as usize;
            stats.score += env.score();
            stats.paper_score += env.paper_score();
            let total: f32 = self.rewards[e * t_max * j_slots..(e + 1) * t_max * j_slots]
                .iter()
                .sum::<f32>()
                + self.terminal[e * j_slots..(e + 1) * j_slots]
                    .iter()
                    .sum::<f32>();
            stats.reward += total as f64;
        }
        if plan.method == Method::Supervised {
            return supervised_loss(
                &mut g,
                &self.envs,
                &self.recs[0],
                &self.rec_vars,
                &mut self.targets,
                &mut self.weights,
                plan,
                stats,
            );
        }
        // Returns: R_t(e, j) = team reward-to-go from t, averaged over the N_max slots (code) or
        // summed (paper), times the agent's activity at t (notes 4.2).
        let norm = match plan.loss_scale {
            LossScale::PerEpisode => plan.total_episodes as f32,
            LossScale::Sum => 1.0,
        };
        self.togo.clear();
        for e in 0..n_ep {
            self.togo
                .push(self.terminal[e * j_slots..(e + 1) * j_slots].iter().sum());
        }
        let team_scale = match plan.returns {
            ReturnMode::SlotMean => 1.0 / j_slots as f32,
            ReturnMode::TeamSum => 1.0,
        };
        self.loss_nodes.clear();
        self.loss_ranges.clear();
        self.loss_ranges.resize(steps_run, (0, 0));
        for t in (0..steps_run).rev() {
            for e in 0..n_ep {
                let base = (e * t_max + t) * j_slots;
                self.togo[e] += self.rewards[base..base + j_slots].iter().sum::<f32>();
            }
            let rec = &self.recs[t];
            let n_cols = rec.col_end - rec.col_start;
            self.bvals.clear();
            self.bvals
                .extend_from_slice(g.value(rec.baseline).as_slice());
            self.weights.clear();
            self.targets_f.clear();
            self.wb.clear();
            for c in 0..n_cols {
                let col = rec.col_start + c;
                let alive = self.col_alive[col];
                let e = self.col_ep[col] as usize;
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
            if plan.eval {
                continue;
            }
            let n_heads = rec.n_heads;
            let start_nodes = self.loss_nodes.len();
            for h in 0..rec.n_heads {
                let lp = self.rec_vars[rec.lp_start + h];
                self.targets.clear();
                self.targets
                    .extend((0..n_cols).map(|c| self.col_act[(rec.col_start + c) * n_heads + h]));
                let chosen = g.gather(lp, &self.targets);
                self.loss_nodes.push(g.weighted_sum(chosen, &self.weights));
            }
            for k in 0..rec.n_words {
                let wlp = self.rec_vars[rec.lp_start + rec.n_heads + k];
                let s = rec.word_start + k * n_cols;
                let chosen = g.gather(wlp, &self.col_words[s..s + n_cols]);
                self.loss_nodes.push(g.weighted_sum(chosen, &self.weights));
            }
            if plan.baseline == BaselineConfig::Learned {
                self.loss_nodes
                    .push(g.sq_err(rec.baseline, &self.targets_f, &self.wb));
            }
            self.loss_ranges[t] = (start_nodes, self.loss_nodes.len());
        }
        if plan.eval {
            return stats;
        }
        for n in &self.loss_nodes {
            stats.loss += g.value(*n)[(0, 0)] as f64;
        }
        match plan.bptt {
            Bptt::Truncated { window, chunk } if model.comm_is_delayed() && chunk > 0 => {
                // Chunks of `chunk` steps from the end; each chunk's losses flow back through at
                // most `window` steps before its end (notes 4.3).
                // The windows overlap, so each parameter product is formed once from the summed
                // gradients of all windows instead of once per window (exact by linearity).
                // All chunks' passes run in one sweep down the tape (`backward_passes`), the
                // same as one pass after another, latest chunk first.
                g.set_defer_param_grads(true);
                self.seeds.clear();
                self.passes.clear();
                let mut end = steps_run;
                while end > 0 {
                    let start = end.saturating_sub(chunk);
                    let first = self.seeds.len();
                    for t in start..end {
                        let (a, b) = self.loss_ranges[t];
                        self.seeds.extend_from_slice(&self.loss_nodes[a..b]);
                    }
                    let lowest = self.recs[window_floor(end, window)].mark;
                    self.passes.push((first..self.seeds.len(), lowest));
                    end = start;
                }
                g.backward_passes(&self.seeds, &self.passes);
                g.flush_param_grads();
                g.set_defer_param_grads(false);
            }
            _ => g.backward_from(&self.loss_nodes, 0),
        }
        stats
    }
}

/// The first step (0-based) a truncated-BPTT pass visits for the chunk of losses ending before
/// step `end` (0-based, exclusive): the code's loop runs from the chunk's last step `end - 1`
/// down to `window` steps before it (`t_end = t_game - unroll` in `train.lua`, notes 4.3: "40
/// down to 30"), `window + 1` steps in all, so the chunk's losses get `window - chunk + 1` to
/// `window` steps of history.
fn window_floor(end: usize, window: usize) -> usize {
    end.saturating_sub(window + 1)
}

/// Cross-entropy against the task's targets (levers: ranks), averaged over every agent of the
/// update (ClassNLL, notes 4.7).
#[allow(clippy::too_many_arguments)]
fn supervised_loss(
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

/// What an observer (recorder, live view) sees at each step, before the environments move.
pub struct StepView<'a, 'g> {
    pub t: usize,
    pub col_ep: &'a [u32],
    pub col_slot: &'a [u32],
    pub alive: &'a [bool],
    /// Chosen actions, `n_heads` per column.
    pub actions: &'a [u32],
    pub graph: &'a crate::nn::Graph<'g>,
    pub out: &'a crate::model::StepOutput,
    pub envs: &'a [Box<dyn Env>],
    /// Who each column heard at this step (column indices of this step).
    pub heard: &'a CommGraph,
}

/// Build the communication graph over columns: receivers hear the other alive columns of their
/// episode, within Chebyshev distance `range` when given; weights 1/|N(j)| (Eq. 2 / Eq. 3).
pub fn build_graph(
    graph: &mut CommGraph,
    groups: &[std::ops::Range<usize>],
    alive: &[bool],
    range: Option<u32>,
    pos: impl Fn(usize) -> Option<(i32, i32)>,
) {
    match range {
        None => graph.broadcast(groups, alive),
        Some(r) => {
            graph.clear();
            for gr in groups {
                for rc in gr.clone() {
                    if alive[rc] {
                        let pr = pos(rc);
                        for s in gr.clone() {
                            if s == rc || !alive[s] {
                                continue;
                            }
                            let near = match (pr, pos(s)) {
                                (Some((y1, x1)), Some((y2, x2))) => {
                                    (y1 - y2).abs().max((x1 - x2).abs()) <= r as i32
                                }
                                _ => true,
                            };
                            if near {
                                graph.push_sender(s, 0.0);
                            }
                        }
                    }
                    graph.finish_receiver(true);
                }
            }
        }
    }
}

/// Index of the largest value (the first one on ties).
pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// Draw an index from a column of log-probabilities.
pub fn sample_log_probs(rng: &mut SmallRng, lp: &[f32]) -> usize {
    let u: f32 = rng.random::<f32>();
    let mut acc = 0.0f32;
    for (i, &l) in lp.iter().enumerate() {
        acc += l.exp();
        if u < acc {
            return i;
        }
    }
    lp.len() - 1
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
        // Full chunks away from the start get 7..=10 steps of history, as the notes say.
        let full: Vec<usize> = history[..28].to_vec();
        assert_eq!(*full.iter().min().unwrap(), 7);
        assert_eq!(*full.iter().max().unwrap(), 10);
    }
}
