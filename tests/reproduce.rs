//! `commnet reproduce`, `sweep`, `export` and `compare` end to end, on lever games shrunk to
//! two epochs of two updates (a second or so per run).

use commnet::repro::export::tensorboard::read_events;
use commnet::repro::records::cell_config;
use commnet::runs::{RunDir, RunLock};
use commnet::session::{Session, TrainOutcome};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};

const TINY: &[&str] = &[
    "train.epochs=2",
    "train.updates_per_epoch=2",
    "train.episodes_per_update=8",
    "train.eval_episodes=16",
];

fn tiny() -> Vec<String> {
    TINY.iter().map(|s| s.to_string()).collect()
}

/// Runs the binary; panics with its output unless it succeeds (or fails, if `ok` is false).
fn commnet(args: &[&str], ok: bool) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_commnet"))
        .args(args)
        .output()
        .expect("run the binary");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.status.success(), ok, "commnet {args:?}:\n{text}");
    text
}

/// `reproduce table1` on the tiny protocol with `extra` flags.
fn reproduce(dir: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "--dir",
        dir.to_str().unwrap(),
        "reproduce",
        "table1",
        "--threads",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    for s in TINY {
        args.extend(["--set", s]);
    }
    commnet(&args, true)
}

/// Every file under `dir`, by relative path (the writer locks, which come and go, left out).
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if !p.file_name().unwrap().to_string_lossy().contains("lock") {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// A run's metrics without the fields that time it.
fn untimed_metrics(run: &Path) -> Vec<Value> {
    lines(&run.join("metrics.jsonl"))
        .into_iter()
        .map(|mut m| {
            for k in ["epoch_s", "wall_s", "episodes_per_s", "agent_steps_per_s"] {
                m.as_object_mut().unwrap().remove(k);
            }
            m
        })
        .collect()
}

fn eval_score(dir: &Path, run: &str) -> f64 {
    let evals = lines(&dir.join(run).join("evals.jsonl"));
    assert_eq!(evals.len(), 1, "{run}: one evaluation");
    assert_eq!(evals[0]["epoch"], 2);
    assert_eq!(evals[0]["episodes"], 16);
    assert_eq!(evals[0]["eval_seed"], 0);
    evals[0]["score"].as_f64().unwrap()
}

fn row<'a>(table: &'a str, preset: &str) -> &'a str {
    table
        .lines()
        .find(|l| l.contains(&format!("`{preset}`")))
        .unwrap_or_else(|| panic!("no row for {preset} in\n{table}"))
}

