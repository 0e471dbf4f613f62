//! One writer per run: an OS file lock on `<run>/.writer.lock`.
//!
//! Two processes training the same run would append the same epochs twice
//! and leave a checkpoint from whichever wrote last, so every writer
//! (training, resuming, restarting, deleting) first takes an exclusive lock
//! on the run's lock file and holds it for as long as it writes. The lock is
//! an advisory OS lock (`flock` on Unix, `LockFileEx` on Windows), so the
//! operating system drops it the moment the holder dies, even by `kill -9`:
//! a crashed run never stays locked. The holder's process id is written into
//! the file so that a refused writer can say who holds it.
//!
//! Taking the lock also clears the run's stale temporary files: while the
//! lock is held no other writer exists, so any `.<name>.tmp-<pid>-<n>` left
//! at the top of the run folder belongs to a writer that died mid-write.

use std::fs::{self, File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::PathBuf;
use std::time::Duration;

use super::error::{Result, RunError};
use super::run_dir::RunDir;

/// The lock file inside a run folder (hidden: it is not part of the run's
/// data and listing skips hidden names).
pub const LOCK_FILE: &str = ".writer.lock";

/// How often a writer tries the lock before giving up. A listing briefly
/// takes a shared lock to see whether the run is live; retrying for a short
/// moment keeps that probe from ever refusing a real writer.
const ATTEMPTS: u32 = 20;
const PAUSE: Duration = Duration::from_millis(10);

/// The exclusive writer lock of one run, released on drop.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

impl RunLock {
    /// Takes the writer lock of `run`, or fails with [`RunError::Locked`]
    /// naming the holder's process id. Removes stale temporary files once
    /// the lock is held.
    pub fn acquire(run: &RunDir) -> Result<RunLock> {
        let path = run.file(LOCK_FILE);
        RunError::refuse_symlink(&path)?;
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| RunError::io(&path, e))?;
        let mut attempt = 0;
        loop {
            match file.try_lock() {
                Ok(()) => break,
                Err(TryLockError::WouldBlock) if attempt + 1 < ATTEMPTS => {
                    attempt += 1;
                    std::thread::sleep(PAUSE);
                }
                Err(TryLockError::WouldBlock) => {
                    return Err(RunError::Locked {
                        pid: read_pid(&mut file),
                        path,
                        id: run.id().to_string(),
                    });
                }
                Err(TryLockError::Error(e)) => return Err(RunError::io(&path, e)),
            }
        }
        let pid = format!("{}\n", std::process::id());
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| file.write_all(pid.as_bytes()))
            .and_then(|()| file.sync_data())
            .map_err(|e| RunError::io(&path, e))?;
        remove_stale_temps(run);
        Ok(RunLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }

    /// The process id holding `run`'s writer lock, or `None` if no live
    /// process holds it (including a lock left by a killed process, which
    /// the OS has already dropped).
    pub fn holder(run: &RunDir) -> Option<u32> {
        let path = run.file(LOCK_FILE);
        let mut file = File::open(&path).ok()?;
        match file.try_lock_shared() {
            Ok(()) => {
                let _ = file.unlock();
                None
            }
            Err(TryLockError::WouldBlock) => Some(read_pid(&mut file).unwrap_or(0)),
            Err(TryLockError::Error(_)) => None,
        }
    }
}

/// The pid the holder wrote into the lock file (at most a few bytes read).
fn read_pid(file: &mut File) -> Option<u32> {
    let mut buf = [0u8; 16];
    file.seek(SeekFrom::Start(0)).ok()?;
    let n = file.read(&mut buf).ok()?;
    std::str::from_utf8(buf.get(..n)?).ok()?.trim().parse().ok()
}

/// Removes `.<name>.tmp-<pid>-<n>` files at the top of the run folder whose
/// pid is not this process's (best effort: a file that cannot be removed is
/// left, it is hidden and harmless).
fn remove_stale_temps(run: &RunDir) {
    let Ok(entries) = fs::read_dir(run.path()) else {
        return;
    };
    let me = std::process::id();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(pid) = temp_owner(&name)
            && pid != me
            && e.file_type().is_ok_and(|t| t.is_file())
        {
            let _ = fs::remove_file(e.path());
        }
    }
}

/// The writer pid of a temp file name `.<name>.tmp-<pid>-<n>`.
pub(crate) fn temp_owner(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?;
    let (_, tail) = rest.rsplit_once(".tmp-")?;
    let (pid, n) = tail.split_once('-')?;
    n.parse::<u64>().ok()?;
    pid.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_writer_is_refused_naming_the_holder_and_lock_is_released_on_drop() {
        let base = tempfile::tempdir().unwrap();
        let run = RunDir::create(base.path(), "r").unwrap();
        assert_eq!(RunLock::holder(&run), None);
        let lock = RunLock::acquire(&run).unwrap();
        assert_eq!(RunLock::holder(&run), Some(std::process::id()));
        let err = RunLock::acquire(&run).unwrap_err();
        assert!(matches!(err, RunError::Locked { pid: Some(p), .. } if p == std::process::id()));
        let msg = err.to_string();
        assert!(
            msg.contains(&format!(
                "run r is being trained by process {}",
                std::process::id()
            )),
            "{msg}"
        );
        drop(lock);
        assert_eq!(RunLock::holder(&run), None);
        RunLock::acquire(&run).unwrap();
    }

    #[test]
    fn taking_the_lock_removes_stale_temp_files_only() {
        let base = tempfile::tempdir().unwrap();
        let run = RunDir::create(base.path(), "r").unwrap();
        let stale = [".checkpoint.bin.tmp-999999-0", ".status.json.tmp-4-17"];
        for f in stale {
            fs::write(run.path().join(f), b"half").unwrap();
        }
        let mine = format!(".config.json.tmp-{}-3", std::process::id());
        for f in ["metrics.jsonl", ".hidden-note", "x.tmp-1-2", mine.as_str()] {
            fs::write(run.path().join(f), b"keep").unwrap();
        }
        let _lock = RunLock::acquire(&run).unwrap();
        let mut left: Vec<String> = fs::read_dir(run.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        let mut want = vec![
            LOCK_FILE.to_string(),
            ".hidden-note".into(),
            mine.clone(),
            "metrics.jsonl".into(),
            "x.tmp-1-2".into(),
        ];
        want.sort();
        assert_eq!(left, want);
    }

    #[test]
    fn temp_owner_parses_only_temp_names() {
        assert_eq!(temp_owner(".checkpoint.bin.tmp-123-0"), Some(123));
        assert_eq!(temp_owner(".a.tmp-b.tmp-7-9"), Some(7));
        assert_eq!(temp_owner("checkpoint.bin.tmp-123-0"), None);
        assert_eq!(temp_owner(".writer.lock"), None);
        assert_eq!(temp_owner(".x.tmp-12"), None);
    }
}
