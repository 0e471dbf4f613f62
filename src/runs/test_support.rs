//! Fixtures shared by the unit tests of the run-file modules.

use super::{RunDir, RunError};
use serde::{Deserialize, Serialize};

/// A minimal metrics line.
#[derive(Serialize, Deserialize, Debug, PartialEq, Clone)]
pub(super) struct Metric {
    pub epoch: usize,
    pub reward: f64,
}

pub(super) fn metric(epoch: usize) -> Metric {
    Metric {
        epoch,
        reward: epoch as f64 * -0.5,
    }
}

/// A fresh run folder `run` in a temporary base folder (kept alive by the returned guard).
pub(super) fn new_run() -> (tempfile::TempDir, RunDir) {
    let base = tempfile::tempdir().unwrap();
    let run = RunDir::create(base.path(), "run").unwrap();
    (base, run)
}

/// The error's message, asserting that it names `file`.
pub(super) fn msg_names(err: &RunError, file: &str) -> String {
    let msg = err.to_string();
    assert!(msg.contains(file), "message does not name {file}: {msg}");
    msg
}
