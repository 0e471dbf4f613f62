//! One run of a table, brought to its end: trained (or resumed) through the same session as
//! `commnet train`, then its final checkpoint evaluated as `commnet eval` does, the report kept
//! in the run's `evals.jsonl`.
//!
//! Every step looks at the records first, so calling it again does nothing more than what is
//! missing: a finished run is not trained, an evaluated one not evaluated. A run that was
//! stopped or killed resumes from its checkpoint, which the session makes exact.

use super::ReproError;
use super::records::{EVAL_SEED, RunIndex, final_eval, is_finished};
use crate::runs::RunError;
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
/// hold both.
pub fn ensure(
    dir: &Path,
    cfg: &ExperimentConfig,
    threads: usize,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<Outcome, ReproError> {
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
