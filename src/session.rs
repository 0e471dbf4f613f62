//! A training session: a [`Trainer`] bound to a saved run on disk.
//!
//! This is the one place that joins `train` and `runs`. The order of writes makes every crash
//! recoverable: after each epoch the metrics line is appended (flushed) *first*, then the
//! checkpoint is written atomically. A crash between the two leaves one metrics line more than
//! the checkpoint knows; [`Session::resume`] drops such lines and replays the epoch, which the
//! seed derivation makes identical, so a resumed run's metrics equal an uninterrupted run's.
//!
//! A session that writes (a new run, a resume, a restart) holds the run's writer lock
//! ([`RunLock`]) for its whole life, so a run never has two writers. Before resuming, the
//! checkpoint, `metrics.jsonl` and `status.json` are checked against each other
//! ([`reconcile`]): where they disagree (history missing, repeated or ahead of the checkpoint) the
//! resume is refused with what was found, and only an explicit [`Session::restart`] starts over.

pub mod limits;
mod reconcile;

pub use limits::{LimitError, check_config, check_episodes, check_threads};

pub mod babi;

use crate::nn::Mat;
use crate::runs::{NamedTensor, NamedTensorRef, RunDir, RunError, RunLock, RunState, RunStatus};
use crate::train::ExperimentConfig;
use crate::train::trainer::{EpochMetrics, EvalReport, TrainError, Trainer, TrainerState};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum SessionError {
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error("{path}: {detail}")]
    Checkpoint { path: String, detail: String },
    #[error("run {0} has no checkpoint yet: train it first")]
    NoCheckpoint(String),
    #[error(transparent)]
    Limit(#[from] LimitError),
    #[error("run {0} was opened for reading only; resume it to train it")]
    ReadOnly(String),
    /// The run's files disagree; resuming would lose or repeat history.
    #[error(
        "run {run} cannot be resumed without losing history: {found}. \
         `commnet train --resume {run} --restart` would start it over at epoch 0, discarding {discard}"
    )]
    Inconsistent {
        run: String,
        found: String,
        discard: String,
    },
}

/// The `meta` object of a checkpoint archive.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CheckpointMeta {
    trainer: TrainerState,
    n_params: usize,
    n_opt: usize,
}

/// How a call to [`Session::train`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrainOutcome {
    /// All configured epochs are done.
    Finished,
    /// Stopped on request; a checkpoint of the exact point reached (mid-epoch) is saved.
    Stopped,
}

pub struct Session {
    pub run: RunDir,
    pub trainer: Trainer,
    /// The writer lock, held by sessions that write the run (`None` for a read-only
    /// [`Session::open`]).
    lock: Option<RunLock>,
}

fn ckpt_err(run: &RunDir, detail: impl Into<String>) -> SessionError {
    SessionError::Checkpoint {
        path: run
            .path()
            .join(crate::runs::CHECKPOINT_FILE)
            .display()
            .to_string(),
        detail: detail.into(),
    }
}

impl Session {
    /// Start a new run under `base` (its id is the preset name and seed, made unique), writing
    /// its resolved configuration before anything else.
    pub fn create(
        base: &Path,
        cfg: ExperimentConfig,
        threads: usize,
    ) -> Result<Self, SessionError> {
        check_config(&cfg, threads)?;
        let trainer = Trainer::new(cfg, threads)?;
        let run =
            RunDir::create_unique(base, &format!("{}-s{}", trainer.cfg.name, trainer.cfg.seed))?;
        let lock = RunLock::acquire(&run)?;
        run.write_config(&trainer.cfg)?;
        run.write_status(&RunStatus::now(RunState::Running, 0, 0, None))?;
        Ok(Self {
            run,
            trainer,
            lock: Some(lock),
        })
    }

