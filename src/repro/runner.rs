//! One run of a table, brought to its end: trained (or resumed) through the same session as
//! `commnet train`, then its final checkpoint evaluated as `commnet eval` does, the report kept
//! in the run's `evals.jsonl`.
//!
//! Every step looks at the records first, so calling it again does nothing more than what is
//! missing: a finished run is not trained, an evaluated one not evaluated. A run that was
//! stopped or killed resumes from its checkpoint, which the session makes exact.

use super::ReproError;
use super::records::{EVAL_SEED, RunIndex, final_eval, is_babi, is_finished};
use crate::runs::{NamedTensorRef, RunDir, RunError, RunLock};
use crate::session::babi::BabiSession;
use crate::session::{Session, SessionError, TrainOutcome};
use crate::train::ExperimentConfig;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// Where the current run stands, for a progress line.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress<'a> {
    pub run: &'a str,
    /// Epoch being trained (1-based) of `epochs`.
    pub epoch: usize,
    pub epochs: usize,
    /// Updates done in it, of `updates_per_epoch`.
    pub update: u64,
    pub updates_per_epoch: usize,
    /// Seconds left in this run, from the pace of the updates trained so far in this call.
    pub eta_s: Option<f64>,
}

/// What [`ensure`] did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Outcome {
    pub run_id: String,
    /// How the training part went.
    pub training: Training,
    /// Whether an evaluation was run and recorded now.
    pub evaluated: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Training {
    /// Already finished in the records.
    AlreadyDone,
    /// A new run, trained to its end.
    Trained,
    /// An unfinished run, resumed to its end.
    Resumed,
    /// Stopped on request before its end (checkpoint saved; a later call resumes it).
    Stopped,
    /// Unfinished and being trained by another process (it holds the run's writer lock): left
    /// to it, and counted as unfinished until it ends.
    Busy,
}

