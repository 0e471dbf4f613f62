//! Listing saved runs for the workbench's run browser.
//!
//! Listing must never hide a run: a run whose files are damaged is exactly
//! the one the user needs to see (to inspect, resume from the previous
//! checkpoint, or delete). So a broken run is listed with its error message
//! instead of being skipped, and nothing here panics or fails as a whole.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use serde_json::Value;

use super::lock::RunLock;
use super::run_dir::{
    CHECKPOINT_FILE, CHECKPOINT_PREV_FILE, CONFIG_FILE, METRICS_FILE, RunDir, STATUS_FILE,
};
use super::status::{RunState, RunStatus};

/// One entry of [`list_runs`].
#[derive(Clone, Debug)]
pub struct RunListing {
    /// The directory name.
    pub id: String,
    pub path: PathBuf,
    /// The run's summary, or the message of the first error met reading it
    /// (which names the damaged file).
    pub summary: std::result::Result<RunSummary, String>,
}

/// What the run browser shows about a readable run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// The `config` object of `config.json`, untyped so that runs saved by
    /// other versions of the config struct still list.
    pub config: Value,
    pub status: Option<RunStatus>,
    /// Number of metric lines (epochs recorded).
    pub epochs: usize,
    pub last_metric: Option<Value>,
    /// Latest modification time of the run directory and its files, in
    /// seconds since the Unix epoch (0 if unknown).
    pub modified_unix: u64,
    /// The process training the run right now (holding its writer lock).
    pub writer_pid: Option<u32>,
    /// What is wrong with the run's checkpoint, if anything: a damaged,
    /// newer-format or foreign `checkpoint.bin` is shown, not hidden behind
    /// a healthy-looking row. `None` when the checkpoint loads (or the run
    /// has none yet).
    pub damage: Option<String>,
}

impl RunSummary {
    /// The state to show: `status.json`'s, except that a run left
    /// `running` by a process that is gone (killed, crashed, power cut) is
    /// `interrupted`; `-` without a status.
    pub fn state_label(&self) -> &'static str {
        match self.status.as_ref().map(|s| s.state) {
            None => "-",
            Some(RunState::Running) if self.writer_pid.is_none() => "interrupted",
            Some(RunState::Running) => "running",
            Some(RunState::Paused) => "paused",
            Some(RunState::Finished) => "finished",
            Some(RunState::Stopped) => "stopped",
            Some(RunState::Failed) => "failed",
        }
    }
}

/// Lists the runs under `base`, sorted by id.
///
/// Every subdirectory whose name does not start with `.` is a run. A missing
/// or unreadable `base` gives an empty list (there is nothing to show);
/// plain files such as a README are ignored.
pub fn list_runs(base: &Path) -> Vec<RunListing> {
    let Ok(entries) = fs::read_dir(base) else {
        return Vec::new();
    };
    let mut out: Vec<RunListing> = entries
        .filter_map(|entry| entry.ok())
        .filter_map(|entry| {
            let id = entry.file_name().to_string_lossy().into_owned();
            let path = entry.path();
            if id.starts_with('.') || !path.is_dir() {
                return None;
            }
            let summary = summarize(&path).map_err(|e| e.to_string());
            Some(RunListing { id, path, summary })
        })
        .collect();
    out.sort_by(|a, b| a.id.cmp(&b.id));
    out
}

fn summarize(path: &Path) -> super::Result<RunSummary> {
    let run = RunDir::open(path)?;
    let config = run.read_config_value()?;
    let status = run.read_status()?;
    let mut metrics: Vec<Value> = run.read_metrics()?;
    let epochs = metrics.len();
    let last_metric = metrics.pop();
    let damage = if run.has_checkpoint() {
        run.load_checkpoint().err().map(|e| e.to_string())
    } else {
        None
    };
    Ok(RunSummary {
        config,
        status,
        epochs,
        last_metric,
        modified_unix: modified_unix(path),
        writer_pid: RunLock::holder(&run),
        damage,
    })
}

