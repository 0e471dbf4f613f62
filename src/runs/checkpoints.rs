//! Checkpoints of a run: `checkpoint.bin` and the one before it,
//! `checkpoint.prev.bin` (tensor archives, see [`super::archive`]).
//!
//! The previous checkpoint is kept until the new one is complete, so a crash
//! at any moment leaves at least one loadable checkpoint.

use std::fs;
use std::io;

use serde_json::Value;

use super::archive::{
    Archive, NamedTensor, NamedTensorRef, RunIdentity, encode_archive, fnv1a64, read_archive_full,
};
use super::atomic::sync_dir;
use super::atomic::{commit_temp, write_temp};
use super::error::{Result, RunError};
use super::run_dir::{CHECKPOINT_FILE, CHECKPOINT_PREV_FILE, RunDir};
use std::path::Path;

impl RunDir {
    /// This run's identity as checkpoints record it: the run id and the
    /// FNV-1a-64 hash of its `config` object (serialised canonically), so a
    /// checkpoint is tied to both the folder and the configuration it
    /// trained under.
    pub fn identity(&self) -> Result<RunIdentity> {
        let cfg = self.read_config_value()?;
        let bytes = serde_json::to_vec(&cfg).map_err(|e| {
            RunError::corrupt(&self.file(super::run_dir::CONFIG_FILE), e.to_string())
        })?;
        Ok(RunIdentity {
            id: self.id().to_string(),
            config_hash: format!("{:016x}", fnv1a64(&bytes)),
        })
    }

    /// Saves a checkpoint as `checkpoint.bin` (a tensor archive, see
    /// [`super::archive`]), keeping the one it replaces as
    /// `checkpoint.prev.bin`.
    ///
    /// Order of operations, so that a crash at any moment leaves at least
    /// one valid checkpoint: the new archive is written and fsynced to a
    /// temp file first; only then is `checkpoint.bin` renamed to
    /// `checkpoint.prev.bin` and the temp file renamed to `checkpoint.bin`.
    pub fn save_checkpoint(&self, meta: &Value, tensors: &[NamedTensorRef<'_>]) -> Result<()> {
        let cur = self.file(CHECKPOINT_FILE);
        let prev = self.file(CHECKPOINT_PREV_FILE);
        // A run without a readable config cannot be resumed anyway; its
        // checkpoint is saved without identity rather than not at all.
        let identity = self.identity().ok();
        let bytes = encode_archive(meta, identity.as_ref(), tensors)
            .map_err(|d| RunError::corrupt(&cur, d))?;
        let tmp = write_temp(&cur, &bytes)?;
        match fs::rename(&cur, &prev) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => {
                let _ = fs::remove_file(&tmp);
                return Err(RunError::io(&prev, e));
            }
        }
        commit_temp(&tmp, &cur)
    }

    /// Loads `checkpoint.bin`, or `checkpoint.prev.bin` if the former is
    /// missing (a crash between the two renames of
    /// [`RunDir::save_checkpoint`]). A damaged `checkpoint.bin` is an error
    /// naming it, not a silent fallback to older weights; use
    /// [`RunDir::load_previous_checkpoint`] to fall back deliberately.
    /// [`RunError::NotFound`] (naming `checkpoint.bin`) if there is neither.
    ///
    /// A checkpoint that records another run's identity (copied in from
    /// another run) is [`RunError::ForeignCheckpoint`]; one without an
    /// identity (archive version 1) is accepted.
    pub fn load_checkpoint(&self) -> Result<(Value, Vec<NamedTensor>)> {
        let cur = self.file(CHECKPOINT_FILE);
        match self.read_own(&cur) {
            Err(RunError::NotFound { path }) => {
                let prev = self.file(CHECKPOINT_PREV_FILE);
                if prev.exists() {
                    self.read_own(&prev)
                } else {
                    Err(RunError::NotFound { path })
                }
            }
            other => other,
        }
    }

    /// Loads `checkpoint.prev.bin`, the checkpoint before the latest (with
    /// the same identity check).
    pub fn load_previous_checkpoint(&self) -> Result<(Value, Vec<NamedTensor>)> {
        self.read_own(&self.file(CHECKPOINT_PREV_FILE))
    }

    /// Reads an archive and checks it was saved for this run.
    fn read_own(&self, path: &Path) -> Result<(Value, Vec<NamedTensor>)> {
        let Archive {
            meta,
            identity,
            tensors,
        } = read_archive_full(path)?;
        if let Some(found) = identity {
            let mine = self.identity()?;
            if found != mine {
                return Err(RunError::ForeignCheckpoint {
                    path: path.to_path_buf(),
                    found_id: found.id,
                    found_hash: found.config_hash,
                    id: mine.id,
                    hash: mine.config_hash,
                });
            }
        }
        Ok((meta, tensors))
    }