/// Brings the run of `cfg` under `dir` to its end and evaluates it, unless the records already
/// hold both. `babi_dir` is the bAbI data folder, needed only when a bAbI run must be trained,
/// resumed or evaluated.
pub fn ensure(
    dir: &Path,
    cfg: &ExperimentConfig,
    threads: usize,
    babi_dir: Option<&Path>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<Outcome, ReproError> {
    if is_babi(cfg) {
        return ensure_babi(dir, cfg, threads, babi_dir, stop, progress);
    }
    let index = RunIndex::scan(dir);
    let found = index.find(cfg).cloned();
    let (run_id, training) = match found {
        Some(r) if is_finished(&r.run, &r.cfg) => (r.run.id().to_string(), Training::AlreadyDone),
        Some(r) => {
            let mut s = match Session::resume(dir, r.run.id(), threads) {
                Err(SessionError::Run(RunError::Locked { .. })) => {
                    return Ok(Outcome {
                        run_id: r.run.id().to_string(),
                        training: Training::Busy,
                        evaluated: false,
                    });
                }
                s => s?,
            };
            let done = train_session(&mut s, stop, progress)?;
            (
                s.run.id().to_string(),
                if done {
                    Training::Resumed
                } else {
                    Training::Stopped
                },
            )
        }
        None => {
            let mut s = Session::create(dir, cfg.clone(), threads)?;
            let done = train_session(&mut s, stop, progress)?;
            (
                s.run.id().to_string(),
                if done {
                    Training::Trained
                } else {
                    Training::Stopped
                },
            )
        }
    };
    if training == Training::Stopped {
        return Ok(Outcome {
            run_id,
            training,
            evaluated: false,
        });
    }
    let s = Session::open(dir, &run_id, threads)?;
    let episodes = s.trainer.cfg.train.eval_episodes;
    let evaluated = if final_eval(&s.run, &s.trainer.cfg, episodes)?.is_none() {
        s.evaluate(episodes, EVAL_SEED, false)?;
        true
    } else {
        false
    };
    Ok(Outcome {
        run_id,
        training,
        evaluated,
    })
}

/// Trains to the end or to `stop`; true when the end was reached.
fn train_session(
    s: &mut Session,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<bool, ReproError> {
    let id = s.run.id().to_string();
    let epochs = s.trainer.cfg.train.epochs;
    let upe = s.trainer.cfg.train.updates_per_epoch;
    let total = (epochs * upe) as u64;
    let first = s.trainer.update;
    let started = Instant::now();
    let outcome = s.train(
        stop,
        |_, _| {},
        |t, i, _| {
            let done_here = t.update.saturating_sub(first);
            let eta_s = (done_here > 0).then(|| {
                let per = started.elapsed().as_secs_f64() / done_here as f64;
                per * total.saturating_sub(t.update) as f64
            });
            progress(&Progress {
                run: &id,
                epoch: t.epoch + 1,
                epochs,
                update: i,
                updates_per_epoch: upe,
                eta_s,
            });
        },
    )?;
    Ok(outcome == TrainOutcome::Finished)
}

/// [`ensure`] for a bAbI run: its own session ([`BabiSession`]), the test report of its
/// best-validation parameters as `commnet eval` writes it.
fn ensure_babi(
    dir: &Path,
    cfg: &ExperimentConfig,
    threads: usize,
    babi_dir: Option<&Path>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<Outcome, ReproError> {
    let index = RunIndex::scan(dir);
    let found = index.find(cfg).cloned();
    let finished = found.as_ref().is_some_and(|r| is_finished(&r.run, &r.cfg));
    if let Some(r) = found.as_ref().filter(|_| finished)
        && final_eval(&r.run, &r.cfg, 0)?.is_some()
    {
        return Ok(Outcome {
            run_id: r.run.id().to_string(),
            training: Training::AlreadyDone,
            evaluated: false,
        });
    }
    let data = babi_dir.ok_or_else(|| ReproError::NoBabiData {
        preset: cfg.name.clone(),
        seed: cfg.seed,
    })?;
    let (run_id, training) = match found {
        Some(r) if finished => (r.run.id().to_string(), Training::AlreadyDone),
        Some(r) => {
            let mut s = match BabiSession::resume(dir, r.run.id(), Some(data), threads) {
                Err(SessionError::Run(RunError::Locked { .. })) => {
                    return Ok(Outcome {
                        run_id: r.run.id().to_string(),
                        training: Training::Busy,
                        evaluated: false,
                    });
                }
                s => s?,
            };
            let done = train_babi(&mut s, stop, progress)?;
            let t = if done {
                Training::Resumed
            } else {
                Training::Stopped
            };
            (s.run.id().to_string(), t)
        }
        None => {
            let mut s = BabiSession::create(dir, cfg.clone(), Some(data), threads)?;
            let done = train_babi(&mut s, stop, progress)?;
            let t = if done {
                Training::Trained
            } else {
                Training::Stopped
            };
            (s.run.id().to_string(), t)
        }
    };
    if training == Training::Stopped {
        return Ok(Outcome {
            run_id,
            training,
            evaluated: false,
        });
    }
    let mut s = BabiSession::open(dir, &run_id, Some(data), threads)?;
    let evaluated = if final_eval(&s.run, &s.trainer.cfg, 0)?.is_none() {
        s.test()?;
        true
    } else {
        false
    };
    Ok(Outcome {
        run_id,
        training,
        evaluated,
    })
}

/// Trains a bAbI run to the end or to `stop` (true when the end was reached); progress after
/// each epoch.
fn train_babi(
    s: &mut BabiSession,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<bool, ReproError> {
    let id = s.run.id().to_string();
    let epochs = s.trainer.babi.train.epochs;
    let batches = s.trainer.batches_per_epoch();
    let first = s.trainer.state.epoch;
    let started = Instant::now();
    let outcome = s.train(stop, |m| {
        let done_here = m.epoch.saturating_sub(first);
        let eta_s = (done_here > 0).then(|| {
            let per = started.elapsed().as_secs_f64() / done_here as f64;
            per * epochs.saturating_sub(m.epoch) as f64
        });
        progress(&Progress {
            run: &id,
            epoch: m.epoch,
            epochs,
            update: batches as u64,
            updates_per_epoch: batches,
            eta_s,
        });
    })?;
    Ok(outcome == TrainOutcome::Finished)
}

/// What [`compact`] removed from a record.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Compacted {
    /// Bytes the record's checkpoint files took before and after.
    pub bytes_before: u64,
    pub bytes_after: u64,
}

fn checkpoint_bytes(run: &RunDir) -> u64 {
    [
        crate::runs::CHECKPOINT_FILE,
        crate::runs::CHECKPOINT_PREV_FILE,
    ]
    .iter()
    .filter_map(|f| std::fs::metadata(run.path().join(f)).ok())
    .map(|m| m.len())
    .sum()
}

/// Whether a checkpoint tensor is optimiser state: RMSProp's or Adam's moments (`opt/`), or the
/// bAbI trainer's Adam moments (`m/`, `v/`).
fn is_optimiser_state(name: &str) -> bool {
    name.starts_with("opt/") || name.starts_with("m/") || name.starts_with("v/")
}

/// Shrinks a finished, evaluated record to what the records keep: no optimiser state and no
/// previous checkpoint (a finished run trains no further; evaluating or playing it reads only
/// its weights), and with `weights` false no checkpoint at all (the table needs only the
/// evaluation). A run that is unfinished, not yet evaluated or held by another process is left
/// alone (`None`). Doing it again changes nothing.
pub fn compact(dir: &Path, run_id: &str, weights: bool) -> Result<Option<Compacted>, ReproError> {
    let run = RunDir::resolve(dir, run_id)?;
    let cfg: ExperimentConfig = run.read_config()?;
    if !is_finished(&run, &cfg) || final_eval(&run, &cfg, cfg.train.eval_episodes)?.is_none() {
        return Ok(None);
    }
    let _lock = match RunLock::acquire(&run) {
        Ok(l) => l,
        Err(RunError::Locked { .. }) => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    let bytes_before = checkpoint_bytes(&run);
    if !weights {
        run.remove_checkpoints()?;
    } else if run.has_checkpoint() {
        let (mut meta, tensors) = run.load_checkpoint()?;
        if tensors.iter().any(|t| is_optimiser_state(&t.name)) {
            if let Some(n) = meta.get_mut("n_opt") {
                *n = 0.into();
            }
            let kept: Vec<NamedTensorRef<'_>> = tensors
                .iter()
                .filter(|t| !is_optimiser_state(&t.name))
                .map(|t| NamedTensorRef {
                    name: &t.name,
                    rows: t.rows,
                    cols: t.cols,
                    data: &t.data,
                })
                .collect();
            run.save_checkpoint(&meta, &kept)?;
        }
        run.remove_previous_checkpoint()?;
    }
    Ok(Some(Compacted {
        bytes_before,
        bytes_after: checkpoint_bytes(&run),
    }))
}
