//! The one error type of the `runs` module.
//!
//! Every variant carries the path of the file or directory it is about, and
//! every message starts with that path. A user looking at a broken run in the
//! workbench must be able to tell *which* file is damaged and *how*, without
//! a debugger: "saved_runs/x/metrics.jsonl: corrupt: line 7: ..." rather than
//! "invalid type: string". Nothing in this module panics on bad input; it
//! returns one of these instead.

use std::io;
use std::path::{Path, PathBuf};

/// What went wrong while reading or writing a saved run.
#[derive(thiserror::Error, Debug)]
pub enum RunError {
    /// The operating system refused an operation (permissions, disk full...).
    ///
    /// The message includes the OS error text as well as returning it from
    /// `source()`, because the workbench shows errors with plain `{}`.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The file exists but its contents are damaged: truncated, bad
    /// checksum, invalid JSON, a field of the wrong type...
    #[error("{}: corrupt: {detail}", path.display())]
    Corrupt { path: PathBuf, detail: String },
    /// The file was written by a newer build; reading it anyway could
    /// silently misinterpret it, so we refuse.
    #[error(
        "{}: written by a newer format (version {found}); this build reads up to {supported}",
        path.display()
    )]
    NewerFormat {
        path: PathBuf,
        found: u32,
        supported: u32,
    },
    /// The file was written by an older format that this build no longer
    /// reads.
    #[error(
        "{}: written by an older format (version {found}); this build reads version {supported}",
        path.display()
    )]
    OlderFormat {
        path: PathBuf,
        found: u32,
        supported: u32,
    },
    /// A required file or directory does not exist.
    #[error("{}: not found", path.display())]
    NotFound { path: PathBuf },
    /// The target already exists; we never overwrite a saved run.
    #[error("{}: already exists (refusing to overwrite)", path.display())]
    AlreadyExists { path: PathBuf },
    /// Another process holds the run's writer lock: a run has exactly one
    /// writer, so training, resuming or deleting it must wait.
    #[error(
        "{}: run {id} is being trained by process {}; wait for it to finish or stop it (Ctrl-C) first",
        path.display(),
        pid.map_or_else(|| "(unknown pid)".to_string(), |p| p.to_string())
    )]
    Locked {
        path: PathBuf,
        id: String,
        pid: Option<u32>,
    },
    /// A checkpoint saved for another run (copied in by hand): training
    /// on it would mix two runs' histories.
    #[error(
        "{}: belongs to run {found_id} (config hash {found_hash}), not to this run {id} (config hash {hash}); \
         it was copied from another run. Put the run's own checkpoint back, or start over with --restart",
        path.display()
    )]
    ForeignCheckpoint {
        path: PathBuf,
        found_id: String,
        found_hash: String,
        id: String,
        hash: String,
    },
    /// A file or folder of a run is a symbolic link: writing through it
    /// would write outside the runs folder.
    #[error(
        "{}: is a symbolic link; refusing to write through it (replace it with a plain file or folder)",
        path.display()
    )]
    Symlink { path: PathBuf },
    /// An output file asked for inside a run folder, which holds only the
    /// run's own files.
    #[error(
        "{}: is inside the run folder {}, which holds only the run's own files; write it elsewhere",
        path.display(),
        run.display()
    )]
    InsideRun { path: PathBuf, run: PathBuf },
}

/// `Result` with [`RunError`].
pub type Result<T> = std::result::Result<T, RunError>;

impl RunError {
    /// The file or directory this error is about.
    pub fn path(&self) -> &Path {
        match self {
            RunError::Io { path, .. }
            | RunError::Corrupt { path, .. }
            | RunError::NewerFormat { path, .. }
            | RunError::OlderFormat { path, .. }
            | RunError::NotFound { path }
            | RunError::AlreadyExists { path }
            | RunError::Locked { path, .. }
            | RunError::ForeignCheckpoint { path, .. }
            | RunError::Symlink { path }
            | RunError::InsideRun { path, .. } => path,
        }
    }

    /// Wraps an I/O error, keeping the path it happened on.
    pub(crate) fn io(path: &Path, source: io::Error) -> RunError {
        RunError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// Like [`RunError::io`], but a missing file becomes [`RunError::NotFound`].
    pub(crate) fn io_or_not_found(path: &Path, source: io::Error) -> RunError {
        if source.kind() == io::ErrorKind::NotFound {
            RunError::NotFound {
                path: path.to_path_buf(),
            }
        } else {
            RunError::io(path, source)
        }
    }

    /// [`RunError::Symlink`] if `path` is a symbolic link (a missing path
    /// is fine: it will be created as a plain file).
    pub(crate) fn refuse_symlink(path: &Path) -> Result<()> {
        match std::fs::symlink_metadata(path) {
            Ok(m) if m.file_type().is_symlink() => Err(RunError::Symlink {
                path: path.to_path_buf(),
            }),
            _ => Ok(()),
        }
    }

    pub(crate) fn corrupt(path: &Path, detail: impl Into<String>) -> RunError {
        RunError::Corrupt {
            path: path.to_path_buf(),
            detail: detail.into(),
        }
    }

    /// An invalid argument (e.g. a run id containing `/`), reported as an
    /// I/O error of kind `InvalidInput` on the path it would have touched.
    pub(crate) fn invalid_input(path: &Path, what: impl Into<String>) -> RunError {
        RunError::io(
            path,
            io::Error::new(io::ErrorKind::InvalidInput, what.into()),
        )
    }
}
