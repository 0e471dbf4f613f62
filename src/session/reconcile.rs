//! Does a run's history agree with its checkpoint?
//!
//! After every epoch a session appends the metrics line, then saves the checkpoint, then the
//! status. So a healthy run, whatever moment it was stopped or killed at, has
//!
//! * metrics lines for epochs `1, 2, ..., n` in order, each once;
//! * a checkpoint after `k` whole epochs with `n == k` (the usual case: the last line is the
//!   checkpoint's last whole epoch and its `updates` count matches), or `n == k + 1` (killed
//!   between the metrics line and the checkpoint: that line is dropped and the epoch replayed,
//!   bit for bit);
//! * a status that is not ahead of the checkpoint (a failed run's status may be: it records
//!   where training stopped, while the checkpoint is the last good one).
//!
//! No checkpoint at all is only a fresh run when at most the first epoch's line was recorded. Anything else means
//! history was lost, repeated or edited, and continuing would bake the damage in: the resume is
//! refused with what was found.

use super::SessionError;
use crate::runs::{RunState, RunStatus};
use serde_json::Value;

/// Where the loaded checkpoint stands.
pub(crate) struct CheckpointAt {
    /// Whole epochs done.
    pub epoch: usize,
    /// Updates done in total, including those of a partly done epoch.
    pub update: u64,
    /// Updates done in the partly done epoch (0 at an epoch boundary).
    pub epoch_updates: u64,
}

/// What the run's files hold.
pub(crate) struct Found<'a> {
    pub checkpoint: Option<CheckpointAt>,
    pub metrics: &'a [Value],
    pub status: Option<&'a RunStatus>,
}

fn refuse(run: &str, found: String, discard: String) -> SessionError {
    SessionError::Inconsistent {
        run: run.to_string(),
        found,
        discard,
    }
}

fn epochs_word(n: usize) -> String {
    if n == 1 {
        "1 recorded epoch".into()
    } else {
        format!("{n} recorded epochs")
    }
}

