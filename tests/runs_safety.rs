//! Saved runs that nothing can corrupt: one writer per run, resume that never drops history, no
//! file written where it was not asked, every limit checked before it is allocated.
//!
//! Each test drives the binary (or the library) the way a user would and checks the files a run
//! is left with, not just an exit code.

use commnet::runs::{RunDir, RunLock, RunState, RunStatus};
use commnet::session::{Session, SessionError};
use commnet::train::{ExperimentConfig, presets};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

const TINY: [&str; 6] = [
    "--set",
    "train.updates_per_epoch=2",
    "--set",
    "train.episodes_per_update=8",
    "--set",
    "model.hidden=16",
];

fn commnet(dir: &Path, args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_commnet"))
        .arg("--dir")
        .arg(dir)
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run the binary");
    (
        out.status.code(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

/// A finished levers run of `epochs` epochs under `dir`; its id.
fn trained(dir: &Path, epochs: usize) -> String {
    let e = format!("train.epochs={epochs}");
    let mut args = vec![
        "train",
        "--preset",
        "levers-commnet-supervised",
        "--threads",
        "1",
        "--quiet",
        "--set",
        &e,
    ];
    args.extend(TINY);
    let before: Vec<PathBuf> = run_dirs(dir);
    let (code, out) = commnet(dir, &args);
    assert_eq!(code, Some(0), "{out}");
    let after = run_dirs(dir);
    let new = after
        .iter()
        .find(|p| !before.contains(p))
        .expect("a new run");
    new.file_name().unwrap().to_str().unwrap().to_string()
}

fn run_dirs(dir: &Path) -> Vec<PathBuf> {
    fs::read_dir(dir)
        .map(|r| r.map(|e| e.unwrap().path()).collect())
        .unwrap_or_default()
}

fn metric_epochs(run: &Path) -> Vec<u64> {
    fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap_or_default()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["epoch"]
                .as_u64()
                .unwrap()
        })
        .collect()
}

fn tiny_cfg(epochs: usize, seed: u64) -> ExperimentConfig {
    let mut c = presets::load("levers-commnet-supervised").unwrap();
    c.seed = seed;
    c.with_overrides(&[
        format!("train.epochs={epochs}"),
        "train.updates_per_epoch=2".into(),
        "train.episodes_per_update=8".into(),
        "model.hidden=16".into(),
    ])
    .unwrap()
}

fn train_lib(base: &Path, epochs: usize, seed: u64) -> String {
    let mut s = Session::create(base, tiny_cfg(epochs, seed), 1).unwrap();
    s.train(&AtomicBool::new(false), |_, _| {}, |_, _, _| {})
        .unwrap();
    s.run.id().to_string()
}

#[test]
fn a_second_writer_is_refused_naming_the_process_and_a_dead_lock_does_not_block() {
    let d = tempfile::tempdir().unwrap();
    let id = trained(d.path(), 1);
    let run = RunDir::resolve(d.path(), &id).unwrap();
    let before = fs::read(run.path().join("metrics.jsonl")).unwrap();
    {
        let _held = RunLock::acquire(&run).unwrap();
        let (code, out) = commnet(d.path(), &["train", "--resume", &id]);
        assert_eq!(code, Some(1), "{out}");
        assert!(
            out.contains(&format!(
                "run {id} is being trained by process {}",
                std::process::id()
            )),
            "{out}"
        );
        assert_eq!(fs::read(run.path().join("metrics.jsonl")).unwrap(), before);
        // A library writer (the workbench's `r`) is refused the same way.
        let err = Session::resume(d.path(), &id, 1).err().unwrap();
        assert!(
            err.to_string().contains("is being trained by process"),
            "{err}"
        );
    }
    // A killed holder: the OS drops its lock, so the run is free at once.
    let (mut child, run) = spawn_long_training(d.path());
    let t0 = Instant::now();
    while RunLock::holder(&run) != Some(child.id()) || metric_epochs(run.path()).is_empty() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the child never locked"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(RunLock::holder(&run), None);
    let _resumed = Session::resume(d.path(), run.id(), 1).unwrap();
}

/// Starts `train` of a run far too long to finish; returns the child and, once created, its run.
/// The caller kills and waits for the child.
#[allow(clippy::zombie_processes)]
fn spawn_long_training(dir: &Path) -> (std::process::Child, RunDir) {
    let before = run_dirs(dir);
    let mut args = vec![
        "train",
        "--preset",
        "levers-commnet-supervised",
        "--threads",
        "1",
        "--quiet",
        "--seed",
        "77",
        "--set",
        "train.epochs=100000",
    ];
    args.extend(TINY);
    let child = Command::new(env!("CARGO_BIN_EXE_commnet"))
        .arg("--dir")
        .arg(dir)
        .args(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    loop {
        if let Some(p) = run_dirs(dir).into_iter().find(|p| !before.contains(p)) {
            return (child, RunDir::open(&p).unwrap());
        }
        if t0.elapsed() > Duration::from_secs(30) {
            let mut child = child;
            let _ = child.kill();
            let _ = child.wait();
            panic!("no run created");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn deleting_a_run_that_is_being_trained_is_refused_and_deletes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let id = train_lib(d.path(), 1, 1);
    let run = RunDir::resolve(d.path(), &id).unwrap();
    let files_before = run_dirs(run.path()).len();
    let held = RunLock::acquire(&run).unwrap();
    let err = run.clone().delete().unwrap_err();
    assert!(
        err.to_string().contains("is being trained by process"),
        "{err}"
    );
    assert_eq!(run_dirs(run.path()).len(), files_before);
    assert!(run.path().join("config.json").is_file());
    drop(held);
    run.clone().delete().unwrap();
    assert!(!run.path().exists());
}

#[test]
fn resume_refuses_when_checkpoints_or_metrics_are_gone_and_restart_is_explicit() {
    let d = tempfile::tempdir().unwrap();
    let id = train_lib(d.path(), 3, 1);
    let run = RunDir::resolve(d.path(), &id).unwrap();
    let p = run.path().to_path_buf();
    let metrics = fs::read(p.join("metrics.jsonl")).unwrap();

    // Both checkpoints gone: refused, metrics kept.
    let ck = fs::read(p.join("checkpoint.bin")).unwrap();
    let prev = fs::read(p.join("checkpoint.prev.bin")).unwrap();
    fs::remove_file(p.join("checkpoint.bin")).unwrap();
    fs::remove_file(p.join("checkpoint.prev.bin")).unwrap();
    let (code, out) = commnet(d.path(), &["train", "--resume", &id]);
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("checkpoint.bin and checkpoint.prev.bin are missing"),
        "{out}"
    );
    assert!(
        out.contains("--restart") && out.contains("discarding 3 recorded epochs"),
        "{out}"
    );
    assert_eq!(fs::read(p.join("metrics.jsonl")).unwrap(), metrics);
    fs::write(p.join("checkpoint.bin"), &ck).unwrap();
    fs::write(p.join("checkpoint.prev.bin"), &prev).unwrap();

    // Metrics truncated, emptied, deleted: refused, nothing appended.
    let first_line = metrics.split_inclusive(|&b| b == b'\n').next().unwrap();
    for (what, bytes) in [("truncated", first_line), ("emptied", &b""[..])] {
        fs::write(p.join("metrics.jsonl"), bytes).unwrap();
        let err = Session::resume(d.path(), &id, 1).err().unwrap();
        assert!(
            matches!(err, SessionError::Inconsistent { .. })
                && err.to_string().contains("are missing"),
            "{what}: {err}"
        );
        assert_eq!(fs::read(p.join("metrics.jsonl")).unwrap(), bytes, "{what}");
    }
    fs::remove_file(p.join("metrics.jsonl")).unwrap();
    assert!(Session::resume(d.path(), &id, 1).is_err());
    assert!(!p.join("metrics.jsonl").exists());

    // Repeated epochs (two writers' lines): refused.
    let mut twice = metrics.clone();
    twice.extend_from_slice(
        metrics
            .split_inclusive(|&b| b == b'\n')
            .next_back()
            .unwrap(),
    );
    fs::write(p.join("metrics.jsonl"), &twice).unwrap();
    let err = Session::resume(d.path(), &id, 1).err().unwrap();
    assert!(err.to_string().contains("line 4 records epoch 3"), "{err}");

    // --restart starts over, by request only.
    let (code, out) = commnet(
        d.path(),
        &["train", "--resume", &id, "--restart", "--quiet"],
    );
    assert_eq!(code, Some(0), "{out}");
    assert_eq!(metric_epochs(&p), [1, 2, 3]);
    let (code, out) = commnet(d.path(), &["train", "--restart", "--quiet"]);
    assert_ne!(code, Some(0), "{out}");
}

#[test]
fn a_checkpoint_copied_from_another_run_and_a_newer_status_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let a = train_lib(d.path(), 2, 1);
    let b = train_lib(d.path(), 2, 2);
    let pa = d.path().join(&a);
    let pb = d.path().join(&b);
    fs::copy(pa.join("checkpoint.bin"), pb.join("checkpoint.bin")).unwrap();
    for args in [
        vec!["eval", b.as_str()],
        vec!["train", "--resume", b.as_str()],
    ] {
        let (code, out) = commnet(d.path(), &args);
        assert_eq!(code, Some(1), "{out}");
        assert!(out.contains(&format!("belongs to run {a}")), "{out}");
    }
    let status = fs::read_to_string(pb.join("status.json")).unwrap();
    assert!(status.contains("finished"));

    // A newer status.json is refused, not rewritten as this build's version.
    let newer = r#"{"format_version": 9, "status": {"state": "hibernating"}}"#;
    fs::write(pa.join("status.json"), newer).unwrap();
    let (code, out) = commnet(d.path(), &["train", "--resume", &a]);
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("status.json") && out.contains("newer format (version 9)"),
        "{out}"
    );
    let (code, out) = commnet(d.path(), &["train", "--resume", &a, "--restart"]);
    assert_eq!(code, Some(1), "{out}");
    assert_eq!(fs::read_to_string(pa.join("status.json")).unwrap(), newer);
}

#[test]
fn play_out_never_overwrites_without_force_nor_writes_into_a_run_folder() {
    let d = tempfile::tempdir().unwrap();
    let id = train_lib(d.path(), 1, 1);
    let run = d.path().join(&id);
    let cfg = fs::read(run.join("config.json")).unwrap();
    let target = run.join("config.json");
    let (code, out) = commnet(
        d.path(),
        &["play", &id, "--out", target.to_str().unwrap(), "--force"],
    );
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("is inside the run folder"), "{out}");
    let inside = run.join("episodes.json");
    let (code, out) = commnet(d.path(), &["play", &id, "--out", inside.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{out}");
    assert!(!inside.exists());
    assert_eq!(fs::read(run.join("config.json")).unwrap(), cfg);

    let elsewhere = tempfile::tempdir().unwrap();
    let mine = elsewhere.path().join("notes.txt");
    fs::write(&mine, b"mine").unwrap();
    let (code, out) = commnet(d.path(), &["play", &id, "--out", mine.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("already exists") && out.contains("--force"),
        "{out}"
    );
    assert_eq!(fs::read(&mine).unwrap(), b"mine");
    let (code, out) = commnet(
        d.path(),
        &["play", &id, "--out", mine.to_str().unwrap(), "--force"],
    );
    assert_eq!(code, Some(0), "{out}");
    assert!(fs::read_to_string(&mine).unwrap().contains("\"episodes\""));
}

#[cfg(unix)]
#[test]
fn symlinks_inside_a_run_folder_are_not_written_through() {
    let d = tempfile::tempdir().unwrap();
    let id = train_lib(d.path(), 2, 1);
    let run = d.path().join(&id);
    let outside = tempfile::tempdir().unwrap();
    let victim = outside.path().join("victim.jsonl");
    fs::rename(run.join("metrics.jsonl"), &victim).unwrap();
    std::os::unix::fs::symlink(&victim, run.join("metrics.jsonl")).unwrap();
    let before = fs::read(&victim).unwrap();
    // Train on past the end so that the session appends.
    let mut s = Session::resume(d.path(), &id, 1).unwrap();
    s.trainer.cfg.train.epochs = 3;
    let err = s
        .train(&AtomicBool::new(false), |_, _| {}, |_, _, _| {})
        .unwrap_err();
    assert!(err.to_string().contains("is a symbolic link"), "{err}");
    assert_eq!(fs::read(&victim).unwrap(), before);

    let elsewhere = outside.path().join("analysis");
    fs::create_dir(&elsewhere).unwrap();
    std::os::unix::fs::symlink(&elsewhere, run.join("analysis")).unwrap();
    let r = RunDir::resolve(d.path(), &id).unwrap();
    let err = r.subdir("analysis").unwrap_err();
    assert!(err.to_string().contains("is a symbolic link"), "{err}");
    let (code, out) = commnet(
        d.path(),
        &["analyze", &id, "--episodes", "4", "--probe-episodes", "0"],
    );
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("is a symbolic link"), "{out}");
    assert_eq!(fs::read_dir(&elsewhere).unwrap().count(), 0);
}

#[test]
fn oversized_and_invalid_values_are_refused_at_once_with_the_accepted_range() {
    let d = tempfile::tempdir().unwrap();
    let cases: [(&[&str], &str); 7] = [
        (
            &["--set", "model.hidden=100000000"],
            "model.hidden = 100000000 is out of range: accepted 1 ..= 8192",
        ),
        (
            &["--threads", "10000"],
            "--threads = 10000 is out of range: accepted 1 ..= 1024",
        ),
        (&["--threads", "0"], "--threads = 0 is out of range"),
        (
            &["--set", "train.optimizer.lr=0"],
            "train.optimizer.lr = 0 is out of range: accepted a finite number > 0",
        ),
        (
            &["--set", "train.optimizer.lr=-0.5"],
            "train.optimizer.lr = -0.5 is out of range",
        ),
        (
            &["--set", "train.max_grad_norm=-1"],
            "train.max_grad_norm = -1 is out of range: accepted a finite number >= 0",
        ),
        (
            &["--set", "train.epochs=0"],
            "train.epochs = 0 is out of range: accepted 1 ..= 100000000",
        ),
    ];
    for (extra, want) in cases {
        let mut args = vec!["train", "--preset", "levers-commnet-supervised"];
        args.extend(extra);
        let t0 = Instant::now();
        let (code, out) = commnet(d.path(), &args);
        assert_eq!(code, Some(1), "{extra:?}: {out}");
        assert!(out.contains(want), "{extra:?}: {out}");
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "{extra:?} took {:?}",
            t0.elapsed()
        );
    }
    assert!(
        run_dirs(d.path()).is_empty(),
        "a refused run leaves no folder"
    );
    let id = train_lib(d.path(), 1, 1);
    let (code, out) = commnet(d.path(), &["eval", &id, "--episodes", "0"]);
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("--episodes = 0 is out of range"), "{out}");
}

