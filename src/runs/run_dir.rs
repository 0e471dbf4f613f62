//! One saved run: the directory `saved_runs/<run-id>/` and the files in it.
//!
//! | file                  | written how                         | contents                          |
//! |-----------------------|-------------------------------------|-----------------------------------|
//! | `config.json`         | atomic replace                      | `{"format_version": 1, "config": ...}` |
//! | `status.json`         | atomic replace                      | `{"format_version": 1, "status": ...}` |
//! | `metrics.jsonl`       | appended + fsynced, one line/epoch  | one JSON value per line           |
//! | `checkpoint.bin`      | atomic replace (tensor archive)     | see [`super::archive`]            |
//! | `checkpoint.prev.bin` | the previous `checkpoint.bin`       | see [`super::archive`]            |
//! | `<name>/`             | [`RunDir::subdir`]                  | artifacts (`analysis/`, `episodes/`) |
//!
//! The rules that make runs survive crashes and Ctrl-C:
//!
//! * a run directory is created with `create_dir`, which fails if it exists,
//!   so starting a run can never overwrite an earlier one;
//! * whole files are only ever replaced atomically (see [`super::atomic`]),
//!   so each is always either its complete old or its complete new version;
//! * metrics are appended and fsynced one line per epoch, so at most the
//!   line being written when the process died is lost, and a line cut short
//!   that way is recognised and skipped instead of failing the whole file;
//! * the previous checkpoint is kept until the new one is complete, so a
//!   crash at any moment leaves at least one loadable checkpoint.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

use super::atomic::{parent_dir, sync_dir};
use super::error::{Result, RunError};
use super::status::RunStatus;
use super::versioned::{read_versioned, read_versioned_value, write_versioned};

/// Run configuration, `{"format_version": 1, "config": ...}`.
pub const CONFIG_FILE: &str = "config.json";
/// Lifecycle status, `{"format_version": 1, "status": ...}`.
pub const STATUS_FILE: &str = "status.json";
/// Per-epoch metrics, JSON Lines.
pub const METRICS_FILE: &str = "metrics.jsonl";
/// The latest checkpoint (tensor archive).
pub const CHECKPOINT_FILE: &str = "checkpoint.bin";
/// The checkpoint before the latest one.
pub const CHECKPOINT_PREV_FILE: &str = "checkpoint.prev.bin";

/// Whether `name` can be a run id or artifact directory name: one plain path
/// component, not hidden (hidden names are reserved for temp files and are
/// skipped by listing), no separators or control characters.
pub(crate) fn is_valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 200
        && !name.starts_with('.')
        && !name
            .chars()
            .any(|c| c == '/' || c == '\\' || c.is_control())
}

/// Checks that an output file the user asked for (`play --out`) may be
/// written at `path`: never inside a run folder (where it could replace the
/// run's own files), and never over an existing file unless `force`.
///
/// [`RunError::InsideRun`] or [`RunError::AlreadyExists`]; a parent folder
/// that does not exist is left for the write itself to report.
pub fn check_output_path(path: &Path, force: bool) -> Result<()> {
    if let Ok(parent) = fs::canonicalize(parent_dir(path)) {
        for dir in parent.ancestors() {
            if is_run_folder(dir) {
                return Err(RunError::InsideRun {
                    path: path.to_path_buf(),
                    run: dir.to_path_buf(),
                });
            }
        }
    }
    if !force && fs::symlink_metadata(path).is_ok() {
        return Err(RunError::AlreadyExists {
            path: path.to_path_buf(),
        });
    }
    Ok(())
}

/// Whether `dir` is a saved run: a `config.json` together with any other
/// file only a run has (a lone `config.json` is common in other folders).
fn is_run_folder(dir: &Path) -> bool {
    let has = |f: &str| fs::symlink_metadata(dir.join(f)).is_ok();
    has(CONFIG_FILE)
        && [
            STATUS_FILE,
            METRICS_FILE,
            CHECKPOINT_FILE,
            CHECKPOINT_PREV_FILE,
            super::lock::LOCK_FILE,
        ]
        .iter()
        .any(|f| has(f))
}