/// The number of metrics lines to keep for the resume, or the refusal.
pub(crate) fn lines_to_keep(run: &str, f: &Found<'_>) -> Result<usize, SessionError> {
    let n = f.metrics.len();
    let discard_all = |ckpt: bool| {
        let mut what = String::new();
        if ckpt {
            what.push_str("the checkpoint and ");
        }
        what.push_str(&epochs_word(n));
        what
    };
    // Epochs must be 1, 2, ..., n.
    for (i, m) in f.metrics.iter().enumerate() {
        let got = m.get("epoch").and_then(Value::as_u64);
        if got != Some(i as u64 + 1) {
            let shown = got.map_or_else(|| "no epoch".to_string(), |e| format!("epoch {e}"));
            return Err(refuse(
                run,
                format!(
                    "metrics.jsonl line {} records {shown} where epoch {} belongs (epochs repeated, \
                     missing or out of order)",
                    i + 1,
                    i + 1
                ),
                discard_all(f.checkpoint.is_some()),
            ));
        }
    }
    let status_updates = f
        .status
        .filter(|s| s.state != RunState::Failed)
        .map(|s| s.updates_done);
    let Some(c) = &f.checkpoint else {
        let status_says = f.status.map_or(0, |s| s.updates_done);
        // Killed between the first metrics line and the first checkpoint: replay epoch 1.
        if n <= 1 && status_says == 0 {
            return Ok(0);
        }
        return Err(refuse(
            run,
            format!(
                "checkpoint.bin and checkpoint.prev.bin are missing, but metrics.jsonl records {n} \
                 epoch(s) and status.json says update {status_says}"
            ),
            epochs_word(n),
        ));
    };
    if n < c.epoch {
        return Err(refuse(
            run,
            format!(
                "the checkpoint is at epoch {} (update {}) but metrics.jsonl records only {n} \
                 epoch(s): epochs {}..={} are missing",
                c.epoch,
                c.update,
                n + 1,
                c.epoch
            ),
            discard_all(true),
        ));
    }
    if n > c.epoch + 1 {
        return Err(refuse(
            run,
            format!(
                "metrics.jsonl records {n} epochs but the checkpoint is at epoch {} (update {}): \
                 epochs {}..={n} have no checkpoint",
                c.epoch,
                c.update,
                c.epoch + 2
            ),
            discard_all(true),
        ));
    }
    if c.epoch > 0 {
        let last = &f.metrics[c.epoch - 1];
        let at_boundary = c.update - c.epoch_updates.min(c.update);
        let recorded = last.get("updates").and_then(Value::as_u64);
        if recorded != Some(at_boundary) {
            return Err(refuse(
                run,
                format!(
                    "metrics.jsonl says epoch {} ended at update {}, but the checkpoint says {}",
                    c.epoch,
                    recorded.map_or_else(|| "(none)".to_string(), |u| u.to_string()),
                    at_boundary
                ),
                discard_all(true),
            ));
        }
    }
    if let Some(s) = status_updates
        && s > c.update
    {
        return Err(refuse(
            run,
            format!(
                "status.json says update {s} but the checkpoint is at update {}: the checkpoint is \
                 older than the run",
                c.update
            ),
            discard_all(true),
        ));
    }
    Ok(c.epoch)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    const UPE: u64 = 10;

    fn lines(epochs: &[u64]) -> Vec<Value> {
        epochs
            .iter()
            .map(|&e| json!({"epoch": e, "updates": e * UPE}))
            .collect()
    }

    fn at(epoch: usize, extra: u64) -> Option<CheckpointAt> {
        Some(CheckpointAt {
            epoch,
            update: epoch as u64 * UPE + extra,
            epoch_updates: extra,
        })
    }

    fn status(state: RunState, updates: u64) -> RunStatus {
        RunStatus::now(state, 0, updates, None)
    }

    fn keep(c: Option<CheckpointAt>, m: &[u64], s: Option<&RunStatus>) -> Result<usize, String> {
        let m = lines(m);
        lines_to_keep(
            "r",
            &Found {
                checkpoint: c,
                metrics: &m,
                status: s,
            },
        )
        .map_err(|e| e.to_string())
    }

    #[test]
    fn healthy_states_resume() {
        assert_eq!(keep(None, &[], None), Ok(0));
        let st = status(RunState::Running, 0);
        assert_eq!(keep(None, &[], Some(&st)), Ok(0));
        // Killed between the first metrics line and the first checkpoint.
        assert_eq!(keep(None, &[1], Some(&st)), Ok(0));
        assert_eq!(keep(at(3, 0), &[1, 2, 3], None), Ok(3));
        // Killed between the metrics line and the checkpoint.
        assert_eq!(keep(at(3, 0), &[1, 2, 3, 4], None), Ok(3));
        // Stopped mid-epoch.
        let st = status(RunState::Stopped, 34);
        assert_eq!(keep(at(3, 4), &[1, 2, 3], Some(&st)), Ok(3));
        // A failed run's status may be ahead of its last good checkpoint.
        let st = status(RunState::Failed, 39);
        assert_eq!(keep(at(3, 0), &[1, 2, 3], Some(&st)), Ok(3));
    }

    #[test]
    fn lost_or_repeated_history_is_refused_saying_what_restart_discards() {
        let st = status(RunState::Running, 80);
        let e = keep(None, &[1, 2, 3, 4, 5, 6, 7, 8], Some(&st)).unwrap_err();
        assert!(
            e.contains("checkpoint.bin and checkpoint.prev.bin are missing"),
            "{e}"
        );
        assert!(e.contains("--restart"), "{e}");
        assert!(e.contains("discarding 8 recorded epochs"), "{e}");
        let e = keep(None, &[], Some(&st)).unwrap_err();
        assert!(e.contains("status.json says update 80"), "{e}");
        // Metrics truncated, emptied or deleted.
        let e = keep(at(8, 0), &[1], None).unwrap_err();
        assert!(e.contains("epochs 2..=8 are missing"), "{e}");
        assert!(
            e.contains("discarding the checkpoint and 1 recorded epoch"),
            "{e}"
        );
        let e = keep(at(8, 0), &[], None).unwrap_err();
        assert!(e.contains("records only 0 epoch(s)"), "{e}");
        // Two writers' lines.
        let e = keep(at(12, 0), &[1, 2, 3, 4, 5, 5, 6], None).unwrap_err();
        assert!(e.contains("line 6 records epoch 5"), "{e}");
        let e = keep(at(2, 0), &[1, 5], None).unwrap_err();
        assert!(e.contains("line 2 records epoch 5"), "{e}");
        // History ahead of the checkpoint.
        let e = keep(at(2, 0), &[1, 2, 3, 4], None).unwrap_err();
        assert!(e.contains("epochs 4..=4 have no checkpoint"), "{e}");
        // The checkpoint's update against the last metrics line.
        let mut m = lines(&[1, 2]);
        m[1]["updates"] = json!(25);
        let err = lines_to_keep(
            "r",
            &Found {
                checkpoint: at(2, 0),
                metrics: &m,
                status: None,
            },
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("epoch 2 ended at update 25, but the checkpoint says 20"),
            "{err}"
        );
        // A status ahead of the checkpoint.
        let st = status(RunState::Finished, 30);
        let e = keep(at(2, 0), &[1, 2], Some(&st)).unwrap_err();
        assert!(e.contains("status.json says update 30"), "{e}");
    }
}
