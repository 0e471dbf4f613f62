//! Batched rollouts and the REINFORCE loss (Appendix A, Eq. 6; original-code §5.1-§5.3).
//!
//! A [`Shard`] plays its share of the update's episodes in lockstep: at every step the
//! controller is evaluated once over the agents of all its episodes (only the alive ones for a
//! feed-forward CommNet, every slot for recurrent modules), actions are sampled, the environments
//! step. After the last step the returns are formed and the loss is backpropagated through the
//! recorded tape. One shard runs per thread; their gradients are summed by the trainer.
//!
//! **Pristine slots share a column.** A recurrent slot that has never held a car sees no input,
//! sends and hears nothing and has no loss, yet its state keeps evolving from the initial value
//! (original-code §4.3), and a car arriving in it inherits that state. That trajectory is the
//! same for every such slot, so by default ([`Shard::share_pristine`]) a step holds the alive and
//! once-used slots of each episode plus one representative of its untouched ones, and the state
//! is carried between steps with [`Graph::gather_cols`](crate::nn::Graph::gather_cols)
//! (the bookkeeping is `train::columns`). The
//! network's outputs on alive agents and the gradients are those of the all-slot layout (the
//! gradients up to summation order); early in the curriculum most slots are untouched, so this
//! does a fraction of the work. Recording turns it off, to show every slot.

mod gate;
mod loss;

use super::columns::SharedColumns;
use super::config::{BaselineConfig, Bptt, LossScale, Method, ReturnMode};
use super::seeds;
use crate::envs::Env;
use crate::model::{Carry, Controller, Scratch, StepBatch};
use crate::nn::{CommGraph, Tape, Var};
use loss::{LossTerms, Passes, backward, supervised_loss};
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
    /// samples even at test time, original-code §4.1).
    pub greedy: bool,
}

/// Per-shard totals for one update.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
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
    /// Alive agent-steps that drew a communication gate, and how many opened it.
    #[serde(default, skip_serializing_if = "gate::is_zero")]
    pub gate_steps: u64,
    #[serde(default, skip_serializing_if = "gate::is_zero")]
    pub gate_open: u64,
    /// The task's own outcome values ([`Env::outcome_names`]) summed over episodes; empty for
    /// a task without any, so its checkpoints read as before.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub outcomes: Vec<f64>,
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
        self.gate_steps += o.gate_steps;
        self.gate_open += o.gate_open;
        if self.outcomes.len() < o.outcomes.len() {
            self.outcomes.resize(o.outcomes.len(), 0.0);
        }
        self.outcomes
            .iter_mut()
            .zip(&o.outcomes)
            .for_each(|(a, b)| *a += b);
    }

    /// The mean of every outcome value per episode, by name.
    pub fn outcome_means(&self, names: &[&str]) -> std::collections::BTreeMap<String, f64> {
        let n = self.episodes.max(1) as f64;
        names
            .iter()
            .zip(&self.outcomes)
            .map(|(k, v)| (k.to_string(), v / n))
            .collect()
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
    /// The communication gate's log-probabilities (models with a gate).
    gate: Option<Var>,
    word_start: usize,
    /// Node index at the start of this step (truncated BPTT marks).
    mark: usize,
}

/// The shape of one run: episodes, slots per episode, the step limit and action heads.
#[derive(Clone, Copy)]
struct Dims {
    n_ep: usize,
    j_slots: usize,
    t_max: usize,
    n_heads: usize,
}

/// How the model lays out a step's columns and who hears whom.
#[derive(Clone, Copy)]
struct Layout {
    /// Every slot gets a column, alive or not (recurrent modules keep evolving dead slots).
    all_slots: bool,
    /// Agents hear last step's messages (recurrent modules), over last step's graph.
    delayed: bool,
    /// Chebyshev communication range, or everyone in the episode.
    range: Option<u32>,
    /// Untouched slots share one column per episode (see the module docs).
    share: bool,
    /// Discrete words, heard from the previous step.
    discrete: bool,
}

impl Layout {
    fn of(model: &Controller, share_pristine: bool) -> Self {
        let all_slots = model.needs_all_slots();
        let delayed = model.comm_is_delayed();
        let kind = model.spec.cfg.kind;
        // Only where the columns are free to move: not the fully-connected baseline (fixed slot
        // order) nor discrete words (carried per slot).
        let share = share_pristine
            && all_slots
            && delayed
            && matches!(
                kind,
                crate::model::ModelKind::CommNet | crate::model::ModelKind::Independent
            );
        Self {
            all_slots,
            delayed,
            range: model.spec.cfg.comm_range,
            share,
            discrete: delayed && kind == crate::model::ModelKind::Discrete,
        }
    }
}