    /// Reopen a saved run with its latest checkpoint (or from scratch if it has none and has
    /// recorded nothing yet), dropping the one metrics line a crash may have recorded after that
    /// checkpoint. Takes the run's writer lock ([`RunError::Locked`] if another process trains
    /// it) and refuses with [`SessionError::Inconsistent`] when checkpoint, metrics and status
    /// disagree.
    pub fn resume(base: &Path, name_or_path: &str, threads: usize) -> Result<Self, SessionError> {
        let run = RunDir::resolve(base, name_or_path)?;
        let lock = RunLock::acquire(&run)?;
        let status = run.read_status()?;
        let cfg: ExperimentConfig = run.read_config()?;
        check_config(&cfg, threads)?;
        let mut trainer = Trainer::new(cfg, threads)?;
        let metrics = run.read_metrics::<serde_json::Value>()?;
        let has_checkpoint = run.has_checkpoint();
        if has_checkpoint {
            load_into(&run, &mut trainer)?;
        }
        let keep = reconcile::lines_to_keep(
            run.id(),
            &reconcile::Found {
                checkpoint: has_checkpoint.then_some(reconcile::CheckpointAt {
                    epoch: trainer.epoch,
                    update: trainer.update,
                    epoch_updates: trainer.progress.updates as u64,
                }),
                metrics: &metrics,
                status: status.as_ref(),
            },
        )?;
        if metrics.len() > keep {
            run.truncate_metrics(keep)?;
        }
        Ok(Self {
            run,
            trainer,
            lock: Some(lock),
        })
    }

    /// Start a saved run over at epoch 0 with its saved configuration, discarding its
    /// checkpoints and metrics (the explicit way out of a refused [`Session::resume`]).
    pub fn restart(base: &Path, name_or_path: &str, threads: usize) -> Result<Self, SessionError> {
        let run = RunDir::resolve(base, name_or_path)?;
        let lock = RunLock::acquire(&run)?;
        // A newer-format status is refused here too: this build must not rewrite it.
        run.read_status()?;
        let cfg: ExperimentConfig = run.read_config()?;
        check_config(&cfg, threads)?;
        let trainer = Trainer::new(cfg, threads)?;
        run.remove_checkpoints()?;
        run.truncate_metrics(0)?;
        run.write_status(&RunStatus::now(RunState::Running, 0, 0, None))?;
        Ok(Self {
            run,
            trainer,
            lock: Some(lock),
        })
    }

    /// Whether this session holds the run's writer lock.
    pub fn is_writer(&self) -> bool {
        self.lock.is_some()
    }

    /// Open a run's latest checkpoint for evaluation or playback (no metrics are touched).
    pub fn open(base: &Path, name_or_path: &str, threads: usize) -> Result<Self, SessionError> {
        let run = RunDir::resolve(base, name_or_path)?;
        let cfg: ExperimentConfig = run.read_config()?;
        check_config(&cfg, threads)?;
        let mut trainer = Trainer::new(cfg, threads)?;
        if !run.has_checkpoint() {
            return Err(SessionError::NoCheckpoint(run.id().to_string()));
        }
        load_into(&run, &mut trainer)?;
        Ok(Self {
            run,
            trainer,
            lock: None,
        })
    }

    /// Write the trainer's state as the run's checkpoint (atomically, keeping the previous one).
    pub fn save_checkpoint(&self) -> Result<(), SessionError> {
        let t = &self.trainer;
        let params = &t.model.params;
        let opt = t.optimizer_state();
        let pnames: Vec<String> = params
            .names()
            .iter()
            .map(|n| format!("param/{n}"))
            .collect();
        let onames: Vec<String> = (0..opt.len()).map(|i| format!("opt/{i}")).collect();
        let mut tensors: Vec<NamedTensorRef<'_>> = Vec::with_capacity(pnames.len() + onames.len());
        for (n, m) in pnames.iter().zip(params.values()) {
            tensors.push(NamedTensorRef {
                name: n,
                rows: m.nrows(),
                cols: m.ncols(),
                data: m.as_slice(),
            });
        }
        for (n, m) in onames.iter().zip(&opt) {
            tensors.push(NamedTensorRef {
                name: n,
                rows: m.nrows(),
                cols: m.ncols(),
                data: m.as_slice(),
            });
        }
        let meta = CheckpointMeta {
            trainer: t.state(),
            n_params: pnames.len(),
            n_opt: onames.len(),
        };
        let meta = serde_json::to_value(&meta).map_err(|e| ckpt_err(&self.run, e.to_string()))?;
        self.run.save_checkpoint(&meta, &tensors)?;
        Ok(())
    }

