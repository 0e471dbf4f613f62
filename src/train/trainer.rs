//! The training loop: updates of B episodes sharded over T threads, epochs of updates, the
//! curriculum, metrics, evaluation, and checkpoint state. It knows nothing of files or of the UI:
//! callers persist what it exposes.

use super::config::{BaselineConfig, ExperimentConfig, Method, OptimizerConfig, TaskConfig};
use super::rollout::{Shard, ShardStats, StepView, UpdatePlan};
use super::seeds;
use crate::envs::Env;
use crate::envs::combat::Combat;
use crate::envs::levers::Levers;
use crate::envs::traffic::TrafficJunction;
use crate::model::{Controller, ModelConfigError, TaskShape};
use crate::nn::{Adam, Mat, Optimizer, RmsProp, Sgd, clip_global_norm};
use rand::SeedableRng;
use rand::rngs::SmallRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum TrainError {
    #[error("invalid model configuration: {0}")]
    Model(#[from] ModelConfigError),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error(
        "non-finite loss or gradient at update {update} (epoch {epoch}); the update was not applied"
    )]
    NonFinite { epoch: usize, update: u64 },
    #[error("checkpoint does not fit this model: {0}")]
    Checkpoint(String),
    #[error("could not start {0} worker threads: {1}")]
    Threads(usize, String),
}

/// One line of `metrics.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    pub updates: u64,
    /// Fraction of training episodes that succeeded (traffic: no collision).
    pub success: f64,
    pub failure: f64,
    /// Mean total team reward per episode.
    pub reward: f64,
    /// Mean (R - b)^2 over alive agent-steps.
    pub baseline_loss: f64,
    /// Mean number of alive agents per step.
    pub alive: f64,
    /// Task score (levers: (distinct - 1)/(m - 1)) and the paper text's variant (distinct / m).
    pub score: f64,
    pub paper_score: f64,
    /// Mean supervised cross-entropy per agent (supervised runs).
    pub xent: f64,
    /// Curriculum hardness h and the task's curriculum value (traffic: p_arrive).
    pub hardness: f64,
    pub curriculum_value: Option<f64>,
    pub episodes_per_s: f64,
    pub agent_steps_per_s: f64,
    /// Wall time of this epoch and of the run so far, seconds.
    pub epoch_s: f64,
    pub wall_s: f64,
    /// Fraction of alive agent-steps whose communication gate was open (models with a gate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate_open: Option<f64>,
    /// The task's own outcomes, mean per episode, by name (combat: `win`, `draw`, `loss`
    /// rates and `enemy_health` left); absent for tasks without any and in older files.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub outcomes: BTreeMap<String, f64>,
}

/// Result of evaluating a policy on fresh episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub episodes: usize,
    pub success: f64,
    pub failure: f64,
    /// 95% Wilson interval of the failure rate.
    pub failure_ci95: (f64, f64),
    pub reward: f64,
    pub score: f64,
    pub paper_score: f64,
    pub hardness: f64,
    pub curriculum_value: Option<f64>,
    /// The task's own outcomes, mean per episode, by name (see [`EpochMetrics::outcomes`]).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub outcomes: BTreeMap<String, f64>,
}

/// The Wilson score interval for k successes in n trials, at z = 1.96.
pub fn wilson95(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n, z) = (k as f64, n as f64, 1.96f64);
    let p = k / n;
    let den = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / den;
    let h = z * ((p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt()) / den;
    ((c - h).max(0.0), (c + h).min(1.0))
}

/// Elements per parallel chunk of the shards' gradient sum.
const SUM_CHUNK: usize = 1 << 14;

/// Index, in the update, of each shard's first episode (the episodes' seeds derive from it).
fn first_episodes(shards: &[Shard]) -> impl Iterator<Item = usize> + '_ {
    shards.iter().scan(0, |acc, s| {
        let first = *acc;
        *acc += s.envs.len();
        Some(first)
    })
}

/// Most episodes an evaluation holds in memory at once (about 113 KB each for a lever game).
pub const EVAL_BATCH: usize = 2048;

