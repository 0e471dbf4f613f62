//! The binary's answers to bad input: clear messages, non-zero exit, nothing lost.

use std::process::Command;

fn commnet(dir: &std::path::Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_commnet"))
        .arg("--dir")
        .arg(dir)
        .args(args)
        .output()
        .expect("run the binary");
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

#[test]
fn bad_flags_presets_and_keys_are_named() {
    let d = tempfile::tempdir().unwrap();
    let (ok, out) = commnet(d.path(), &["train", "--bogus"]);
    assert!(!ok && out.contains("--bogus"), "{out}");
    let (ok, out) = commnet(d.path(), &["train", "--preset", "levers-telepathy"]);
    assert!(
        !ok && out.contains("unknown preset") && out.contains("levers-commnet-supervised"),
        "{out}"
    );
    let (ok, out) = commnet(
        d.path(),
        &[
            "train",
            "--preset",
            "levers-commnet-supervised",
            "--set",
            "model.hiden=3",
        ],
    );
    assert!(
        !ok && out.contains("model.hiden") && out.contains("hidden"),
        "{out}"
    );
    let (ok, out) = commnet(
        d.path(),
        &[
            "train",
            "--preset",
            "levers-commnet-supervised",
            "--set",
            "train.optimizer.type=lbfgs",
        ],
    );
    assert!(
        !ok && out.contains("train.optimizer.type") && out.contains("rms_prop"),
        "{out}"
    );
    let (ok, out) = commnet(
        d.path(),
        &[
            "train",
            "--preset",
            "levers-commnet-supervised",
            "--set",
            "model.hops=0",
        ],
    );
    assert!(!ok && out.contains("model.hops"), "{out}");
    assert!(
        std::fs::read_dir(d.path()).map_or(true, |mut r| r.next().is_none()),
        "a rejected config creates no run"
    );
}

#[test]
fn missing_and_corrupt_runs_give_errors_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let (ok, out) = commnet(d.path(), &["eval", "nope"]);
    assert!(!ok && out.contains("nope"), "{out}");
    let (ok, out) = commnet(
        d.path(),
        &[
            "train",
            "--preset",
            "levers-commnet-supervised",
            "--threads",
            "1",
            "--quiet",
            "--set",
            "train.epochs=1",
            "--set",
            "train.updates_per_epoch=2",
            "--set",
            "train.episodes_per_update=8",
        ],
    );
    assert!(ok, "{out}");
    let run = std::fs::read_dir(d.path())
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let id = run.file_name().unwrap().to_str().unwrap().to_string();
    let (ok, out) = commnet(d.path(), &["eval", &id, "--episodes", "20"]);
    assert!(ok && out.contains("score"), "{out}");
    let ck = run.join("checkpoint.bin");
    let mut bytes = std::fs::read(&ck).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0xff;
    std::fs::write(&ck, &bytes).unwrap();
    let (ok, out) = commnet(d.path(), &["eval", &id]);
    assert!(
        !ok && out.contains("checkpoint.bin") && out.contains("corrupt"),
        "{out}"
    );
    let (ok, out) = commnet(d.path(), &["train", "--resume", &id]);
    assert!(!ok && out.contains("checkpoint.bin"), "{out}");
    assert_eq!(
        std::fs::read(&ck).unwrap(),
        bytes,
        "the broken checkpoint is not overwritten"
    );
    std::fs::write(
        run.join("config.json"),
        "{\"format_version\": 7, \"config\": {}}",
    )
    .unwrap();
    let (ok, out) = commnet(d.path(), &["runs"]);
    assert!(
        ok && out.contains(&id) && out.contains("ERROR") && out.contains("newer"),
        "{out}"
    );
    let (ok, out) = commnet(d.path(), &["tui"]);
    assert!(!ok && out.contains("interactive terminal"), "{out}");
}

#[test]
fn headless_training_piped_writes_no_status_line() {
    let d = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_commnet"))
        .arg("--dir")
        .arg(d.path())
        .args([
            "train",
            "--preset",
            "levers-commnet-supervised",
            "--threads",
            "1",
            "--set",
            "train.epochs=2",
            "--set",
            "train.updates_per_epoch=60",
        ])
        .output()
        .expect("run the binary");
    assert!(out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stdout.contains("epoch    2/2"), "{stdout}");
    assert!(
        !stderr.contains('\r') && !stderr.contains("update"),
        "a pipe gets no progress line: {stderr:?}"
    );
}
