//! Saved runs: `saved_runs/<run-id>/` on disk.
//!
//! Training runs for hours and can be interrupted at any moment (Ctrl-C, a
//! crash, a power cut). This module is the only code that touches the files
//! of a saved run, and it guarantees:
//!
//! * **nothing already saved is lost or overwritten**: a new run never
//!   reuses an existing directory ([`RunDir::create`] fails with
//!   [`RunError::AlreadyExists`]), and the previous checkpoint is kept until
//!   a new one is complete;
//! * **every whole-file write is atomic** ([`atomic_write`]: temp file in the
//!   same directory, fsync, rename, fsync the directory), so each file is
//!   always either its complete old or complete new version;
//! * **metrics are append-only JSON Lines**, flushed and fsynced one line
//!   per epoch, so a crash costs at most the epoch being written;
//! * **damage is reported, never a panic**: a corrupt, truncated or
//!   newer-format file gives a [`RunError`] whose message names the file and
//!   says what is wrong.
//!
//! The checkpoint format is documented in [`archive`]; the files of a run
//! in [`run_dir`].

pub mod archive;
pub mod atomic;
mod checkpoints;
pub mod error;
pub mod list;
pub mod lock;
pub mod metrics;
pub mod run_dir;
pub mod status;
#[cfg(test)]
mod test_support;
mod versioned;

/// The on-disk format version written by this build, for checkpoint
/// archives and for the `format_version` field of `config.json` and
/// `status.json`. Bump it whenever a layout changes; readers refuse newer
/// files ([`RunError::NewerFormat`]) rather than guess.
pub const FORMAT_VERSION: u32 = 1;

pub use archive::{
    Archive, NamedTensor, NamedTensorRef, RunIdentity, read_archive, read_archive_full,
    write_archive,
};
pub use atomic::atomic_write;
pub use error::{Result, RunError};
pub use list::{RunListing, RunSummary, list_runs};
pub use lock::{LOCK_FILE, RunLock};
pub use run_dir::{
    CHECKPOINT_FILE, CHECKPOINT_PREV_FILE, CONFIG_FILE, METRICS_FILE, RunDir, STATUS_FILE,
    check_output_path, unique_id,
};
pub use status::{RunState, RunStatus, unix_now};