/// Step 1's buffers: the current step's columns (one per evaluated slot), their observations
/// as an embedding bag, and the communication graphs.
#[derive(Default)]
struct StepColumns {
    offsets: Vec<u32>,
    idx: Vec<u32>,
    slots: Vec<u32>,
    alive: Vec<bool>,
    /// Each episode's columns (a range of this step's).
    groups: Vec<std::ops::Range<usize>>,
    graph_now: CommGraph,
    /// The graph a recurrent module hears: last step's.
    graph_prev: CommGraph,
    prev_words: Vec<u32>,
}

/// What the run records over its steps, per column and per step: what the loss reads.
#[derive(Default)]
struct Trajectory {
    /// Per column, over all steps: episode, slot, action(s) chosen, alive, words sent.
    col_ep: Vec<u32>,
    col_slot: Vec<u32>,
    col_act: Vec<u32>,
    col_alive: Vec<bool>,
    col_words: Vec<u32>,
    recs: Vec<StepRec>,
    rec_vars: Vec<Var>,
    /// rewards[(e * T + t) * J + j]
    rewards: Vec<f32>,
    terminal: Vec<f32>,
    done: Vec<bool>,
    /// The communication gate's flags, actions and gated graph.
    gate: gate::Gates,
}

/// Step 3's buffers: one environment's actions and rewards.
#[derive(Default)]
struct EnvStep {
    actions: Vec<usize>,
    rewards: Vec<f32>,
}

