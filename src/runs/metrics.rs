//! Per-epoch metrics of a run: `metrics.jsonl`, one JSON value per line.
//!
//! Metrics are appended and fsynced one line per epoch, so a crash costs at
//! most the line being written; a line cut short that way is recognised and
//! skipped (and dropped before the next append) instead of failing the file.

use std::fs::{self, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

use super::atomic::{atomic_write, sync_dir};
use super::error::{Result, RunError};
use super::run_dir::{METRICS_FILE, RunDir};

/// Evaluation reports, JSON Lines (one per `commnet eval`).
pub const EVALS_FILE: &str = "evals.jsonl";

impl RunDir {
    /// Appends `m` as one JSON line to `metrics.jsonl` and fsyncs it, so an
    /// epoch's metrics are durable once this returns.
    ///
    /// If the file ends in a line cut short by an earlier crash, that
    /// fragment is first dropped (it was never a complete record) — or, if
    /// it happens to be valid JSON, terminated — so the new line does not
    /// get glued onto it and turn a harmless torn tail into a corrupt
    /// middle line.
    pub fn append_metric<T: Serialize>(&self, m: &T) -> Result<()> {
        self.append_line(METRICS_FILE, m)
    }

    /// Appends one evaluation report to `evals.jsonl`, as
    /// [`RunDir::append_metric`] appends to `metrics.jsonl`.
    pub fn append_eval<T: Serialize>(&self, report: &T) -> Result<()> {
        self.append_line(EVALS_FILE, report)
    }

    /// Appends `m` as one fsynced JSON line to the run's file `name`,
    /// never through a symbolic link.
    fn append_line<T: Serialize>(&self, name: &str, m: &T) -> Result<()> {
        let path = self.file(name);
        let mut line = serde_json::to_vec(m)
            .map_err(|e| RunError::corrupt(&path, format!("refusing to write metric: {e}")))?;
        line.push(b'\n');
        RunError::refuse_symlink(&path)?;
        let existed = repair_torn_tail(&path)?;
        let mut f = OpenOptions::new()
            .append(true)
            .create(true)
            .open(&path)
            .map_err(|e| RunError::io(&path, e))?;
        f.write_all(&line)
            .and_then(|()| f.sync_data())
            .map_err(|e| RunError::io(&path, e))?;
        if !existed {
            sync_dir(self.path())?;
        }
        Ok(())
    }

    /// Reads every metric line of `metrics.jsonl`, in order.
    ///
    /// A missing file is an empty list. A last line without a trailing
    /// newline is the remains of a write cut short by a crash: it is kept if
    /// it parses, and silently ignored if not. Any other line that does not
    /// parse as `T` is [`RunError::Corrupt`] with detail
    /// `line N: <serde message>` (lines numbered from 1).
    pub fn read_metrics<T: DeserializeOwned>(&self) -> Result<Vec<T>> {
        self.read_lines(METRICS_FILE)
    }

    /// Reads every evaluation report of `evals.jsonl`, in order, with the
    /// same rules as [`RunDir::read_metrics`] (a missing file is no report).
    pub fn read_evals<T: DeserializeOwned>(&self) -> Result<Vec<T>> {
        self.read_lines(EVALS_FILE)
    }

    fn read_lines<T: DeserializeOwned>(&self, name: &str) -> Result<Vec<T>> {
        let path = self.file(name);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(RunError::io(&path, e)),
        };
        let mut out = Vec::new();
        for (i, line) in bytes.split_inclusive(|&b| b == b'\n').enumerate() {
            match line.strip_suffix(b"\n") {
                Some(complete) => {
                    let v = serde_json::from_slice(complete)
                        .map_err(|e| RunError::corrupt(&path, format!("line {}: {e}", i + 1)))?;
                    out.push(v);
                }
                None => {
                    // Torn final line: keep it only if it is whole.
                    if let Ok(v) = serde_json::from_slice(line) {
                        out.push(v);
                    }
                }
            }
        }
        Ok(out)
    }

    /// Atomically rewrites `metrics.jsonl` keeping only its first `keep`
    /// lines (resume uses this to drop epochs recorded after the checkpoint
    /// it restarts from). Lines count as [`RunDir::read_metrics`] counts
    /// them: a torn, unparseable last line does not count and is dropped.
    ///
    /// Asking to keep more lines than there are is [`RunError::Corrupt`]
    /// (the metrics are behind the checkpoint, which the caller should know
    /// about) and leaves the file untouched. A missing file with `keep == 0`
    /// is fine.
    pub fn truncate_metrics(&self, keep: usize) -> Result<()> {
        let path = self.file(METRICS_FILE);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == io::ErrorKind::NotFound && keep == 0 => return Ok(()),
            Err(e) => return Err(RunError::io_or_not_found(&path, e)),
        };
        let mut out = Vec::with_capacity(bytes.len());
        let mut kept = 0;
        for line in bytes.split_inclusive(|&b| b == b'\n') {
            if kept == keep {
                break;
            }
            if line.ends_with(b"\n") {
                out.extend_from_slice(line);
            } else if serde_json::from_slice::<Value>(line).is_ok() {
                out.extend_from_slice(line);
                out.push(b'\n');
            } else {
                break;
            }
            kept += 1;
        }
        if kept < keep {
            return Err(RunError::corrupt(
                &path,
                format!("cannot keep {keep} lines: only {kept} complete lines"),
            ));
        }
        atomic_write(&path, &out)
    }
}