/// A saved run's directory. Cheap to clone; holds no open files.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    path: PathBuf,
    id: String,
}

/// Returns `stem` if `base/stem` does not exist yet, otherwise the first of
/// `stem-2`, `stem-3`, ... that does not.
///
/// This only *suggests* a free id: another process may take it before
/// [`RunDir::create`] runs, in which case `create` still refuses with
/// [`RunError::AlreadyExists`] (see [`RunDir::create_unique`]).
pub fn unique_id(base: &Path, stem: &str) -> String {
    let free = |id: &str| fs::symlink_metadata(base.join(id)).is_err();
    if free(stem) {
        return stem.to_string();
    }
    for n in 2..=u64::MAX {
        let candidate = format!("{stem}-{n}");
        if free(&candidate) {
            return candidate;
        }
    }
    format!("{stem}-{}", super::status::unix_now())
}

impl RunDir {
    /// Creates the new, empty run directory `base/id`, creating `base` if
    /// needed.
    ///
    /// Fails with [`RunError::AlreadyExists`] if `base/id` exists in any
    /// form: a saved run is never overwritten or merged into. The check and
    /// the creation are one system call, so this is race-free.
    pub fn create(base: &Path, id: &str) -> Result<RunDir> {
        let path = base.join(id);
        if !is_valid_name(id) {
            return Err(RunError::invalid_input(
                &path,
                format!("invalid run id {id:?}"),
            ));
        }
        let base_existed = base.is_dir();
        fs::create_dir_all(base).map_err(|e| RunError::io(base, e))?;
        if !base_existed {
            sync_dir(parent_dir(base))?;
        }
        match fs::create_dir(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                return Err(RunError::AlreadyExists { path });
            }
            Err(e) => return Err(RunError::io(&path, e)),
        }
        sync_dir(base)?;
        Ok(RunDir {
            path,
            id: id.to_string(),
        })
    }

    /// Creates a new run directory named [`unique_id`]`(base, stem)`,
    /// retrying if another process takes that id first.
    pub fn create_unique(base: &Path, stem: &str) -> Result<RunDir> {
        let mut last = None;
        for _ in 0..100 {
            match RunDir::create(base, &unique_id(base, stem)) {
                Err(e @ RunError::AlreadyExists { .. }) => last = Some(e),
                other => return other,
            }
        }
        Err(last.unwrap_or_else(|| RunError::AlreadyExists {
            path: base.join(stem),
        }))
    }

    /// Opens an existing run directory. [`RunError::NotFound`] if `path` is
    /// missing or not a directory. Nothing is read or checked yet: a run
    /// with damaged files can still be opened, inspected and deleted.
    pub fn open(path: &Path) -> Result<RunDir> {
        let meta = fs::metadata(path).map_err(|e| RunError::io_or_not_found(path, e))?;
        if !meta.is_dir() {
            return Err(RunError::NotFound {
                path: path.to_path_buf(),
            });
        }
        let id = match path.file_name() {
            Some(name) => name.to_string_lossy().into_owned(),
            None => fs::canonicalize(path)
                .ok()
                .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                .unwrap_or_else(|| path.display().to_string()),
        };
        Ok(RunDir {
            path: path.to_path_buf(),
            id,
        })
    }

    /// Opens a run given either a bare run id (looked up under `base`
    /// first) or a path to the run directory.
    pub fn resolve(base: &Path, name_or_path: &str) -> Result<RunDir> {
        let bare = is_valid_name(name_or_path);
        if bare {
            let under = base.join(name_or_path);
            if under.is_dir() {
                return RunDir::open(&under);
            }
        }
        let p = Path::new(name_or_path);
        if p.is_dir() {
            return RunDir::open(p);
        }
        Err(RunError::NotFound {
            path: if bare {
                base.join(name_or_path)
            } else {
                p.to_path_buf()
            },
        })
    }

    /// The run directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The run id (the directory's name).
    pub fn id(&self) -> &str {
        &self.id
    }

    pub(crate) fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    // ---- config -------------------------------------------------------

    /// Atomically writes `config.json` as
    /// `{"format_version": 1, "config": <cfg>}`, pretty-printed.
    pub fn write_config<T: Serialize>(&self, cfg: &T) -> Result<()> {
        write_versioned(&self.file(CONFIG_FILE), "config", cfg)
    }

    /// Reads `config.json`.
    ///
    /// The version is checked first: missing is [`RunError::Corrupt`]
    /// ("no format_version"), newer is [`RunError::NewerFormat`], older is
    /// [`RunError::OlderFormat`]. A `config` that does not deserialise as
    /// `T` is [`RunError::Corrupt`] with serde's message (which names an
    /// unknown or missing field, with line and column).
    pub fn read_config<T: DeserializeOwned>(&self) -> Result<T> {
        read_versioned(&self.file(CONFIG_FILE), "config")
    }

    /// The `config` object of `config.json` as raw JSON, after the same
    /// version checks as [`RunDir::read_config`]. For listing runs without
    /// knowing the config type (or when it has changed since).
    pub fn read_config_value(&self) -> Result<Value> {
        read_versioned_value(&self.file(CONFIG_FILE), "config")
    }

    // ---- status -------------------------------------------------------

    /// Atomically writes `status.json`.
    pub fn write_status(&self, s: &RunStatus) -> Result<()> {
        write_versioned(&self.file(STATUS_FILE), "status", s)
    }

    /// Reads `status.json`; `Ok(None)` if it does not exist yet.
    pub fn read_status(&self) -> Result<Option<RunStatus>> {
        match read_versioned(&self.file(STATUS_FILE), "status") {
            Ok(s) => Ok(Some(s)),
            Err(RunError::NotFound { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }

    // ---- artifacts ----------------------------------------------------

    /// The artifact directory `<run>/<name>/` (e.g. `analysis`,
    /// `episodes`), created if needed. [`RunError::Symlink`] if it is a
    /// symbolic link: artifacts are written into the run folder, never
    /// through a link to somewhere else.
    pub fn subdir(&self, name: &str) -> Result<PathBuf> {
        let dir = self.path.join(name);
        if !is_valid_name(name) {
            return Err(RunError::invalid_input(
                &dir,
                format!("invalid artifact directory name {name:?}"),
            ));
        }
        RunError::refuse_symlink(&dir)?;
        if !dir.is_dir() {
            fs::create_dir_all(&dir).map_err(|e| RunError::io(&dir, e))?;
            sync_dir(&self.path)?;
        }
        Ok(dir)
    }

    // ---- deletion -----------------------------------------------------

    /// Whether the directory holds any of the files only a run has.
    fn looks_like_run(&self) -> bool {
        [
            CONFIG_FILE,
            METRICS_FILE,
            CHECKPOINT_FILE,
            CHECKPOINT_PREV_FILE,
        ]
        .iter()
        .any(|f| fs::symlink_metadata(self.file(f)).is_ok())
    }

    /// Removes the run directory and everything in it (the UI calls this
    /// only after the user confirmed).
    ///
    /// As a guard against deleting an arbitrary folder through a mistyped
    /// path, this refuses with [`RunError::Corrupt`] unless the directory
    /// contains `config.json`, `metrics.jsonl` or a checkpoint, and with
    /// [`RunError::Locked`] while another process trains the run.
    pub fn delete(self) -> Result<()> {
        if !self.looks_like_run() {
            return Err(RunError::corrupt(
                &self.path,
                format!(
                    "does not look like a run directory (no {CONFIG_FILE}, {METRICS_FILE} \
                     or {CHECKPOINT_FILE}); refusing to delete it"
                ),
            ));
        }
        // Deleting a run that is being trained would pull its files from
        // under the writer: take the writer lock (refusing while it is
        // held) and keep it until the folder is gone.
        let _lock = super::lock::RunLock::acquire(&self)?;
        fs::remove_dir_all(&self.path).map_err(|e| RunError::io(&self.path, e))?;
        sync_dir(parent_dir(&self.path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runs::archive::write_archive;
    use crate::runs::status::RunState;
    use serde::Deserialize;
    use serde_json::json;

    #[derive(Serialize, Deserialize, Debug, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Cfg {
        agents: usize,
        lr: f64,
        name: String,
    }

    fn cfg() -> Cfg {
        Cfg {
            agents: 5,
            lr: 0.003,
            name: "traffic".into(),
        }
    }

    use crate::runs::test_support::{Metric, metric, msg_names, new_run};

    #[test]
    fn create_makes_base_and_run_dir() {
        let tmp = tempfile::tempdir().unwrap();
        let base = tmp.path().join("saved_runs");
        let run = RunDir::create(&base, "first").unwrap();
        assert!(run.path().is_dir());
        assert_eq!(run.path(), base.join("first"));
        assert_eq!(run.id(), "first");
    }

    #[test]
    fn create_on_existing_id_is_already_exists_and_old_content_untouched() {
        let (base, run) = new_run();
        run.write_config(&cfg()).unwrap();
        run.append_metric(&metric(1)).unwrap();
        let before = fs::read(run.path().join(CONFIG_FILE)).unwrap();
        let err = RunDir::create(base.path(), "run").unwrap_err();
        assert!(matches!(err, RunError::AlreadyExists { .. }), "{err:?}");
        msg_names(&err, "run");
        assert_eq!(fs::read(run.path().join(CONFIG_FILE)).unwrap(), before);
        assert_eq!(run.read_metrics::<Metric>().unwrap(), vec![metric(1)]);
        // A plain file in the way counts as existing too.
        fs::write(base.path().join("file"), b"x").unwrap();
        assert!(matches!(
            RunDir::create(base.path(), "file"),
            Err(RunError::AlreadyExists { .. })
        ));
        assert_eq!(fs::read(base.path().join("file")).unwrap(), b"x");
    }

    #[test]
    fn create_rejects_ids_that_are_not_a_single_name() {
        let base = tempfile::tempdir().unwrap();
        for bad in ["", ".", "..", "a/b", "../escape", ".hidden", "x\ny"] {
            let err = RunDir::create(base.path(), bad).unwrap_err();
            assert!(matches!(err, RunError::Io { .. }), "{bad:?}: {err:?}");
        }
        assert_eq!(fs::read_dir(base.path()).unwrap().count(), 0);
    }

    #[test]
    fn unique_id_skips_existing_names() {
        let base = tempfile::tempdir().unwrap();
        assert_eq!(unique_id(base.path(), "exp"), "exp");
        RunDir::create(base.path(), "exp").unwrap();
        assert_eq!(unique_id(base.path(), "exp"), "exp-2");
        RunDir::create(base.path(), "exp-2").unwrap();
        fs::write(base.path().join("exp-3"), b"a file also counts").unwrap();
        assert_eq!(unique_id(base.path(), "exp"), "exp-4");
        let r = RunDir::create_unique(base.path(), "exp").unwrap();
        assert_eq!(r.id(), "exp-4");
        // Missing base: the stem itself is free.
        assert_eq!(unique_id(&base.path().join("missing"), "exp"), "exp");
    }

    #[test]
    fn open_and_resolve() {
        let (base, run) = new_run();
        let opened = RunDir::open(run.path()).unwrap();
        assert_eq!(opened, run);
        let by_id = RunDir::resolve(base.path(), "run").unwrap();
        assert_eq!(by_id.path(), run.path());
        let by_path = RunDir::resolve(base.path(), &run.path().display().to_string()).unwrap();
        assert_eq!(by_path.id(), "run");
        let err = RunDir::resolve(base.path(), "nope").unwrap_err();
        assert!(matches!(err, RunError::NotFound { .. }));
        msg_names(&err, "nope");
        let err = RunDir::open(&base.path().join("nope")).unwrap_err();
        assert!(matches!(err, RunError::NotFound { .. }));
        fs::write(base.path().join("plain"), b"").unwrap();
        assert!(matches!(
            RunDir::open(&base.path().join("plain")),
            Err(RunError::NotFound { .. })
        ));
    }

    #[test]
    fn config_round_trip_and_envelope() {
        let (_base, run) = new_run();
        run.write_config(&cfg()).unwrap();
        assert_eq!(run.read_config::<Cfg>().unwrap(), cfg());
        let text = fs::read_to_string(run.path().join(CONFIG_FILE)).unwrap();
        assert!(
            text.starts_with("{\n  \"format_version\": 1,\n  \"config\": {\n    \"agents\": 5,"),
            "{text}"
        );
        assert!(text.ends_with("}\n"));
        let raw: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(raw["format_version"], 1);
        assert_eq!(raw["config"]["agents"], 5);
        assert_eq!(run.read_config_value().unwrap()["name"], "traffic");
        // Rewriting replaces it.
        let mut c = cfg();
        c.agents = 10;
        run.write_config(&c).unwrap();
        assert_eq!(run.read_config::<Cfg>().unwrap().agents, 10);
    }

    #[test]
    fn config_newer_format_is_newer_format_naming_the_file() {
        let (_base, run) = new_run();
        fs::write(
            run.path().join(CONFIG_FILE),
            r#"{"format_version": 99, "config": {"whatever": true}}"#,
        )
        .unwrap();
        let err = run.read_config::<Cfg>().unwrap_err();
        assert!(
            matches!(
                err,
                RunError::NewerFormat {
                    found: 99,
                    supported: 1,
                    ..
                }
            ),
            "{err:?}"
        );
        let msg = msg_names(&err, "config.json");
        assert!(msg.contains("version 99"), "{msg}");
        assert!(matches!(
            run.read_config_value(),
            Err(RunError::NewerFormat { .. })
        ));
    }

    #[test]
    fn config_older_missing_or_bad_version_is_an_error() {
        let (_base, run) = new_run();
        let p = run.path().join(CONFIG_FILE);
        fs::write(&p, r#"{"format_version": 0, "config": {}}"#).unwrap();
        assert!(matches!(
            run.read_config::<Cfg>(),
            Err(RunError::OlderFormat { found: 0, .. })
        ));
        fs::write(&p, r#"{"config": {}}"#).unwrap();
        let err = run.read_config::<Cfg>().unwrap_err();
        assert!(matches!(err, RunError::Corrupt { .. }));
        assert!(msg_names(&err, "config.json").contains("no format_version"));
        fs::write(&p, r#"{"format_version": "one", "config": {}}"#).unwrap();
        assert!(matches!(
            run.read_config::<Cfg>(),
            Err(RunError::Corrupt { .. })
        ));
        fs::write(&p, r#"{"format_version": 1}"#).unwrap();
        let err = run.read_config::<Cfg>().unwrap_err();
        assert!(err.to_string().contains("no config"), "{err}");
        fs::write(&p, r#"{"format_version": 1, "config": {"agen"#).unwrap();
        let err = run.read_config::<Cfg>().unwrap_err();
        assert!(matches!(err, RunError::Corrupt { .. }));
        msg_names(&err, "config.json");
        let err = RunDir::create(&run.path().join("x"), "y")
            .and_then(|r| r.read_config::<Cfg>())
            .unwrap_err();
        assert!(matches!(err, RunError::NotFound { .. }), "{err:?}");
    }

    #[test]
    fn config_unknown_field_is_corrupt_naming_the_field() {
        let (_base, run) = new_run();
        fs::write(
            run.path().join(CONFIG_FILE),
            r#"{"format_version": 1, "config": {"agents": 5, "lr": 0.1, "name": "x", "bogus_knob": 3}}"#,
        )
        .unwrap();
        let err = run.read_config::<Cfg>().unwrap_err();
        assert!(matches!(err, RunError::Corrupt { .. }), "{err:?}");
        let msg = msg_names(&err, "config.json");
        assert!(msg.contains("bogus_knob"), "{msg}");
        // The raw value is still readable for listing.
        assert_eq!(run.read_config_value().unwrap()["bogus_knob"], 3);
    }

    #[test]
    fn config_wrong_type_is_corrupt_with_position() {
        let (_base, run) = new_run();
        fs::write(
            run.path().join(CONFIG_FILE),
            "{\n  \"format_version\": 1,\n  \"config\": {\"agents\": \"five\", \"lr\": 0.1, \"name\": \"x\"}\n}\n",
        )
        .unwrap();
        let msg = run.read_config::<Cfg>().unwrap_err().to_string();
        assert!(
            msg.contains("config.json: corrupt: config: invalid type"),
            "{msg}"
        );
        assert!(msg.contains("line 3"), "{msg}");
    }

    #[test]
    fn status_round_trip_and_missing_is_none() {
        let (_base, run) = new_run();
        assert_eq!(run.read_status().unwrap(), None);
        let s = RunStatus::now(RunState::Paused, 3, 1200, Some("paused by user".into()));
        run.write_status(&s).unwrap();
        assert_eq!(run.read_status().unwrap(), Some(s.clone()));
        let raw = fs::read_to_string(run.path().join(STATUS_FILE)).unwrap();
        assert!(raw.contains("\"paused\""), "{raw}");
        let done = RunStatus {
            state: RunState::Finished,
            message: None,
            ..s
        };
        run.write_status(&done).unwrap();
        assert_eq!(run.read_status().unwrap(), Some(done));
        fs::write(
            run.path().join(STATUS_FILE),
            b"{\"format_version\": 1, \"status\": 7}",
        )
        .unwrap();
        let err = run.read_status().unwrap_err();
        msg_names(&err, "status.json");
    }

    #[test]
    fn subdir_creates_artifact_directories() {
        let (_base, run) = new_run();
        let a = run.subdir("analysis").unwrap();
        assert!(a.is_dir());
        assert_eq!(a, run.path().join("analysis"));
        fs::write(a.join("pca.json"), b"{}").unwrap();
        // Asking again keeps what is there.
        assert_eq!(run.subdir("analysis").unwrap(), a);
        assert!(a.join("pca.json").exists());
        assert!(run.subdir("../outside").is_err());
        assert!(run.subdir("").is_err());
    }

    #[test]
    fn delete_refuses_a_directory_that_is_not_a_run() {
        let tmp = tempfile::tempdir().unwrap();
        let precious = tmp.path().join("my_documents");
        fs::create_dir(&precious).unwrap();
        fs::write(precious.join("thesis.tex"), b"do not lose").unwrap();
        let dir = RunDir::open(&precious).unwrap();
        let err = dir.delete().unwrap_err();
        assert!(matches!(err, RunError::Corrupt { .. }), "{err:?}");
        msg_names(&err, "my_documents");
        assert_eq!(
            fs::read(precious.join("thesis.tex")).unwrap(),
            b"do not lose"
        );
    }

    #[test]
    fn delete_removes_a_run() {
        let (base, run) = new_run();
        run.write_config(&cfg()).unwrap();
        run.subdir("episodes").unwrap();
        let path = run.path().to_path_buf();
        run.delete().unwrap();
        assert!(!path.exists());
        assert!(base.path().is_dir());
        // A run that only has metrics (config write never happened) also
        // counts as a run.
        let r = RunDir::create(base.path(), "m").unwrap();
        r.append_metric(&metric(1)).unwrap();
        r.delete().unwrap();
        // So does one with only a checkpoint.
        let r = RunDir::create(base.path(), "c").unwrap();
        write_archive(&r.path().join(CHECKPOINT_FILE), &json!({}), &[]).unwrap();
        r.delete().unwrap();
        assert_eq!(fs::read_dir(base.path()).unwrap().count(), 0);
    }
}