/// A thread's workspace: its tape, environments and buffers, all reused across updates.
pub struct Shard {
    pub tape: Tape,
    scratch: Scratch,
    pub envs: Vec<Box<dyn Env>>,
    rngs: Vec<SmallRng>,
    cols: StepColumns,
    traj: Trajectory,
    env_step: EnvStep,
    loss: LossTerms,
    passes: Passes,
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
            cols: StepColumns::default(),
            traj: Trajectory::default(),
            env_step: EnvStep::default(),
            loss: LossTerms::default(),
            passes: Passes::default(),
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
        &self.traj.rewards[base..base + j]
    }

    /// Terminal rewards of episode `e` in the last run.
    pub fn terminal(&self, e: usize) -> &[f32] {
        let j = self.envs.first().map_or(0, |x| x.spec().n_slots);
        &self.traj.terminal[e * j..(e + 1) * j]
    }

    /// Play this shard's episodes and, unless evaluating, backpropagate the loss into
    /// `self.tape`'s parameter gradients (which the caller zeroes).
    ///
    /// Appendix A's loop, one step of every episode at a time: (1) the step's columns and
    /// observations, and who hears whom; the controller's forward pass (Eq. 1-3); (2) sample
    /// the actions; (3) step the environments. After the last step: (4) the returns and the
    /// REINFORCE loss with its baseline (Eq. 6); (5) backpropagate it, whole or in truncated
    /// windows.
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
        let dims = Dims {
            n_ep,
            j_slots: spec.n_slots,
            t_max: spec.max_steps,
            n_heads: spec.action_heads.len(),
        };
        self.reset_episodes(plan);
        let how = Layout::of(model, self.share_pristine);
        self.shared.reset(n_ep, dims.j_slots);
        self.traj.clear(dims);
        self.traj.gate.reset(model, n_ep, dims.j_slots);
        self.cols.clear_run(dims);
        self.env_step.actions.resize(dims.j_slots * dims.n_heads, 0);
        self.env_step.rewards.resize(dims.j_slots, 0.0);
        let mut stats = ShardStats {
            episodes: n_ep,
            ..Default::default()
        };
        let Shard {
            tape,
            scratch,
            envs,
            rngs,
            cols,
            traj,
            env_step,
            loss,
            passes,
            overrides,
            shared,
            ..
        } = self;
        let mut g = tape.graph(&model.params);
        let mut carry = Carry::default();
        for t in 0..dims.t_max {
            // 1. Columns and observations, who hears whom, and the controller's forward pass.
            let col_start = traj.col_ep.len();
            cols.gather(envs, traj, shared, how, dims.j_slots);
            let n_cols = cols.slots.len();
            stats.agent_steps += cols.alive.iter().filter(|&&a| a).count() as u64;
            stats.columns += n_cols as u64;
            if !how.delayed {
                cols.hear_now(envs, traj, col_start, how.range);
            }
            let mark = g.mark();
            if how.share {
                shared.carry_over(
                    t,
                    &mut g,
                    &mut carry,
                    &mut cols.graph_prev,
                    &traj.col_ep[col_start..],
                    &traj.col_slot[col_start..],
                );
            }
            let col_slot = &traj.col_slot[col_start..];
            traj.gate
                .gate_graph(cols.heard(how), &traj.col_ep[col_start..], col_slot);
            let out = forward(
                model, &mut g, cols, carry, how, n_ep, scratch, rngs, traj, col_start,
            );
            // 2. Sample actions per column (the code samples, even at test time, original-code §4.1).
            let act_base = col_start * dims.n_heads;
            sample_actions(&g, &out, cols, traj, rngs, plan, col_start, dims.n_heads);
            apply_overrides(overrides, t, traj, col_start, n_cols, dims.n_heads);
            let col_ep = &traj.col_ep[col_start..];
            traj.gate
                .sample(&g, &out, cols, col_ep, rngs, plan.greedy, &mut stats);
            let word_start = traj.col_words.len();
            for w in &out.words {
                traj.col_words.extend_from_slice(&w.words);
            }
            if how.delayed
                && let Some(w) = out.words.last()
            {
                cols.prev_words.copy_from_slice(&w.words);
            }
            observer(StepView {
                t,
                col_ep: &traj.col_ep[col_start..],
                col_slot: &traj.col_slot[col_start..],
                alive: &cols.alive,
                actions: &traj.col_act[act_base..],
                graph: &g,
                out: &out,
                envs,
                heard: traj.gate.heard(cols.heard(how)),
                gate: traj.gate.drawn(col_start, col_start + n_cols),
            });
            traj.record_step(&out, col_start, n_cols, word_start, mark);
            carry = out.carry;
            scratch.recycle(out);
            // 3. Step the environments.
            step_envs(envs, traj, &cols.groups, env_step, t, col_start, dims);
            stats.steps += 1;
            // The graph the recurrent modules hear next step: this step's activity, the
            // positions after the update (original-code §4.2, §5.1 step 5).
            if how.delayed {
                cols.hear_next(envs, traj, col_start, how.range);
            }
            if traj.done.iter().all(|&d| d) {
                break;
            }
        }
        let steps_run = traj.recs.len();
        stats.episode_steps = (steps_run * n_ep) as u64;
        episode_totals(envs, traj, dims, &mut stats);
        if plan.method == Method::Supervised {
            let lt = &mut *loss;
            let rec = &traj.recs[0];
            return supervised_loss(
                &mut g,
                envs,
                rec,
                &traj.rec_vars,
                &mut lt.targets,
                &mut lt.weights,
                plan,
                stats,
            );
        }
        // 4. Returns and the REINFORCE loss (Eq. 6).
        loss.build(&mut g, traj, plan, dims, &mut stats);
        if plan.eval {
            return stats;
        }
        for n in &loss.nodes {
            stats.loss += g.value(*n)[(0, 0)] as f64;
        }
        // 5. Backpropagate.
        backward(&mut g, model, plan, traj, loss, passes);
        stats
    }

    /// Seed each episode's environment and action stream from the update's plan.
    fn reset_episodes(&mut self, plan: &UpdatePlan) {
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
    }
}

impl Trajectory {
    fn clear(&mut self, d: Dims) {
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
        self.rewards.resize(d.n_ep * d.t_max * d.j_slots, 0.0);
        self.done.clear();
        self.done.resize(d.n_ep, false);
        self.rec_vars.clear();
    }

    /// Where this step's columns and the network's outputs for them are.
    fn record_step(
        &mut self,
        out: &crate::model::StepOutput,
        col_start: usize,
        n_cols: usize,
        word_start: usize,
        mark: usize,
    ) {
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
            gate: out.gate,
            word_start,
            mark,
        });
    }
}

impl StepColumns {
    fn clear_run(&mut self, d: Dims) {
        self.graph_prev.clear();
        for _ in 0..d.n_ep * d.j_slots {
            self.graph_prev.finish_receiver(true);
        }
        self.prev_words.clear();
        self.prev_words.resize(d.n_ep * d.j_slots, 0);
    }

