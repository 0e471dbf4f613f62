//! A bAbI training session: a [`BabiTrainer`] bound to a saved run, with the same run-directory
//! files and write order as [`super::Session`] (config first; after each epoch the metrics line,
//! then the checkpoint, then the status), so a resumed run equals an uninterrupted one.
//!
//! The checkpoint holds the current parameters (`param/`), the best-validation ones (`best/`),
//! Adam's moments (`m/`, `v/`) and a [`BabiState`] header.

use super::{SessionError, TrainOutcome};
use crate::babi::BabiDataConfig;
use crate::nn::Mat;
use crate::runs::{NamedTensorRef, RunDir, RunLock, RunState, RunStatus};
use crate::train::babi::{BabiConfig, BabiMetrics, BabiState, BabiTrainer, Split, Tally};
use crate::train::{ExperimentConfig, TaskConfig};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

pub struct BabiSession {
    pub run: RunDir,
    pub trainer: BabiTrainer,
    /// The run's writer lock, held by a training session (one writer per run) and released on
    /// drop; `None` for a session opened to evaluate.
    lock: Option<RunLock>,
}

/// A run's test errors, per task (the best-validation parameters).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BabiTestReport {
    pub epoch: usize,
    pub best_epoch: usize,
    pub test_error: f64,
    pub task_error: BTreeMap<usize, f64>,
    /// Training file of each task.
    pub train_files: BTreeMap<usize, PathBuf>,
}

fn babi_of(cfg: &ExperimentConfig) -> Result<BabiConfig, SessionError> {
    match &cfg.task {
        TaskConfig::Babi(b) => Ok(b.clone()),
        _ => Err(SessionError::Checkpoint {
            path: "config.json".into(),
            detail: "not a bAbI run".into(),
        }),
    }
}

/// `dir` when given, else the config's folder, else `COMMNET_BABI_DIR`.
fn with_dir(mut cfg: ExperimentConfig, dir: Option<&Path>) -> ExperimentConfig {
    if let TaskConfig::Babi(b) = &mut cfg.task {
        let env = std::env::var_os("COMMNET_BABI_DIR").map(PathBuf::from);
        b.data.dir = dir.map(Path::to_path_buf).or(b.data.dir.take()).or(env);
    }
    cfg
}

fn trainer(cfg: ExperimentConfig, threads: usize) -> Result<BabiTrainer, SessionError> {
    let babi = babi_of(&cfg)?;
    BabiTrainer::new(cfg, babi, threads).map_err(|e| SessionError::Checkpoint {
        path: "bAbI data".into(),
        detail: e.to_string(),
    })
}

impl BabiSession {
    /// Start a new run (the data folder resolved and saved in its config).
    pub fn create(
        base: &Path,
        cfg: ExperimentConfig,
        dir: Option<&Path>,
        threads: usize,
    ) -> Result<Self, SessionError> {
        let trainer = trainer(with_dir(cfg, dir), threads)?;
        let run =
            RunDir::create_unique(base, &format!("{}-s{}", trainer.cfg.name, trainer.cfg.seed))?;
        let lock = Some(RunLock::acquire(&run)?);
        run.write_config(&trainer.cfg)?;
        let s = Self { run, trainer, lock };
        s.set_status(RunState::Running, None)?;
        Ok(s)
    }

    /// Reopen a saved run at its latest checkpoint (metrics after it are dropped).
    pub fn resume(
        base: &Path,
        name_or_path: &str,
        dir: Option<&Path>,
        threads: usize,
    ) -> Result<Self, SessionError> {
        let mut s = Self::load(base, name_or_path, dir, threads, false)?;
        s.lock = Some(RunLock::acquire(&s.run)?);
        let kept = s.trainer.state.epoch;
        if s.run.read_metrics::<serde_json::Value>()?.len() > kept {
            s.run.truncate_metrics(kept)?;
        }
        Ok(s)
    }

    /// Open a run's latest checkpoint for evaluation.
    pub fn open(
        base: &Path,
        name_or_path: &str,
        dir: Option<&Path>,
        threads: usize,
    ) -> Result<Self, SessionError> {
        Self::load(base, name_or_path, dir, threads, true)
    }

