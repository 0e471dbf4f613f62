//! Crash-safe whole-file writes.
//!
//! A training run can be killed at any instant (Ctrl-C, OOM killer, power
//! loss). Writing a file in place (`File::create` + `write`) leaves a window
//! in which the old contents are gone and the new ones are incomplete, so a
//! crash there would destroy data that was already saved. Instead every
//! whole-file write here goes:
//!
//! 1. write the new contents to a temporary file *in the same directory*
//!    (`.<name>.tmp-<pid>-<n>`; same directory so the rename below cannot
//!    cross file systems),
//! 2. `fsync` the temporary file, so its data is on disk before it becomes
//!    visible under the real name,
//! 3. `rename` it over the target, which POSIX guarantees is atomic: a reader
//!    (or a reboot) sees either the complete old file or the complete new one,
//! 4. `fsync` the directory, so the rename itself survives a power loss.
//!
//! If anything fails before the rename, the temporary file is removed and the
//! target is untouched.

use std::fs::{self, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use super::error::{Result, RunError};

/// Distinguishes temp files of concurrent writers within one process (the
/// pid alone only distinguishes processes).
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Atomically replaces `path` with `bytes` (see the module docs for the
/// procedure and why).
///
/// After this returns `Ok`, the new contents are durable. If it returns
/// `Err` or the process dies midway, `path` still holds its previous
/// contents (or still does not exist).
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = write_temp(path, bytes)?;
    commit_temp(&tmp, path)
}

/// The directory containing `path` (`.` for a bare file name).
pub(crate) fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Step 1 and 2: writes `bytes` to a fresh, fsynced temporary file next to
/// `path` and returns its path. Nothing visible under `path` changes.
pub(crate) fn write_temp(path: &Path, bytes: &[u8]) -> Result<PathBuf> {
    let name = path
        .file_name()
        .ok_or_else(|| RunError::invalid_input(path, "not a file path"))?;
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = parent_dir(path).join(format!(
        ".{}.tmp-{}-{}",
        name.to_string_lossy(),
        std::process::id(),
        n
    ));
    let result = (|| -> io::Result<()> {
        let mut f = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    match result {
        Ok(()) => Ok(tmp),
        Err(e) => {
            // Best effort: never leave a half-written temp file behind.
            let _ = fs::remove_file(&tmp);
            Err(RunError::io(&tmp, e))
        }
    }
}

/// Steps 3 and 4: renames the temporary file over `path` and fsyncs the
/// directory. On failure the temporary file is removed.
pub(crate) fn commit_temp(tmp: &Path, path: &Path) -> Result<()> {
    if let Err(e) = fs::rename(tmp, path) {
        let _ = fs::remove_file(tmp);
        return Err(RunError::io(path, e));
    }
    sync_dir(parent_dir(path))
}

/// Makes directory entries (creations, renames, removals) in `dir` durable.
///
/// On non-Unix platforms directories cannot be opened for syncing; there this
/// is a no-op and we rely on the OS.
pub(crate) fn sync_dir(dir: &Path) -> Result<()> {
    #[cfg(unix)]
    {
        fs::File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|e| RunError::io(dir, e))
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names_in(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn atomic_write_creates_and_replaces_content_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("file.json");
        atomic_write(&p, b"first version, rather long").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"first version, rather long");
        atomic_write(&p, b"second").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"second");
        assert_eq!(names_in(dir.path()), vec!["file.json".to_string()]);
    }

    #[test]
    fn atomic_write_failure_leaves_target_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("keep.txt");
        atomic_write(&p, b"precious").unwrap();
        // Renaming a file over a non-empty directory fails: the target must
        // be left as it was and no temp file may remain.
        let blocker = dir.path().join("blocker");
        fs::create_dir(&blocker).unwrap();
        fs::write(blocker.join("x"), b"x").unwrap();
        let err = atomic_write(&blocker, b"new").unwrap_err();
        assert!(err.to_string().contains("blocker"), "{err}");
        assert_eq!(fs::read(&p).unwrap(), b"precious");
        assert_eq!(
            names_in(dir.path()),
            vec!["blocker".to_string(), "keep.txt".to_string()]
        );
    }

    #[test]
    fn atomic_write_into_missing_directory_is_an_error_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("nope").join("f.txt");
        let err = atomic_write(&p, b"x").unwrap_err();
        assert!(matches!(err, RunError::Io { .. }), "{err:?}");
        assert!(err.to_string().contains("nope"), "{err}");
    }
}