/// The newest mtime among the run directory and its known files.
fn modified_unix(dir: &Path) -> u64 {
    let mtime = |p: &Path| {
        fs::metadata(p)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
            .map(|d| d.as_secs())
            .unwrap_or(0)
    };
    [
        CONFIG_FILE,
        STATUS_FILE,
        METRICS_FILE,
        CHECKPOINT_FILE,
        CHECKPOINT_PREV_FILE,
    ]
    .iter()
    .map(|f| mtime(&dir.join(f)))
    .fold(mtime(dir), u64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn list_runs_missing_base_is_empty() {
        let tmp = tempfile::tempdir().unwrap();
        assert!(list_runs(&tmp.path().join("saved_runs")).is_empty());
    }

    #[test]
    fn list_runs_shows_good_and_corrupt_runs_sorted() {
        let tmp = tempfile::tempdir().unwrap();
        let base = tmp.path();

        let good = RunDir::create(base, "b-good").unwrap();
        good.write_config(&json!({"agents": 3})).unwrap();
        good.append_metric(&json!({"epoch": 1, "reward": -2.0}))
            .unwrap();
        good.append_metric(&json!({"epoch": 2, "reward": -1.0}))
            .unwrap();
        let status = RunStatus::now(RunState::Running, 2, 40, None);
        good.write_status(&status).unwrap();

        let bad = RunDir::create(base, "a-bad").unwrap();
        bad.write_config(&json!({"agents": 3})).unwrap();
        fs::write(bad.path().join(METRICS_FILE), "{\"epoch\":1}\nnot json\n").unwrap();

        let newer = RunDir::create(base, "c-newer").unwrap();
        fs::write(
            newer.path().join(CONFIG_FILE),
            r#"{"format_version": 2, "config": {}}"#,
        )
        .unwrap();

        RunDir::create(base, "d-empty").unwrap();
        fs::write(base.join("README.md"), "not a run").unwrap();
        fs::create_dir(base.join(".trash")).unwrap();

        let list = list_runs(base);
        let ids: Vec<&str> = list.iter().map(|l| l.id.as_str()).collect();
        assert_eq!(ids, ["a-bad", "b-good", "c-newer", "d-empty"]);

        let err = list[0].summary.as_ref().unwrap_err();
        assert!(
            err.contains("metrics.jsonl") && err.contains("line 2"),
            "{err}"
        );

        let s = list[1].summary.as_ref().unwrap();
        assert_eq!(list[1].path, good.path());
        assert_eq!(s.config, json!({"agents": 3}));
        assert_eq!(s.status, Some(status));
        assert_eq!(s.epochs, 2);
        assert_eq!(s.last_metric, Some(json!({"epoch": 2, "reward": -1.0})));
        assert!(s.modified_unix > 0);

        let err = list[2].summary.as_ref().unwrap_err();
        assert!(
            err.contains("config.json") && err.contains("newer"),
            "{err}"
        );

        let err = list[3].summary.as_ref().unwrap_err();
        assert!(
            err.contains("config.json") && err.contains("not found"),
            "{err}"
        );
    }

    #[test]
    fn listing_shows_a_damaged_checkpoint_and_a_dead_running_run_as_interrupted() {
        use crate::runs::NamedTensorRef;
        let tmp = tempfile::tempdir().unwrap();
        let run = RunDir::create(tmp.path(), "r").unwrap();
        run.write_config(&json!({"agents": 3})).unwrap();
        run.write_status(&RunStatus::now(RunState::Running, 0, 0, None))
            .unwrap();
        let data = [1.0f32, 2.0];
        let t = [NamedTensorRef {
            name: "w",
            rows: 1,
            cols: 2,
            data: &data,
        }];
        run.save_checkpoint(&json!({}), &t).unwrap();
        let s = list_runs(tmp.path()).remove(0).summary.unwrap();
        assert_eq!(
            (s.state_label(), s.damage.as_deref()),
            ("interrupted", None)
        );
        let lock = RunLock::acquire(&run).unwrap();
        let s = list_runs(tmp.path()).remove(0).summary.unwrap();
        assert_eq!(s.state_label(), "running");
        assert_eq!(s.writer_pid, Some(std::process::id()));
        drop(lock);
        let p = run.path().join(CHECKPOINT_FILE);
        let mut bytes = fs::read(&p).unwrap();
        let last = bytes.len() - 9;
        bytes[last] ^= 0x40;
        fs::write(&p, &bytes).unwrap();
        let s = list_runs(tmp.path()).remove(0).summary.unwrap();
        let d = s.damage.unwrap();
        assert!(
            d.contains("checkpoint.bin") && d.contains("checksum"),
            "{d}"
        );
    }
}
