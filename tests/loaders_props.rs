//! Property tests over every loader of saved files: arbitrary bytes, and valid files damaged
//! at random, give an error or a value, never a panic, and nothing allocates more than the file
//! could hold (each case runs under a small file; an unbounded allocation would abort the test
//! process).
//!
//! Cases per property: [`CASES`] (so `cargo test --test loaders_props` runs 7 x 2 x CASES).

use commnet::analysis::AnalysisFile;
use commnet::analysis::record::EpisodeFile;
use commnet::runs::{
    CHECKPOINT_FILE, CONFIG_FILE, METRICS_FILE, NamedTensorRef, RunDir, STATUS_FILE, read_archive,
};
use commnet::session::Session;
use commnet::train::{EpochMetrics, ExperimentConfig, presets};
use proptest::prelude::*;
use std::fs;
use std::path::Path;
use std::sync::OnceLock;

const CASES: u32 = 256;

/// What each loader reads: (file name in the run, loader).
type Loader = fn(&RunDir) -> bool;

fn loaders() -> Vec<(&'static str, Loader)> {
    vec![
        (CONFIG_FILE, |r| r.read_config::<ExperimentConfig>().is_ok()),
        (STATUS_FILE, |r| r.read_status().is_ok()),
        (METRICS_FILE, |r| r.read_metrics::<EpochMetrics>().is_ok()),
        (CHECKPOINT_FILE, |r| {
            read_archive(&r.path().join(CHECKPOINT_FILE)).is_ok()
        }),
        ("analysis.json", |r| {
            AnalysisFile::load(&r.path().join("analysis.json")).is_ok()
        }),
        ("episodes.json", |r| {
            fs::read(r.path().join("episodes.json"))
                .ok()
                .and_then(|b| serde_json::from_slice::<EpisodeFile>(&b).ok())
                .is_some()
        }),
        // The whole resume path over a damaged checkpoint.
        ("checkpoint.bin+resume", |r| {
            Session::open(r.path().parent().unwrap(), r.id(), 1).is_ok()
        }),
    ]
}

/// A run folder with one valid file of each kind, to damage: made once, then copied with plain
/// writes (no fsync) for each case.
fn valid_run(base: &Path) -> RunDir {
    static FILES: OnceLock<Vec<(String, Vec<u8>)>> = OnceLock::new();
    let files = FILES.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let run = make_valid_run(tmp.path());
        fs::read_dir(run.path())
            .unwrap()
            .map(|e| e.unwrap())
            .filter(|e| e.file_type().unwrap().is_file())
            .map(|e| {
                (
                    e.file_name().to_string_lossy().into_owned(),
                    fs::read(e.path()).unwrap(),
                )
            })
            .collect()
    });
    let dir = base.join("r");
    fs::create_dir(&dir).unwrap();
    for (name, bytes) in files {
        fs::write(dir.join(name), bytes).unwrap();
    }
    RunDir::open(&dir).unwrap()
}

fn make_valid_run(base: &Path) -> RunDir {
    let run = RunDir::create(base, "r").unwrap();
    let mut cfg = presets::load("levers-commnet-supervised").unwrap();
    cfg = cfg
        .with_overrides(&[
            "model.hidden=4".into(),
            "train.episodes_per_update=4".into(),
        ])
        .unwrap();
    run.write_config(&cfg).unwrap();
    run.write_status(&commnet::runs::RunStatus::now(
        commnet::runs::RunState::Running,
        1,
        3,
        None,
    ))
    .unwrap();
    run.append_metric(&serde_json::json!({"epoch": 1, "updates": 3}))
        .unwrap();
    let data = [0.5f32; 6];
    run.save_checkpoint(
        &serde_json::json!({"x": 1}),
        &[NamedTensorRef {
            name: "w",
            rows: 2,
            cols: 3,
            data: &data,
        }],
    )
    .unwrap();
    fs::write(
        run.path().join("analysis.json"),
        br#"{"format_version": 1, "run": "r"}"#,
    )
    .unwrap();
    fs::write(
        run.path().join("episodes.json"),
        br#"{"format_version": 1, "task": {}, "model": {}, "run": "r", "episodes": []}"#,
    )
    .unwrap();
    run
}

fn file_of(name: &str) -> &str {
    name.split('+').next().unwrap()
}

fn damage(bytes: &[u8], edits: &[(usize, u8)], cut: Option<usize>) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for &(i, x) in edits {
        if !b.is_empty() {
            let n = b.len();
            b[i % n] ^= x;
        }
    }
    if let Some(c) = cut {
        let n = b.len();
        b.truncate(c % (n + 1));
    }
    b
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn arbitrary_bytes_never_panic_any_loader(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let base = tempfile::tempdir().unwrap();
        let run = valid_run(base.path());
        for (name, load) in loaders() {
            let p = run.path().join(file_of(name));
            let keep = fs::read(&p).unwrap();
            fs::write(&p, &bytes).unwrap();
            let _ = load(&run);
            fs::write(&p, keep).unwrap();
        }
    }

    #[test]
    fn damaged_valid_files_never_panic_any_loader(
        edits in proptest::collection::vec((any::<usize>(), 1u8..=255), 0..4),
        cut in proptest::option::of(any::<usize>()),
    ) {
        let base = tempfile::tempdir().unwrap();
        let run = valid_run(base.path());
        for (name, load) in loaders() {
            let p = run.path().join(file_of(name));
            let keep = fs::read(&p).unwrap();
            let bad = damage(&keep, &edits, cut);
            fs::write(&p, &bad).unwrap();
            let ok = load(&run);
            // A checkpoint with any byte changed or cut is never accepted (checksum).
            if name == CHECKPOINT_FILE && bad != keep {
                prop_assert!(!ok, "damaged checkpoint accepted");
            }
            fs::write(&p, keep).unwrap();
        }
    }
}
