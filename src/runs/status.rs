//! The run's lifecycle state, kept in `status.json`.
//!
//! The status is rewritten atomically on every change so that after a crash
//! the workbench can still tell how far a run got (and that it did not
//! finish cleanly: a run found in state `running` with no live trainer was
//! interrupted).

use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

/// Where a run is in its life.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RunState {
    Running,
    Paused,
    Finished,
    Stopped,
    Failed,
}

/// Contents of `status.json`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct RunStatus {
    pub state: RunState,
    pub epochs_done: usize,
    pub updates_done: u64,
    /// Free text, e.g. the error that made the run fail.
    pub message: Option<String>,
    /// Seconds since the Unix epoch when this status was written.
    pub updated_unix: u64,
}

impl RunStatus {
    /// A status stamped with the current time.
    pub fn now(
        state: RunState,
        epochs_done: usize,
        updates_done: u64,
        message: Option<String>,
    ) -> RunStatus {
        RunStatus {
            state,
            epochs_done,
            updates_done,
            message,
            updated_unix: unix_now(),
        }
    }
}

/// Seconds since the Unix epoch (0 if the clock is before 1970).
pub fn unix_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}