#[test]
fn stale_temp_files_of_a_killed_writer_are_removed_on_the_next_open() {
    let d = tempfile::tempdir().unwrap();
    let id = train_lib(d.path(), 1, 1);
    let run = d.path().join(&id);
    for f in [".checkpoint.bin.tmp-999999-0", ".status.json.tmp-999999-1"] {
        fs::write(run.join(f), b"half written").unwrap();
    }
    let (code, out) = commnet(d.path(), &["train", "--resume", &id, "--quiet"]);
    assert_eq!(code, Some(0), "{out}");
    let hidden: Vec<String> = fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert_eq!(hidden, [".writer.lock"]);
}

#[cfg(unix)]
#[test]
fn sigterm_stops_like_ctrl_c_and_a_dead_running_run_lists_as_interrupted() {
    let d = tempfile::tempdir().unwrap();
    let (child, _) = spawn_long_training(d.path());
    let pid = child.id().to_string();
    let t0 = Instant::now();
    let run = loop {
        let m = run_dirs(d.path())
            .into_iter()
            .find(|p| metric_epochs(p).len() >= 2);
        if let Some(p) = m {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "no epochs recorded");
        std::thread::sleep(Duration::from_millis(20));
    };
    Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let status = fs::read_to_string(run.join("status.json")).unwrap();
    assert!(status.contains("\"stopped\""), "{status}");
    let id = run.file_name().unwrap().to_str().unwrap();

    // A status left `running` by a process that is gone lists as interrupted.
    let r = RunDir::resolve(d.path(), id).unwrap();
    r.write_status(&RunStatus::now(RunState::Running, 2, 4, None))
        .unwrap();
    let (code, out) = commnet(d.path(), &["runs"]);
    assert_eq!(code, Some(0), "{out}");
    let row = out.lines().find(|l| l.starts_with(id)).unwrap();
    assert!(row.contains("interrupted"), "{out}");
}