/// Build one environment of the configured task.
pub fn make_env(task: &TaskConfig) -> Box<dyn Env> {
    match task {
        TaskConfig::Levers(c) => Box::new(Levers::new(c.clone())),
        TaskConfig::Traffic(c) => {
            Box::new(TrafficJunction::new(c.clone()).expect("validated by validate_task"))
        }
        TaskConfig::Combat(c) => {
            Box::new(Combat::new(c.clone()).expect("validated by validate_task"))
        }
        TaskConfig::Babi(_) => unreachable!("validate_task rejects bAbI: train::babi trains it"),
    }
}

/// Check a task's own settings.
pub fn validate_task(task: &TaskConfig) -> Result<(), TrainError> {
    match task {
        TaskConfig::Levers(c) => c.validate().map_err(|e| TrainError::Config(e.to_string())),
        TaskConfig::Traffic(c) => c
            .validate()
            .map_err(|e| TrainError::Config(format!("task.{e}"))),
        TaskConfig::Combat(c) => c.validate().map_err(|e| TrainError::Config(e.to_string())),
        TaskConfig::Babi(_) => Err(TrainError::Config(
            "a bAbI experiment has no environment: it is trained by train::babi".into(),
        )),
    }
}

fn make_optimizer(cfg: &OptimizerConfig, model: &Controller) -> Box<dyn Optimizer> {
    match *cfg {
        OptimizerConfig::RmsProp { lr, decay, eps } => {
            Box::new(RmsProp::new(&model.params, lr, decay, eps))
        }
        OptimizerConfig::Adam {
            lr,
            beta1,
            beta2,
            eps,
        } => Box::new(Adam::new(&model.params, lr, beta1, beta2, eps)),
        OptimizerConfig::Sgd { lr, anneal } => Box::new(Sgd::new(lr, anneal)),
    }
}

/// How far the current epoch has got.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochProgress {
    pub updates: usize,
    pub stats: ShardStats,
    pub elapsed_s: f64,
}

/// Everything a checkpoint must hold to continue a run exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainerState {
    pub epoch: usize,
    pub update: u64,
    pub ma_baseline: f32,
    pub optimizer_steps: u64,
    pub wall_s: f64,
    /// The epoch in progress (a checkpoint taken mid-epoch).
    #[serde(default)]
    pub progress: EpochProgress,
}

/// A training run in memory.
pub struct Trainer {
    pub cfg: ExperimentConfig,
    pub model: Controller,
    opt: Box<dyn Optimizer>,
    shards: Vec<Shard>,
    pool: rayon::ThreadPool,
    grads: Vec<Mat>,
    threads: usize,
    /// Epochs completed.
    pub epoch: usize,
    /// Updates completed.
    pub update: u64,
    ma_baseline: f32,
    /// Training wall time accumulated over sessions.
    pub wall_s: f64,
    /// The epoch in progress.
    pub progress: EpochProgress,
}