/// The table without its last column (the wall time the runs measured).
fn without_wall(table: &str) -> String {
    table
        .lines()
        .map(|l| match l.strip_suffix(" |") {
            Some(s) if l.starts_with("| ") => s.rsplit_once(" | ").map_or(l, |(a, _)| a),
            _ => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn reproduce_writes_the_records_table_and_rewrites_it_identically_without_training() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let out = d.path().join("table1.md");
    let only = ["--only", "commnet-supervised", "independent-supervised"];
    let mut first = only.to_vec();
    first.extend(["--seeds", "2"]);
    let log = reproduce(&runs, &out, &first);
    assert_eq!(log.matches(": trained, evaluated").count(), 4, "{log}");
    let table = std::fs::read_to_string(&out).unwrap();

    // The CommNet row, recomputed from the evaluations on record.
    let (a, b) = (
        eval_score(&runs, "levers-commnet-supervised-s1"),
        eval_score(&runs, "levers-commnet-supervised-s2"),
    );
    let mean = (a + b) / 2.0;
    let std = ((a - mean).powi(2) + (b - mean).powi(2)).sqrt();
    let (lo, hi) = (a.min(b), a.max(b));
    let want = format!(
        "| Supervised | CommNet | `levers-commnet-supervised` | 0.99 | {mean:.4} +- {std:.4} | \
         {a:.4} (s1), {b:.4} (s2) | 2 of 3 | 32 | [{lo:.4}, {hi:.4}] |"
    );
    assert!(
        row(&table, "levers-commnet-supervised").starts_with(&want),
        "{want}\n{table}"
    );
    assert!(row(&table, "levers-independent-supervised").contains(" | 2 | 32 | "));
    // Cells nobody trained are shown as such.
    assert!(
        row(&table, "levers-commnet-reinforce").contains("| 0.94 | - | - | 0 of 3 | 0 | - | - |"),
        "{table}"
    );
    assert!(table.contains("`commnet reproduce table1 --set train.epochs=2"));

    // Nothing left to do: no training, no evaluation, the same bytes.
    let before = files(&runs);
    let again = d.path().join("again.md");
    let log = reproduce(&runs, &again, &first);
    assert_eq!(
        log.matches("already trained, evaluation on record").count(),
        4,
        "{log}"
    );
    assert!(!log.contains(": trained"), "{log}");
    assert_eq!(std::fs::read(&again).unwrap(), table.as_bytes());
    assert_eq!(files(&runs), before, "the records are untouched");
    // --no-train reads the same records into the same table.
    reproduce(&runs, &again, &["--no-train"]);
    assert_eq!(std::fs::read(&again).unwrap(), table.as_bytes());
}

#[test]
fn a_sweep_stopped_mid_run_resumes_it_without_redoing_finished_runs() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let out = d.path().join("t.md");
    let only = ["--only", "commnet-supervised"];
    let mut one = only.to_vec();
    one.extend(["--seeds", "1"]);
    reproduce(&runs, &out, &one);
    let finished = files(&runs.join("levers-commnet-supervised-s1"));

    // Seed 2 stopped after its first epoch, as a Ctrl-C or a killed job leaves it.
    let cfg = cell_config("levers-commnet-supervised", 2, &tiny()).unwrap();
    let mut s = Session::create(&runs, cfg, 1).unwrap();
    let stop = AtomicBool::new(false);
    let outcome = s
        .train(
            &stop,
            |_, _| stop.store(true, Ordering::SeqCst),
            |_, _, _| {},
        )
        .unwrap();
    assert_eq!(outcome, TrainOutcome::Stopped);
    drop(s);
    assert_eq!(
        lines(&runs.join("levers-commnet-supervised-s2/metrics.jsonl")).len(),
        1
    );
    // Unfinished runs are not in the table.
    reproduce(&runs, &out, &["--no-train"]);
    let table = std::fs::read_to_string(&out).unwrap();
    assert!(row(&table, "levers-commnet-supervised").contains(" | 1 of 3 (+1 unfinished) | 16 | "));

    let mut two = only.to_vec();
    two.extend(["--seeds", "2"]);
    // While another process trains it, the run is left to that process.
    let held = RunLock::acquire(&RunDir::open(&runs.join("levers-commnet-supervised-s2")).unwrap())
        .unwrap();
    let log = reproduce(&runs, &out, &two);
    assert!(
        log.contains("levers-commnet-supervised-s2: being trained by another process; left to it"),
        "{log}"
    );
    assert_eq!(
        lines(&runs.join("levers-commnet-supervised-s2/metrics.jsonl")).len(),
        1
    );
    drop(held);
    let log = reproduce(&runs, &out, &two);
    assert!(
        log.contains("levers-commnet-supervised-s1: already trained, evaluation on record"),
        "{log}"
    );
    assert!(
        log.contains("levers-commnet-supervised-s2: resumed and trained to its end, evaluated"),
        "{log}"
    );
    assert_eq!(files(&runs.join("levers-commnet-supervised-s1")), finished);
    let table = std::fs::read_to_string(&out).unwrap();
    assert!(row(&table, "levers-commnet-supervised").contains(" | 2 of 3 | 32 | "));

    // The resumed run is the run an uninterrupted sweep trains.
    let fresh = d.path().join("fresh");
    reproduce(&fresh, &d.path().join("f.md"), &two);
    let run = "levers-commnet-supervised-s2";
    assert_eq!(
        untimed_metrics(&runs.join(run)),
        untimed_metrics(&fresh.join(run))
    );
    assert_eq!(
        std::fs::read(runs.join(run).join("evals.jsonl")).unwrap(),
        std::fs::read(fresh.join(run).join("evals.jsonl")).unwrap()
    );
}

#[test]
fn a_plan_run_line_by_line_gives_the_records_and_table_of_reproduce() {
    let d = tempfile::tempdir().unwrap();
    let seq = d.path().join("seq");
    let seq_table = d.path().join("seq.md");
    let only = ["--only", "commnet-reinforce", "independent-supervised"];
    let mut args = only.to_vec();
    args.extend(["--seeds", "1"]);
    reproduce(&seq, &seq_table, &args);

    let plan = d.path().join("plan.jsonl");
    let mut plan_args = vec![
        "sweep",
        "plan",
        "table1",
        "--seeds",
        "1",
        "--out",
        plan.to_str().unwrap(),
    ];
    plan_args.extend_from_slice(&only);
    for s in TINY {
        plan_args.extend(["--set", s]);
    }
    commnet(&plan_args, true);
    let plan_lines = lines(&plan);
    assert_eq!(plan_lines.len(), 2);
    assert_eq!(plan_lines[1]["preset"], "levers-commnet-reinforce");
    assert_eq!(
        plan_lines[1]["overrides"].as_array().unwrap().len(),
        TINY.len()
    );

    // Lines in any order, as a job array runs them.
    let swept = d.path().join("swept");
    let sdir = swept.to_str().unwrap();
    let p = plan.to_str().unwrap();
    for i in ["1", "0"] {
        commnet(
            &[
                "--dir",
                sdir,
                "sweep",
                "run",
                p,
                "--index",
                i,
                "--threads",
                "1",
            ],
            true,
        );
    }
    let e = commnet(&["--dir", sdir, "sweep", "run", p, "--index", "2"], false);
    assert!(e.contains("--index 2 is past the plan's 2 runs"), "{e}");
    let log = commnet(&["--dir", sdir, "sweep", "run", p, "--index", "0"], true);
    assert!(
        log.contains("already trained, evaluation on record"),
        "{log}"
    );

    let swept_table = d.path().join("swept.md");
    let mut from = vec!["--from", sdir];
    from.extend_from_slice(&only);
    reproduce(Path::new("unused"), &swept_table, &from);
    let (a, b) = (
        std::fs::read_to_string(&seq_table).unwrap(),
        std::fs::read_to_string(&swept_table).unwrap(),
    );
    assert_eq!(without_wall(&a), without_wall(&b));
    assert!(a.contains("| Reinforcement | CommNet | `levers-commnet-reinforce` | 0.94 | "));
    for run in [
        "levers-commnet-reinforce-s1",
        "levers-independent-supervised-s1",
    ] {
        assert_eq!(
            untimed_metrics(&seq.join(run)),
            untimed_metrics(&swept.join(run))
        );
        assert_eq!(
            std::fs::read(seq.join(run).join("evals.jsonl")).unwrap(),
            std::fs::read(swept.join(run).join("evals.jsonl")).unwrap()
        );
    }
}

#[test]
fn exports_read_back_and_compare_shows_the_runs_side_by_side() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    reproduce(
        &runs,
        &d.path().join("t.md"),
        &[
            "--only",
            "commnet-supervised",
            "independent-supervised",
            "--seeds",
            "1",
        ],
    );
    let rdir = runs.to_str().unwrap();
    let ids = [
        "levers-commnet-supervised-s1",
        "levers-independent-supervised-s1",
    ];
    let metrics: Vec<Vec<Value>> = ids
        .iter()
        .map(|r| lines(&runs.join(r).join("metrics.jsonl")))
        .collect();
    let export = |format: &str, out: &Path| {
        let mut a = vec![
            "--dir",
            rdir,
            "export",
            ids[0],
            ids[1],
            "--format",
            format,
            "--out",
            out.to_str().unwrap(),
        ];
        a.push("--force");
        commnet(&a, true)
    };

    // CSV: a header, then one row per run and epoch.
    let csv_path = d.path().join("m.csv");
    export("csv", &csv_path);
    let csv = std::fs::read_to_string(&csv_path).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(&rows[0][..2], ["run", "epoch"]);
    assert_eq!(rows.len(), 1 + 4);
    let col = rows[0].iter().position(|c| *c == "score").unwrap();
    assert_eq!(rows[3][0], ids[1]);
    assert_eq!(
        rows[3][col].parse::<f64>().unwrap(),
        metrics[1][0]["score"].as_f64().unwrap()
    );

    // JSON Lines: every epoch and evaluation.
    let jl = d.path().join("m.jsonl");
    export("jsonl", &jl);
    let got = lines(&jl);
    assert_eq!(got.len(), 2 * 3);
    assert_eq!(got[2]["kind"], "eval");
    assert_eq!(got[1]["reward"], metrics[0][1]["reward"]);

    // marl-eval: env -> task -> algorithm -> run -> steps and absolute metrics.
    let me = d.path().join("marl.json");
    export("marl-eval", &me);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&me).unwrap()).unwrap();
    let task = &v["levers"]["agents5-levers5-pool500"];
    for (alg, m) in [
        ("comm_net-mlp-supervised", &metrics[0]),
        ("independent-mlp-supervised", &metrics[1]),
    ] {
        let run = &task[alg]["seed_1"];
        let keys: Vec<&String> = run.as_object().unwrap().keys().collect();
        assert_eq!(keys, ["absolute_metrics", "step_0", "step_1"], "{alg}");
        assert_eq!(run["step_1"]["step_count"], 4 * 8);
        assert_eq!(run["step_1"]["elapsed_time"], m[1]["wall_s"]);
        assert_eq!(run["step_1"]["score"][0], m[1]["score"]);
        assert_eq!(
            run["absolute_metrics"]["score"][0],
            eval_score(
                &runs,
                &format!(
                    "{}-s1",
                    if alg.starts_with("comm") {
                        "levers-commnet-supervised"
                    } else {
                        "levers-independent-supervised"
                    }
                )
            )
        );
    }

    // TensorBoard: CRC-checked records whose scalars are the metrics.
    let tb = d.path().join("tb");
    export("tensorboard", &tb);
    let folder = tb.join(ids[0]);
    let files: Vec<PathBuf> = std::fs::read_dir(&folder)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1);
    assert!(
        files[0]
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("events.out.tfevents.")
    );
    let events = read_events(&std::fs::read(&files[0]).unwrap()).unwrap();
    assert_eq!(
        events.len(),
        1 + 2 + 1,
        "version, two epochs, one evaluation"
    );
    assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
    for (e, m) in events[1..3].iter().zip(&metrics[0]) {
        assert_eq!(e.step, m["epoch"].as_i64().unwrap());
        let reward = e
            .scalars
            .iter()
            .find(|(t, _)| t == "train/reward")
            .unwrap()
            .1;
        assert_eq!(reward, m["reward"].as_f64().unwrap() as f32);
    }
    let score = events[3]
        .scalars
        .iter()
        .find(|(t, _)| t == "eval/score")
        .unwrap()
        .1;
    assert_eq!(score, eval_score(&runs, ids[0]) as f32);
    let e = commnet(
        &["--dir", rdir, "export", ids[0], "--format", "tensorboard"],
        false,
    );
    assert!(e.contains("--out DIR"), "{e}");

    // compare: one column per run, the evaluation's numbers by name.
    let text = commnet(&["--dir", rdir, "compare", ids[0], ids[1]], true);
    let first = text.lines().next().unwrap();
    assert!(first.contains(ids[0]) && first.contains(ids[1]), "{text}");
    let line = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("{name}:\n{text}"))
    };
    assert!(line("status").matches("finished").count() == 2, "{text}");
    assert!(line("epochs").matches("2 / 2").count() == 2, "{text}");
    assert!(
        line("eval score").contains(&format!("{:.4}", eval_score(&runs, ids[1]))),
        "{text}"
    );
    assert!(line("model").contains("comm_net-mlp-supervised"), "{text}");
}