    /// Step 1: a column per alive agent (per slot for recurrent modules, untouched slots
    /// sharing one when `share`), its observation appended to the embedding bag; the columns
    /// are recorded in `traj`.
    fn gather(
        &mut self,
        envs: &[Box<dyn Env>],
        traj: &mut Trajectory,
        shared: &mut SharedColumns,
        how: Layout,
        j_slots: usize,
    ) {
        self.offsets.clear();
        self.offsets.push(0);
        self.idx.clear();
        self.slots.clear();
        self.alive.clear();
        self.groups.clear();
        shared.begin_step();
        for (e, env) in envs.iter().enumerate() {
            let gstart = self.slots.len();
            shared.begin_episode();
            for j in 0..j_slots {
                let alive = !traj.done[e] && env.active(j);
                if !alive && !how.all_slots {
                    continue;
                }
                if how.share && !shared.admit(e, j, alive) {
                    continue;
                }
                if alive {
                    env.observe(j, &mut self.idx);
                }
                self.offsets.push(self.idx.len() as u32);
                self.slots.push(j as u32);
                self.alive.push(alive);
                traj.col_ep.push(e as u32);
                traj.col_slot.push(j as u32);
                traj.col_alive.push(alive);
            }
            self.groups.push(gstart..self.slots.len());
        }
    }

    /// This step's communication graph: the alive agents of the same episode, within range
    /// when local (Chebyshev distance, original-code §4.2). Recurrent modules hear last step's instead
    /// ([`Self::hear_next`]), renumbered by `SharedColumns::carry_over` when the columns moved.
    fn hear_now(
        &mut self,
        envs: &[Box<dyn Env>],
        traj: &Trajectory,
        col_start: usize,
        range: Option<u32>,
    ) {
        let (col_ep, col_slot) = (&traj.col_ep[col_start..], &traj.col_slot[col_start..]);
        build_graph(&mut self.graph_now, &self.groups, &self.alive, range, |c| {
            envs[col_ep[c] as usize].position(col_slot[c] as usize)
        });
    }

    /// The graph this step hears (before any gate): its own, or last step's for recurrent
    /// modules.
    fn heard(&self, how: Layout) -> &CommGraph {
        if how.delayed {
            &self.graph_prev
        } else {
            &self.graph_now
        }
    }

    /// The graph a recurrent module hears at the next step, from this step's columns and the
    /// positions after the environments moved.
    fn hear_next(
        &mut self,
        envs: &[Box<dyn Env>],
        traj: &Trajectory,
        col_start: usize,
        range: Option<u32>,
    ) {
        let (col_ep, col_slot) = (&traj.col_ep[col_start..], &traj.col_slot[col_start..]);
        build_graph(
            &mut self.graph_prev,
            &self.groups,
            &self.alive,
            range,
            |c| envs[col_ep[c] as usize].position(col_slot[c] as usize),
        );
    }
}

/// The controller's forward pass over this step's columns (Eq. 1-3), hearing this step's graph
/// or, for recurrent modules, last step's. Discrete words are sampled inside, from each
/// column's episode's stream.
#[allow(clippy::too_many_arguments)]
fn forward(
    model: &Controller,
    g: &mut crate::nn::Graph<'_>,
    cols: &StepColumns,
    carry: Carry,
    how: Layout,
    n_ep: usize,
    scratch: &mut Scratch,
    rngs: &mut [SmallRng],
    traj: &Trajectory,
    col_start: usize,
) -> crate::model::StepOutput {
    let graph = traj.gate.heard(cols.heard(how));
    let batch = StepBatch {
        offsets: &cols.offsets,
        idx: &cols.idx,
        slots: &cols.slots,
        graph,
        episodes: n_ep,
    };
    let col_ep = &traj.col_ep[col_start..];
    let mut sample =
        |c: usize, lp: &[f32]| sample_log_probs(&mut rngs[col_ep[c] as usize], lp) as u32;
    let prev_words = how.discrete.then_some(&cols.prev_words[..]);
    model.step(g, &batch, carry, prev_words, scratch, &mut sample)
}