    /// Train until the configured number of epochs or until `stop` is raised. After every epoch:
    /// metrics line, then checkpoint, then status. `on_epoch` sees each epoch's metrics,
    /// `on_update` each update's (index in epoch, stats).
    pub fn train(
        &mut self,
        stop: &AtomicBool,
        mut on_epoch: impl FnMut(&EpochMetrics, &Trainer),
        mut on_update: impl FnMut(&Trainer, u64, &crate::train::rollout::ShardStats),
    ) -> Result<TrainOutcome, SessionError> {
        if self.lock.is_none() {
            return Err(SessionError::ReadOnly(self.run.id().to_string()));
        }
        let total = self.trainer.cfg.train.epochs;
        while self.trainer.epoch < total {
            let res = self.trainer.run_epoch(stop, &mut on_update);
            let m = match res {
                Ok(Some(m)) => m,
                Ok(None) => {
                    // Keep the partial epoch: the checkpoint holds its progress, so a resume
                    // finishes it exactly as an uninterrupted run would.
                    self.save_checkpoint()?;
                    self.set_status(
                        RunState::Stopped,
                        Some("stopped; resume continues exactly from here".into()),
                    )?;
                    return Ok(TrainOutcome::Stopped);
                }
                Err(e) => {
                    self.set_status(
                        RunState::Failed,
                        Some(format!("{e}; the last good checkpoint is kept")),
                    )?;
                    return Err(e.into());
                }
            };
            self.run.append_metric(&m)?;
            self.save_checkpoint()?;
            self.set_status(RunState::Running, None)?;
            on_epoch(&m, &self.trainer);
        }
        self.set_status(RunState::Finished, None)?;
        Ok(TrainOutcome::Finished)
    }

    pub fn set_status(&self, state: RunState, message: Option<String>) -> Result<(), SessionError> {
        self.run.write_status(&RunStatus::now(
            state,
            self.trainer.epoch,
            self.trainer.update,
            message,
        ))?;
        Ok(())
    }

    /// Evaluate at the final curriculum and append the report to the run's `evals.jsonl`.
    pub fn evaluate(
        &self,
        episodes: usize,
        eval_seed: u64,
        greedy: bool,
    ) -> Result<EvalReport, SessionError> {
        let r = self.trainer.evaluate_with(episodes, eval_seed, 1.0, greedy);
        #[derive(Serialize)]
        struct Line<'a> {
            epoch: usize,
            eval_seed: u64,
            greedy: bool,
            #[serde(flatten)]
            report: &'a EvalReport,
        }
        let line = Line {
            epoch: self.trainer.epoch,
            eval_seed,
            greedy,
            report: &r,
        };
        self.run.append_eval(&line)?;
        Ok(r)
    }
}

fn load_into(run: &RunDir, trainer: &mut Trainer) -> Result<(), SessionError> {
    let (meta, tensors) = run.load_checkpoint()?;
    let meta: CheckpointMeta = serde_json::from_value(meta)
        .map_err(|e| ckpt_err(run, format!("bad checkpoint header: {e}")))?;
    let to_mat = |t: NamedTensor| Mat::from_vec(t.rows, t.cols, t.data);
    let mut params = Vec::new();
    let mut opt = Vec::new();
    for t in tensors {
        if let Some(n) = t.name.strip_prefix("param/") {
            params.push((
                n.to_string(),
                to_mat(NamedTensor {
                    name: String::new(),
                    ..t
                }),
            ));
        } else if let Some(i) = t.name.strip_prefix("opt/") {
            let i: usize = i
                .parse()
                .map_err(|_| ckpt_err(run, format!("bad tensor name `{}`", t.name)))?;
            opt.push((i, to_mat(t)));
        } else {
            return Err(ckpt_err(run, format!("unexpected tensor `{}`", t.name)));
        }
    }
    if params.len() != meta.n_params || opt.len() != meta.n_opt {
        return Err(ckpt_err(run, "tensor count does not match the header"));
    }
    opt.sort_by_key(|(i, _)| *i);
    trainer
        .restore(
            &meta.trainer,
            params,
            opt.into_iter().map(|(_, m)| m).collect(),
        )
        .map_err(|e| ckpt_err(run, e.to_string()))?;
    Ok(())
}