/// Prepares `metrics.jsonl` for an append: if its last line has no
/// trailing newline (a write cut short), drops that fragment, or terminates
/// it if it is valid JSON. Returns whether the file exists.
fn repair_torn_tail(path: &Path) -> Result<bool> {
    let io_err = |e| RunError::io(path, e);
    let mut f = match OpenOptions::new().read(true).write(true).open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(io_err(e)),
    };
    let len = f.metadata().map_err(io_err)?.len();
    if len == 0 {
        return Ok(true);
    }
    let mut last = [0u8; 1];
    f.seek(SeekFrom::Start(len - 1))
        .and_then(|_| f.read_exact(&mut last))
        .map_err(io_err)?;
    if last[0] == b'\n' {
        return Ok(true);
    }
    // Find where the torn line starts by scanning backwards.
    let mut start = 0u64;
    let mut end = len;
    let mut buf = vec![0u8; 4096];
    'scan: while end > 0 {
        let chunk_start = end.saturating_sub(buf.len() as u64);
        let n = (end - chunk_start) as usize;
        let chunk = buf.get_mut(..n).unwrap_or(&mut []);
        f.seek(SeekFrom::Start(chunk_start))
            .and_then(|_| f.read_exact(chunk))
            .map_err(io_err)?;
        if let Some(i) = chunk.iter().rposition(|&b| b == b'\n') {
            start = chunk_start + i as u64 + 1;
            break 'scan;
        }
        end = chunk_start;
    }
    let mut tail = Vec::new();
    f.seek(SeekFrom::Start(start))
        .and_then(|_| f.read_to_end(&mut tail))
        .map_err(io_err)?;
    if serde_json::from_slice::<Value>(&tail).is_ok() {
        f.seek(SeekFrom::End(0))
            .and_then(|_| f.write_all(b"\n"))
            .map_err(io_err)?;
    } else {
        f.set_len(start).map_err(io_err)?;
    }
    f.sync_data().map_err(io_err)?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::runs::test_support::{Metric, metric, msg_names, new_run};

    #[test]
    fn metrics_append_and_read() {
        let (_base, run) = new_run();
        assert!(run.read_metrics::<Metric>().unwrap().is_empty());
        for e in 1..=4 {
            run.append_metric(&metric(e)).unwrap();
        }
        let got: Vec<Metric> = run.read_metrics().unwrap();
        assert_eq!(got, (1..=4).map(metric).collect::<Vec<_>>());
        let text = fs::read_to_string(run.path().join(METRICS_FILE)).unwrap();
        assert_eq!(text.lines().count(), 4);
        assert!(text.ends_with('\n'));
    }

    #[test]
    fn evals_append_and_read_beside_the_metrics() {
        let (_base, run) = new_run();
        assert!(run.read_evals::<Metric>().unwrap().is_empty());
        run.append_metric(&metric(1)).unwrap();
        run.append_eval(&metric(7)).unwrap();
        run.append_eval(&metric(8)).unwrap();
        assert_eq!(
            run.read_evals::<Metric>().unwrap(),
            vec![metric(7), metric(8)]
        );
        assert_eq!(run.read_metrics::<Metric>().unwrap(), vec![metric(1)]);
    }

    #[test]
    fn metrics_torn_last_line_is_ignored() {
        let (_base, run) = new_run();
        run.append_metric(&metric(1)).unwrap();
        run.append_metric(&metric(2)).unwrap();
        let p = run.path().join(METRICS_FILE);
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(br#"{"epoch": 3, "rew"#).unwrap();
        drop(f);
        assert_eq!(
            run.read_metrics::<Metric>().unwrap(),
            vec![metric(1), metric(2)]
        );
        // Appending after the crash drops the fragment instead of gluing
        // the new line onto it.
        run.append_metric(&metric(3)).unwrap();
        assert_eq!(
            run.read_metrics::<Metric>().unwrap(),
            vec![metric(1), metric(2), metric(3)]
        );
        assert_eq!(fs::read_to_string(&p).unwrap().lines().count(), 3);
    }

    #[test]
    fn metrics_whole_last_line_without_newline_is_kept() {
        let (_base, run) = new_run();
        let p = run.path().join(METRICS_FILE);
        fs::write(
            &p,
            "{\"epoch\":1,\"reward\":0.5}\n{\"epoch\":2,\"reward\":1.0}",
        )
        .unwrap();
        let got: Vec<Metric> = run.read_metrics().unwrap();
        assert_eq!(got.len(), 2);
        run.append_metric(&metric(3)).unwrap();
        let got: Vec<Metric> = run.read_metrics().unwrap();
        assert_eq!(got.iter().map(|m| m.epoch).collect::<Vec<_>>(), [1, 2, 3]);
    }

    #[test]
    fn metrics_torn_line_longer_than_scan_chunk_is_repaired() {
        let (_base, run) = new_run();
        run.append_metric(&metric(1)).unwrap();
        let p = run.path().join(METRICS_FILE);
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(format!("{{\"epoch\": 2, \"pad\": \"{}", "x".repeat(10_000)).as_bytes())
            .unwrap();
        drop(f);
        run.append_metric(&metric(2)).unwrap();
        assert_eq!(
            run.read_metrics::<Metric>().unwrap(),
            vec![metric(1), metric(2)]
        );
    }

    #[test]
    fn metrics_corrupt_middle_line_reports_line_number() {
        let (_base, run) = new_run();
        let p = run.path().join(METRICS_FILE);
        fs::write(
            &p,
            "{\"epoch\":1,\"reward\":0.5}\n{\"epoch\":2,\"reward\":\"high\"}\n{\"epoch\":3,\"reward\":1.0}\n",
        )
        .unwrap();
        let err = run.read_metrics::<Metric>().unwrap_err();
        assert!(matches!(err, RunError::Corrupt { .. }), "{err:?}");
        let msg = msg_names(&err, "metrics.jsonl");
        assert!(msg.contains("corrupt: line 2: invalid type"), "{msg}");
        // A complete (newline-terminated) bad last line is corruption too.
        fs::write(&p, "{\"epoch\":1,\"reward\":0.5}\ngarbage\n").unwrap();
        let msg = run.read_metrics::<Metric>().unwrap_err().to_string();
        assert!(msg.contains("line 2:"), "{msg}");
    }

    #[test]
    fn truncate_metrics_keeps_first_lines() {
        let (_base, run) = new_run();
        for e in 1..=5 {
            run.append_metric(&metric(e)).unwrap();
        }
        run.truncate_metrics(3).unwrap();
        assert_eq!(
            run.read_metrics::<Metric>().unwrap(),
            vec![metric(1), metric(2), metric(3)]
        );
        // Appending continues after the kept lines.
        run.append_metric(&metric(4)).unwrap();
        assert_eq!(run.read_metrics::<Metric>().unwrap().len(), 4);
        // Keeping more than exists is refused and changes nothing.
        let before = fs::read(run.path().join(METRICS_FILE)).unwrap();
        let err = run.truncate_metrics(9).unwrap_err();
        assert!(matches!(err, RunError::Corrupt { .. }), "{err:?}");
        msg_names(&err, "metrics.jsonl");
        assert_eq!(fs::read(run.path().join(METRICS_FILE)).unwrap(), before);
        run.truncate_metrics(0).unwrap();
        assert!(run.read_metrics::<Metric>().unwrap().is_empty());
        let names: Vec<_> = fs::read_dir(run.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "temp files left behind");
    }

    #[test]
    fn truncate_metrics_drops_torn_tail() {
        let (_base, run) = new_run();
        let p = run.path().join(METRICS_FILE);
        fs::write(&p, "{\"epoch\":1,\"reward\":0.5}\n{\"epo").unwrap();
        assert!(run.truncate_metrics(2).is_err());
        run.truncate_metrics(1).unwrap();
        assert_eq!(
            fs::read_to_string(&p).unwrap(),
            "{\"epoch\":1,\"reward\":0.5}\n"
        );
        let (_b2, empty) = new_run();
        empty.truncate_metrics(0).unwrap();
        assert!(matches!(
            empty.truncate_metrics(1),
            Err(RunError::NotFound { .. })
        ));
    }
}