#[test]
fn finished_records_keep_their_weights_without_optimiser_state_and_still_evaluate() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let out = d.path().join("t.md");
    reproduce(
        &runs,
        &out,
        &["--only", "commnet-supervised", "--seeds", "1"],
    );
    let run = runs.join("levers-commnet-supervised-s1");
    assert!(!run.join("checkpoint.prev.bin").exists());
    let (meta, tensors) = commnet::runs::read_archive(&run.join("checkpoint.bin")).unwrap();
    assert!(!tensors.is_empty());
    assert!(
        tensors.iter().all(|t| t.name.starts_with("param/")),
        "{:?}",
        tensors.iter().map(|t| &t.name).collect::<Vec<_>>()
    );
    assert_eq!(meta["n_opt"], 0);
    // `commnet eval` on the record gives the evaluation it holds.
    let recorded = eval_score(&runs, "levers-commnet-supervised-s1");
    let text = commnet(
        &[
            "--dir",
            runs.to_str().unwrap(),
            "eval",
            "levers-commnet-supervised-s1",
            "--episodes",
            "16",
            "--seed",
            "0",
        ],
        true,
    );
    let evals = lines(&run.join("evals.jsonl"));
    assert_eq!(evals.len(), 2, "{text}");
    assert_eq!(evals[1]["score"].as_f64().unwrap(), recorded);
    // Without weights the table still builds from the evaluations.
    let table = std::fs::read_to_string(&out).unwrap();
    reproduce(
        &runs,
        &out,
        &[
            "--only",
            "commnet-supervised",
            "--seeds",
            "1",
            "--drop-weights",
        ],
    );
    assert!(!run.join("checkpoint.bin").exists());
    assert_eq!(std::fs::read_to_string(&out).unwrap(), table);
}