    /// Removes both checkpoints (starting a run over). Missing ones are
    /// fine.
    pub fn remove_checkpoints(&self) -> Result<()> {
        for f in [CHECKPOINT_FILE, CHECKPOINT_PREV_FILE] {
            let p = self.file(f);
            match fs::remove_file(&p) {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => return Err(RunError::io(&p, e)),
            }
        }
        sync_dir(self.path())
    }

    /// Removes `checkpoint.prev.bin` (kept only as a fallback while a run trains); true if
    /// there was one.
    pub fn remove_previous_checkpoint(&self) -> Result<bool> {
        let p = self.file(CHECKPOINT_PREV_FILE);
        match fs::remove_file(&p) {
            Ok(()) => {
                sync_dir(self.path())?;
                Ok(true)
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(false),
            Err(e) => Err(RunError::io(&p, e)),
        }
    }

    /// Whether there is a checkpoint to load (current or previous).
    pub fn has_checkpoint(&self) -> bool {
        self.file(CHECKPOINT_FILE).is_file() || self.file(CHECKPOINT_PREV_FILE).is_file()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn new_run() -> (tempfile::TempDir, RunDir) {
        let base = tempfile::tempdir().unwrap();
        let run = RunDir::create(base.path(), "run").unwrap();
        (base, run)
    }

    fn msg_names(err: &RunError, file: &str) -> String {
        let msg = err.to_string();
        assert!(msg.contains(file), "message does not name {file}: {msg}");
        msg
    }

    fn tensors(v: f32) -> Vec<NamedTensor> {
        vec![
            NamedTensor {
                name: "w".into(),
                rows: 2,
                cols: 2,
                data: vec![v, v + 1.0, v + 2.0, v + 3.0],
            },
            NamedTensor {
                name: "b".into(),
                rows: 0,
                cols: 2,
                data: vec![],
            },
        ]
    }

    fn save(run: &RunDir, epoch: u64) {
        let t = tensors(epoch as f32);
        let refs: Vec<_> = t.iter().map(NamedTensor::as_ref).collect();
        run.save_checkpoint(&json!({ "epoch": epoch }), &refs)
            .unwrap();
    }

    #[test]
    fn checkpoint_save_keeps_previous_and_falls_back_to_it() {
        let (_base, run) = new_run();
        assert!(!run.has_checkpoint());
        let err = run.load_checkpoint().unwrap_err();
        assert!(matches!(err, RunError::NotFound { .. }));
        msg_names(&err, "checkpoint.bin");

        save(&run, 1);
        assert!(run.has_checkpoint());
        assert!(!run.path().join(CHECKPOINT_PREV_FILE).exists());
        save(&run, 2);
        let (meta, t) = run.load_checkpoint().unwrap();
        assert_eq!(meta["epoch"], 2);
        assert_eq!(t, tensors(2.0));
        let (meta, _) = run.load_previous_checkpoint().unwrap();
        assert_eq!(meta["epoch"], 1);
        save(&run, 3);
        assert_eq!(run.load_previous_checkpoint().unwrap().0["epoch"], 2);

        // Crash between the two renames: only the previous one is left.
        fs::remove_file(run.path().join(CHECKPOINT_FILE)).unwrap();
        assert!(run.has_checkpoint());
        let (meta, t) = run.load_checkpoint().unwrap();
        assert_eq!(meta["epoch"], 2);
        assert_eq!(t, tensors(2.0));

        // Saving again from that state works and leaves no temp files.
        save(&run, 4);
        assert_eq!(run.load_checkpoint().unwrap().0["epoch"], 4);
        let mut names: Vec<String> = fs::read_dir(run.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, [CHECKPOINT_FILE, CHECKPOINT_PREV_FILE]);
    }

    #[test]
    fn checkpoint_corrupt_current_is_reported_not_silently_skipped() {
        let (_base, run) = new_run();
        save(&run, 1);
        save(&run, 2);
        let p = run.path().join(CHECKPOINT_FILE);
        let bytes = fs::read(&p).unwrap();
        fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let err = run.load_checkpoint().unwrap_err();
        assert!(matches!(err, RunError::Corrupt { .. }), "{err:?}");
        msg_names(&err, "checkpoint.bin");
        assert_eq!(run.load_previous_checkpoint().unwrap().0["epoch"], 1);
    }

    #[test]
    fn checkpoint_shape_mismatch_is_refused_and_keeps_old() {
        let (_base, run) = new_run();
        save(&run, 1);
        let data = [1.0f32];
        let bad = NamedTensorRef {
            name: "w",
            rows: 3,
            cols: 3,
            data: &data,
        };
        assert!(run.save_checkpoint(&json!({}), &[bad]).is_err());
        assert_eq!(run.load_checkpoint().unwrap().0["epoch"], 1);
        assert!(!run.path().join(CHECKPOINT_PREV_FILE).exists());
    }
}