impl Trainer {
    /// Validate the configuration and build the model (initialised from the run seed), the
    /// optimiser and the shards (`train.shard_episodes` each, at least one per thread).
    pub fn new(cfg: ExperimentConfig, threads: usize) -> Result<Self, TrainError> {
        validate_task(&cfg.task)?;
        let t = &cfg.train;
        if t.episodes_per_update == 0 || t.updates_per_epoch == 0 || t.shard_episodes == 0 {
            return Err(TrainError::Config(
                "train.episodes_per_update, train.updates_per_epoch and train.shard_episodes must be at least 1".into(),
            ));
        }
        let probe = make_env(&cfg.task);
        let spec = probe.spec().clone();
        if t.method == Method::Supervised && !probe.supervised_targets(&mut Vec::new()) {
            return Err(TrainError::Config(format!(
                "train.method = supervised: task `{}` has no supervised targets",
                cfg.task.label()
            )));
        }
        let task = TaskShape {
            input_dim: spec.input_dim,
            action_heads: spec.action_heads.clone(),
            n_slots: spec.n_slots,
        };
        let mspec = cfg.model.validate(&task)?;
        let model = Controller::new(
            mspec,
            &mut SmallRng::seed_from_u64(seeds::derive(cfg.seed, seeds::INIT, 0, 0)),
        );
        let opt = make_optimizer(&t.optimizer, &model);
        let threads = threads.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| TrainError::Threads(threads, e.to_string()))?;
        let shards = Self::make_shards(&cfg, t.episodes_per_update, threads);
        let grads = model.params.zeros_like();
        let mut tr = Self {
            cfg,
            model,
            opt,
            shards,
            pool,
            grads,
            threads,
            epoch: 0,
            update: 0,
            ma_baseline: 0.0,
            wall_s: 0.0,
            progress: EpochProgress::default(),
        };
        tr.apply_curriculum(1);
        Ok(tr)
    }

    /// `episodes` cut into shards of at most `train.shard_episodes` (as even as possible), and
    /// into one per thread when that is more: the shard count, so the gradient's summation
    /// order, depends on the thread count only beyond `episodes / shard_episodes` threads.
    fn make_shards(cfg: &ExperimentConfig, episodes: usize, threads: usize) -> Vec<Shard> {
        let by_size = episodes.div_ceil(cfg.train.shard_episodes.max(1));
        let n = by_size.max(threads.min(episodes)).max(1);
        (0..n)
            .map(|k| {
                let lo = k * episodes / n;
                let hi = (k + 1) * episodes / n;
                Shard::new((lo..hi).map(|_| make_env(&cfg.task)).collect())
            })
            .collect()
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The learning rate of `epoch` under `train.lr_final` (linear from the configured lr).
    pub fn scheduled_lr(&self, epoch: usize) -> Option<f32> {
        let last = self.cfg.train.lr_final?;
        let first = match self.cfg.train.optimizer {
            OptimizerConfig::RmsProp { lr, .. }
            | OptimizerConfig::Adam { lr, .. }
            | OptimizerConfig::Sgd { lr, .. } => lr,
        };
        let e = self.cfg.train.epochs.max(2);
        let f = (epoch.saturating_sub(1) as f32 / (e - 1) as f32).clamp(0.0, 1.0);
        Some(first + (last - first) * f)
    }

    /// Curriculum hardness at the start of `epoch` (1-based).
    pub fn hardness(&self, epoch: usize) -> f64 {
        self.cfg.train.curriculum.map_or(0.0, |c| c.hardness(epoch))
    }

    /// Put every training environment at curriculum hardness `h` (benchmarks, previews); the
    /// next epoch re-applies the schedule.
    pub fn set_hardness(&mut self, h: f64) {
        for s in &mut self.shards {
            for e in &mut s.envs {
                e.set_curriculum(h);
            }
        }
    }

    fn apply_curriculum(&mut self, epoch: usize) {
        let h = self.hardness(epoch);
        for s in &mut self.shards {
            for e in &mut s.envs {
                e.set_curriculum(h);
            }
        }
    }

    fn plan(&self, first_episode: usize, eval: bool) -> UpdatePlan {
        let t = &self.cfg.train;
        UpdatePlan {
            method: t.method,
            seed: self.cfg.seed,
            update: self.update,
            first_episode,
            total_episodes: t.episodes_per_update,
            alpha: t.alpha,
            baseline: t.baseline,
            ma_baseline: self.ma_baseline,
            returns: t.returns,
            loss_scale: t.loss_scale,
            bptt: t.bptt,
            eval,
            greedy: false,
        }
    }

    /// Whether untouched recurrent slots share a column in training and evaluation rollouts
    /// (on by default; see `train::rollout`). Off reproduces the all-slot layout, which the
    /// tests compare against.
    pub fn set_share_pristine(&mut self, on: bool) {
        for s in &mut self.shards {
            s.share_pristine = on;
        }
    }

    /// The summed (and clipped) gradient of the last update, in parameter order.
    pub fn last_gradients(&self) -> &[Mat] {
        &self.grads
    }

    /// One update: roll out B episodes across the shards, sum their gradients, clip, step.
    pub fn update_once(&mut self) -> Result<ShardStats, TrainError> {
        let plans: Vec<UpdatePlan> = first_episodes(&self.shards)
            .map(|f| self.plan(f, false))
            .collect();
        let model = &self.model;
        let shards = &mut self.shards;
        let stats: Vec<ShardStats> = self.pool.install(|| {
            // One shard per rayon job, so a thread that finishes takes the next one (the
            // shards' order of completion does not matter: their sums are taken below).
            shards
                .par_iter_mut()
                .zip(plans.par_iter())
                .with_max_len(1)
                .map(|(s, plan)| {
                    s.tape.zero_param_grads();
                    s.run(model, plan, &mut |_: StepView<'_, '_>| {})
                })
                .collect()
        });
        // Sum the shards' gradients in shard order (fixed by the shard count, not by which
        // thread ran which shard, so the result is deterministic), in chunks over the pool:
        // each element still sums the shards in order, so the chunking changes no bit.
        let parts: Vec<&[Mat]> = self.shards.iter().map(|s| s.tape.param_grads()).collect();
        let grads = &mut self.grads;
        self.pool.install(|| {
            grads.par_iter_mut().enumerate().for_each(|(p, g)| {
                g.as_mut_slice()
                    .par_chunks_mut(SUM_CHUNK)
                    .enumerate()
                    .for_each(|(c, out)| {
                        let lo = c * SUM_CHUNK;
                        for (k, part) in parts.iter().enumerate() {
                            let src = &part[p].as_slice()[lo..lo + out.len()];
                            if k == 0 {
                                out.copy_from_slice(src);
                            } else {
                                out.iter_mut().zip(src).for_each(|(o, &x)| *o += x);
                            }
                        }
                    });
            });
        });
        let mut total = ShardStats::default();
        stats.iter().for_each(|s| total.merge(s));
        let norm = clip_global_norm(&mut self.grads, self.cfg.train.max_grad_norm);
        if !norm.is_finite() || !total.loss.is_finite() {
            return Err(TrainError::NonFinite {
                epoch: self.epoch + 1,
                update: self.update,
            });
        }
        let (opt, params, grads) = (&mut self.opt, &mut self.model.params, &self.grads);
        self.pool.install(|| opt.step(params, grads));
        if let BaselineConfig::MovingAverage { decay } = self.cfg.train.baseline
            && total.return_count > 0
        {
            let mean = (total.return_sum / total.return_count as f64) as f32;
            self.ma_baseline = decay * self.ma_baseline + (1.0 - decay) * mean;
        }
        self.update += 1;
        Ok(total)
    }

    /// Run (or continue) one epoch of `updates_per_epoch` updates. Returns `Ok(None)` if `stop`
    /// was raised first: the epoch's progress so far (updates done, their statistics, time) is
    /// kept in [`Trainer::state`], so a checkpoint taken now and resumed later finishes the
    /// epoch exactly as an uninterrupted run would.
    pub fn run_epoch(
        &mut self,
        stop: &AtomicBool,
        mut on_update: impl FnMut(&Trainer, u64, &ShardStats),
    ) -> Result<Option<EpochMetrics>, TrainError> {
        let epoch = self.epoch + 1;
        self.apply_curriculum(epoch);
        if let Some(lr) = self.scheduled_lr(epoch) {
            self.opt.set_learning_rate(lr);
        }
        let start = Instant::now();
        let n = self.cfg.train.updates_per_epoch;
        while self.progress.updates < n {
            if stop.load(Ordering::Relaxed) {
                let dt = start.elapsed().as_secs_f64();
                self.progress.elapsed_s += dt;
                self.wall_s += dt;
                return Ok(None);
            }
            let s = self.update_once()?;
            self.progress.updates += 1;
            self.progress.stats.merge(&s);
            on_update(&*self, self.progress.updates as u64, &s);
        }
        let total = std::mem::take(&mut self.progress.stats);
        let dt_now = start.elapsed().as_secs_f64();
        self.wall_s += dt_now;
        let dt = dt_now + self.progress.elapsed_s;
        self.progress = EpochProgress::default();
        self.epoch = epoch;
        let eps = total.episodes.max(1) as f64;
        let cv = self
            .shards
            .first()
            .and_then(|s| s.envs.first())
            .and_then(|e| e.curriculum_value());
        let j = self
            .shards
            .first()
            .and_then(|s| s.envs.first())
            .map_or(1, |e| e.spec().n_slots) as f64;
        Ok(Some(EpochMetrics {
            epoch,
            updates: self.update,
            success: total.successes as f64 / eps,
            failure: 1.0 - total.successes as f64 / eps,
            reward: total.reward / eps,
            baseline_loss: if total.return_count > 0 {
                total.baseline_sq / total.return_count as f64
            } else {
                0.0
            },
            alive: if total.episode_steps > 0 {
                total.agent_steps as f64 / total.episode_steps as f64
            } else {
                0.0
            },
            score: total.score / eps,
            paper_score: total.paper_score / eps,
            xent: total.xent / (eps * j),
            hardness: self.hardness(epoch),
            curriculum_value: cv,
            episodes_per_s: total.episodes as f64 / dt,
            agent_steps_per_s: total.agent_steps as f64 / dt,
            epoch_s: dt,
            wall_s: self.wall_s,
            gate_open: (total.gate_steps > 0)
                .then(|| total.gate_open as f64 / total.gate_steps as f64),
            outcomes: total.outcome_means(self.outcome_names()),
        }))
    }

    /// Evaluate the current policy on `episodes` fresh episodes (an evaluation seed stream that
    /// training never uses) at curriculum hardness `hardness` (1 = the final curriculum).
    pub fn evaluate(&self, episodes: usize, eval_seed: u64, hardness: f64) -> EvalReport {
        self.evaluate_with(episodes, eval_seed, hardness, false)
    }

    /// [`Trainer::evaluate`], optionally taking the most probable action instead of sampling.
    ///
    /// Episodes are played in batches of at most [`EVAL_BATCH`] and only their statistics are
    /// kept, so memory does not grow with the number of episodes. Episode `i` is the same
    /// episode whatever the batching (its seed is drawn from its index in the whole evaluation).
    pub fn evaluate_with(
        &self,
        episodes: usize,
        eval_seed: u64,
        hardness: f64,
        greedy: bool,
    ) -> EvalReport {
        let mut total = ShardStats::default();
        let mut cv = None;
        let mut start = 0;
        while start < episodes {
            let n = (episodes - start).min(EVAL_BATCH);
            let mut shards = Self::make_shards(&self.cfg, n, self.threads);
            for s in &mut shards {
                for e in &mut s.envs {
                    e.set_curriculum(hardness);
                }
            }
            let mut plans: Vec<UpdatePlan> = first_episodes(&shards)
                .map(|f| self.plan(start + f, true))
                .collect();
            for p in &mut plans {
                p.update = eval_seed;
                p.total_episodes = episodes;
                p.greedy = greedy;
            }
            let model = &self.model;
            let stats: Vec<ShardStats> = self.pool.install(|| {
                shards
                    .par_iter_mut()
                    .zip(plans.par_iter())
                    .with_max_len(1)
                    .map(|(s, plan)| s.run(model, plan, &mut |_: StepView<'_, '_>| {}))
                    .collect()
            });
            stats.iter().for_each(|s| total.merge(s));
            if cv.is_none() {
                cv = shards
                    .first()
                    .and_then(|s| s.envs.first())
                    .and_then(|e| e.curriculum_value());
            }
            start += n;
        }
        let n = total.episodes.max(1) as f64;
        let fails = total.episodes - total.successes;
        EvalReport {
            episodes: total.episodes,
            success: total.successes as f64 / n,
            failure: fails as f64 / n,
            failure_ci95: wilson95(fails, total.episodes),
            reward: total.reward / n,
            score: total.score / n,
            paper_score: total.paper_score / n,
            hardness,
            curriculum_value: cv,
            outcomes: total.outcome_means(self.outcome_names()),
        }
    }

    /// The names of the task's own outcome values ([`Env::outcome_names`]).
    /// Agent slots per episode (the task's J), by which the supervised loss is averaged.
    pub fn slots(&self) -> usize {
        self.shards
            .first()
            .and_then(|s| s.envs.first())
            .map_or(1, |e| e.spec().n_slots)
    }

    pub fn outcome_names(&self) -> &'static [&'static str] {
        self.shards
            .first()
            .and_then(|s| s.envs.first())
            .map_or(&[], |e| e.outcome_names())
    }

    /// State to checkpoint besides the parameters and optimiser tensors.
    pub fn state(&self) -> TrainerState {
        TrainerState {
            epoch: self.epoch,
            update: self.update,
            ma_baseline: self.ma_baseline,
            optimizer_steps: self.opt.steps(),
            wall_s: self.wall_s,
            progress: self.progress.clone(),
        }
    }

    pub fn optimizer_state(&self) -> Vec<&Mat> {
        self.opt.state()
    }

    /// Restore a checkpoint: parameters by name, optimiser state in order, counters.
    pub fn restore(
        &mut self,
        st: &TrainerState,
        params: Vec<(String, Mat)>,
        opt_state: Vec<Mat>,
    ) -> Result<(), TrainError> {
        if params.len() != self.model.params.len() {
            return Err(TrainError::Checkpoint(format!(
                "{} parameters saved, the model has {}",
                params.len(),
                self.model.params.len()
            )));
        }
        for (name, m) in params {
            let id = self
                .model
                .params
                .find(&name)
                .ok_or_else(|| TrainError::Checkpoint(format!("unknown parameter `{name}`")))?;
            if self.model.params.get(id).shape() != m.shape() {
                return Err(TrainError::Checkpoint(format!(
                    "parameter `{name}`: saved {:?}, model {:?}",
                    m.shape(),
                    self.model.params.get(id).shape()
                )));
            }
            *self.model.params.get_mut(id) = m;
        }
        // A finished record's checkpoint keeps no optimiser state (`reproduce` strips it): its
        // weights are restored to be evaluated or played, and a finished run trains no further.
        if !opt_state.is_empty() && !self.opt.load_state(opt_state, st.optimizer_steps) {
            return Err(TrainError::Checkpoint(
                "optimiser state does not match the parameters".into(),
            ));
        }
        self.epoch = st.epoch;
        self.update = st.update;
        self.ma_baseline = st.ma_baseline;
        self.wall_s = st.wall_s;
        self.progress = st.progress.clone();
        self.apply_curriculum(self.epoch + 1);
        Ok(())
    }

    /// Play episodes with the current policy, calling `observer` at every step (recording,
    /// live views). Episodes come from the evaluation stream `eval_seed`.
    pub fn play(
        &self,
        episodes: usize,
        eval_seed: u64,
        hardness: f64,
        observer: &mut dyn FnMut(StepView<'_, '_>),
    ) -> ShardStats {
        self.play_with(episodes, eval_seed, hardness, &[], observer)
            .0
    }

    /// [`Trainer::play`] with forced head-0 actions `(step, episode, slot, action)`; also hands
    /// back the shard, whose environments hold the episodes' end states and whose
    /// [`Shard::step_rewards`] gives every step's rewards.
    pub fn play_with(
        &self,
        episodes: usize,
        eval_seed: u64,
        hardness: f64,
        overrides: &[(usize, usize, usize, u32)],
        observer: &mut dyn FnMut(StepView<'_, '_>),
    ) -> (ShardStats, Shard) {
        let mut shard = Shard::new((0..episodes).map(|_| make_env(&self.cfg.task)).collect());
        shard.overrides = overrides.to_vec();
        // Observers (recordings, live views) are shown every slot's state.
        shard.share_pristine = false;
        for e in &mut shard.envs {
            e.set_curriculum(hardness);
        }
        let mut plan = self.plan(0, true);
        plan.update = eval_seed;
        plan.total_episodes = episodes;
        let stats = shard.run(&self.model, &plan, observer);
        (stats, shard)
    }
}