/// Step 2: each alive column's action per head, drawn from its log-probabilities with its
/// episode's stream (or the most probable one when greedy), appended to `traj.col_act`.
#[allow(clippy::too_many_arguments)]
fn sample_actions(
    g: &crate::nn::Graph<'_>,
    out: &crate::model::StepOutput,
    cols: &StepColumns,
    traj: &mut Trajectory,
    rngs: &mut [SmallRng],
    plan: &UpdatePlan,
    col_start: usize,
    n_heads: usize,
) {
    let n_cols = cols.slots.len();
    traj.col_act
        .resize(traj.col_act.len() + n_cols * n_heads, 0);
    let act_base = col_start * n_heads;
    for (h, &lp) in out.log_probs.iter().enumerate() {
        let m = g.value(lp);
        let k = m.nrows();
        for c in 0..n_cols {
            let e = traj.col_ep[col_start + c] as usize;
            let col = &m.as_slice()[c * k..(c + 1) * k];
            // Dead slots draw nothing, so the episode's random stream does not depend on which
            // dead slots the step holds (an action there is never applied).
            let a = if !cols.alive[c] {
                0
            } else if plan.greedy {
                argmax(col)
            } else {
                sample_log_probs(&mut rngs[e], col)
            };
            traj.col_act[act_base + c * n_heads + h] = a as u32;
        }
    }
}

/// The forced actions of step `t` ([`Shard::overrides`]) replace the sampled head-0 actions.
fn apply_overrides(
    overrides: &[(usize, usize, usize, u32)],
    t: usize,
    traj: &mut Trajectory,
    col_start: usize,
    n_cols: usize,
    n_heads: usize,
) {
    let act_base = col_start * n_heads;
    for &(ot, oe, os, oa) in overrides {
        if ot == t {
            for c in 0..n_cols {
                if traj.col_ep[col_start + c] as usize == oe
                    && traj.col_slot[col_start + c] as usize == os
                {
                    traj.col_act[act_base + c * n_heads] = oa;
                }
            }
        }
    }
}

/// Step 3: every running episode's environment takes its columns' actions (slots without a
/// column do nothing) and reports each slot's reward.
fn step_envs(
    envs: &mut [Box<dyn Env>],
    traj: &mut Trajectory,
    groups: &[std::ops::Range<usize>],
    buf: &mut EnvStep,
    t: usize,
    col_start: usize,
    d: Dims,
) {
    let act_base = col_start * d.n_heads;
    let mut c = 0;
    for (e, env) in envs.iter_mut().enumerate() {
        if traj.done[e] {
            c += groups[e].len();
            continue;
        }
        buf.actions.iter_mut().for_each(|a| *a = 0);
        for _ in groups[e].clone() {
            let j = traj.col_slot[col_start + c] as usize;
            for h in 0..d.n_heads {
                buf.actions[j * d.n_heads + h] =
                    traj.col_act[act_base + c * d.n_heads + h] as usize;
            }
            c += 1;
        }
        buf.rewards.iter_mut().for_each(|r| *r = 0.0);
        let finished = env.step(&buf.actions, &mut buf.rewards);
        let base = (e * d.t_max + t) * d.j_slots;
        traj.rewards[base..base + d.j_slots].copy_from_slice(&buf.rewards);
        if finished {
            traj.done[e] = true;
        }
    }
}

/// Terminal rewards, successes, scores and each episode's total reward.
fn episode_totals(envs: &[Box<dyn Env>], traj: &mut Trajectory, d: Dims, stats: &mut ShardStats) {
    let j_slots = d.j_slots;
    traj.terminal.resize(d.n_ep * j_slots, 0.0);
    stats
        .outcomes
        .resize(envs.first().map_or(0, |e| e.outcome_names().len()), 0.0);
    for (e, env) in envs.iter().enumerate() {
        env.add_outcomes(&mut stats.outcomes);
        env.terminal_rewards(&mut traj.terminal[e * j_slots..(e + 1) * j_slots]);
        stats.successes += env.success() as usize;
        stats.score += env.score();
        stats.paper_score += env.paper_score();
        let total: f32 = traj.rewards[e * d.t_max * j_slots..(e + 1) * d.t_max * j_slots]
            .iter()
            .sum::<f32>()
            + traj.terminal[e * j_slots..(e + 1) * j_slots]
                .iter()
                .sum::<f32>();
        stats.reward += total as f64;
    }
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
    /// The communication gate each column drew at this step (1 = open: it speaks in the next
    /// exchange), for models with a gate.
    pub gate: Option<&'a [u32]>,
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