    fn load(
        base: &Path,
        name_or_path: &str,
        dir: Option<&Path>,
        threads: usize,
        need_checkpoint: bool,
    ) -> Result<Self, SessionError> {
        let run = RunDir::resolve(base, name_or_path)?;
        let cfg: ExperimentConfig = run.read_config()?;
        let mut trainer = trainer(with_dir(cfg, dir), threads)?;
        if run.has_checkpoint() {
            let (meta, tensors) = run.load_checkpoint()?;
            let state: BabiState =
                serde_json::from_value(meta).map_err(|e| SessionError::Checkpoint {
                    path: run
                        .path()
                        .join(crate::runs::CHECKPOINT_FILE)
                        .display()
                        .to_string(),
                    detail: format!("bad checkpoint header: {e}"),
                })?;
            let tensors = tensors
                .into_iter()
                .map(|t| (t.name, Mat::from_vec(t.rows, t.cols, t.data)))
                .collect();
            trainer
                .restore(state, tensors)
                .map_err(|e| SessionError::Checkpoint {
                    path: run
                        .path()
                        .join(crate::runs::CHECKPOINT_FILE)
                        .display()
                        .to_string(),
                    detail: e.to_string(),
                })?;
        } else if need_checkpoint {
            return Err(SessionError::NoCheckpoint(run.id().to_string()));
        }
        Ok(Self {
            run,
            trainer,
            lock: None,
        })
    }

    pub fn save_checkpoint(&self) -> Result<(), SessionError> {
        let t = &self.trainer;
        let names = t.model.params.names();
        let (m, v) = t.moments();
        let mut owned = Vec::new();
        for (kind, mats) in [
            ("param", t.model.params.values()),
            ("best", t.best.values()),
            ("m", m),
            ("v", v),
        ] {
            for (n, x) in names.iter().zip(mats) {
                owned.push((format!("{kind}/{n}"), x));
            }
        }
        let tensors: Vec<NamedTensorRef<'_>> = owned
            .iter()
            .map(|(n, x)| NamedTensorRef {
                name: n,
                rows: x.nrows(),
                cols: x.ncols(),
                data: x.as_slice(),
            })
            .collect();
        let meta = serde_json::to_value(&t.state).map_err(|e| SessionError::Checkpoint {
            path: self.run.path().display().to_string(),
            detail: e.to_string(),
        })?;
        self.run.save_checkpoint(&meta, &tensors)?;
        Ok(())
    }

    pub fn set_status(&self, state: RunState, message: Option<String>) -> Result<(), SessionError> {
        let s = &self.trainer.state;
        self.run.write_status(&RunStatus::now(
            state,
            s.epoch,
            (s.epoch * self.trainer.batches_per_epoch() + s.batch) as u64,
            message,
        ))?;
        Ok(())
    }

    /// Train to the configured epochs or until `stop`; after every epoch: metrics line, then
    /// checkpoint, then status.
    pub fn train(
        &mut self,
        stop: &AtomicBool,
        mut on_epoch: impl FnMut(&BabiMetrics),
    ) -> Result<TrainOutcome, SessionError> {
        let total = self.trainer.babi.train.epochs;
        while self.trainer.state.epoch < total {
            let m = match self.trainer.run_epoch(stop) {
                Ok(Some(m)) => m,
                Ok(None) => {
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
                    return Err(SessionError::Checkpoint {
                        path: self.run.path().display().to_string(),
                        detail: e.to_string(),
                    });
                }
            };
            self.run.append_metric(&m)?;
            self.save_checkpoint()?;
            self.set_status(RunState::Running, None)?;
            on_epoch(&m);
        }
        self.set_status(RunState::Finished, None)?;
        Ok(TrainOutcome::Finished)
    }

    /// Test error per task with the best-validation parameters, appended to `evals.jsonl`.
    pub fn test(&mut self) -> Result<BabiTestReport, SessionError> {
        let t: Tally = self.trainer.evaluate(Split::Test, true);
        let data = &self.trainer.data;
        let mut train_files = BTreeMap::new();
        for f in &data.files {
            // The training files come first, one per task.
            train_files.entry(f.task).or_insert_with(|| f.path.clone());
        }
        let r = BabiTestReport {
            epoch: self.trainer.state.epoch,
            best_epoch: self.trainer.state.best_epoch,
            test_error: t.error(),
            task_error: t.task_errors(),
            train_files,
        };
        self.run.append_eval(&r)?;
        Ok(r)
    }
}

/// Whether a saved run is a bAbI run (its config's task).
pub fn is_babi_run(base: &Path, name_or_path: &str) -> bool {
    RunDir::resolve(base, name_or_path)
        .and_then(|r| r.read_config_value())
        .is_ok_and(|v| v.pointer("/task/name").and_then(|n| n.as_str()) == Some("babi"))
}

/// The data settings of a config, if it is a bAbI one.
pub fn data_config(cfg: &ExperimentConfig) -> Option<&BabiDataConfig> {
    match &cfg.task {
        TaskConfig::Babi(b) => Some(&b.data),
        _ => None,
    }
}