#[test]
fn listings_show_a_damaged_checkpoint_with_its_reason() {
    let d = tempfile::tempdir().unwrap();
    let id = train_lib(d.path(), 1, 1);
    let ck = d.path().join(&id).join("checkpoint.bin");
    let mut bytes = fs::read(&ck).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0x01;
    fs::write(&ck, &bytes).unwrap();
    let (code, out) = commnet(d.path(), &["runs"]);
    assert_eq!(code, Some(0), "{out}");
    assert!(
        out.contains("damaged:") && out.contains("checksum mismatch"),
        "{out}"
    );
}

#[test]
fn output_to_a_closed_pipe_ends_quietly() {
    let d = tempfile::tempdir().unwrap();
    let id = train_lib(d.path(), 1, 1);
    for args in [
        vec!["eval", id.as_str(), "--episodes", "8"],
        vec!["runs"],
        vec!["presets"],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_commnet"))
            .arg("--dir")
            .arg(d.path())
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn the_workbench_run_list_shows_why_a_run_is_broken_or_damaged() {
    use commnet::tui::app::App;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;
    use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
    let screen = |app: &App| {
        let mut t = Terminal::new(TestBackend::new(140, 36)).unwrap();
        t.draw(|f| commnet::tui::ui::render(app, f)).unwrap();
        let buf = t.backend().buffer();
        let mut s = String::new();
        for y in 0..buf.area.height {
            for x in 0..buf.area.width {
                s.push_str(buf[(x, y)].symbol());
            }
            s.push('\n');
        }
        s
    };
    let d = tempfile::tempdir().unwrap();
    let id = train_lib(d.path(), 1, 1);
    let ck = d.path().join(&id).join("checkpoint.bin");
    fs::write(&ck, b"CNETCKPT garbage").unwrap();
    let broken = d.path().join("a-broken");
    fs::create_dir(&broken).unwrap();
    fs::write(broken.join("config.json"), "{ not json").unwrap();
    let mut app = App::new(d.path().to_path_buf(), 1, tiny_cfg(1, 1), None);
    app.on_key(KeyEvent::new(KeyCode::Char('3'), KeyModifiers::NONE));
    let s = screen(&app);
    assert!(
        s.contains("broken: ") && s.contains("config.json: corrupt: not valid JSON"),
        "{s}"
    );
    app.on_key(KeyEvent::new(KeyCode::Down, KeyModifiers::NONE));
    let s = screen(&app);
    assert!(
        s.contains("damaged") && s.contains("damaged: ") && s.contains("checkpoint.bin"),
        "{s}"
    );
    app.quit();
}
