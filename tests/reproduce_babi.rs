//! `commnet reproduce table4` (bAbI, Tables 4-5) end to end on self-written stories in the v1.2
//! layout (task 3's training file only in `en/`, as in copies of v1.2 that lack it in
//! `en-10k/`), shortened to two epochs of a small model.

use commnet::repro::records::cell_config;
use commnet::session::TrainOutcome;
use commnet::session::babi::BabiSession;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};

const TINY: &[&str] = &["task.train.epochs=2", "task.model.hidden=8"];

fn tiny() -> Vec<String> {
    TINY.iter().map(|s| s.to_string()).collect()
}

/// Runs the binary (without `COMMNET_BABI_DIR`); panics with its output unless it succeeds (or
/// fails, if `ok` is false).
fn commnet(args: &[&str], ok: bool) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_commnet"))
        .args(args)
        .env_remove("COMMNET_BABI_DIR")
        .env("RUST_BACKTRACE", "0")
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

/// "Where is X?" after three people have moved once each.
fn stories(n: usize, seed: u64) -> String {
    let people = ["mary", "john", "sandra"];
    let rooms = ["kitchen", "garden", "office", "hallway"];
    let mut s = seed;
    let mut next = |k: usize| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 33) % k as u64) as usize
    };
    let mut out = String::new();
    for _ in 0..n {
        let mut at = [0usize; 3];
        for (i, p) in people.iter().enumerate() {
            at[i] = next(rooms.len());
            out.push_str(&format!("{} {p} went to the {}.\n", i + 1, rooms[at[i]]));
        }
        let q = next(3);
        let answer = rooms[at[q]];
        out.push_str(&format!("4 Where is {}?\t{answer}\t{}\n", people[q], q + 1));
    }
    out
}

/// A v1.2 tree: tasks 1 and 3 in `en-10k/`, task 3's training file only in `en/`.
fn data(root: &Path) {
    let w = |sub: &str, name: &str, text: String| {
        std::fs::create_dir_all(root.join(sub)).unwrap();
        std::fs::write(root.join(sub).join(name), text).unwrap();
    };
    w(
        "en-10k",
        "qa1_single-supporting-fact_train.txt",
        stories(80, 1),
    );
    w(
        "en-10k",
        "qa1_single-supporting-fact_test.txt",
        stories(40, 2),
    );
    w("en", "qa3_three-supporting-facts_train.txt", stories(80, 3));
    w(
        "en-10k",
        "qa3_three-supporting-facts_test.txt",
        stories(40, 4),
    );
}

fn reproduce(records: &Path, out: &Path, extra: &[&str], ok: bool) -> String {
    let mut args = vec![
        "--dir",
        records.to_str().unwrap(),
        "reproduce",
        "table4",
        "--threads",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    for s in TINY {
        args.extend(["--set", s]);
    }
    commnet(&args, ok)
}

/// The row of Table 5 for `task`: its cells after the task number.
fn task_row(table: &str, task: usize) -> Vec<String> {
    let line = table
        .lines()
        .find(|l| l.starts_with(&format!("| {task} | ")))
        .unwrap_or_else(|| panic!("no row for task {task} in\n{table}"));
    line.trim_matches('|')
        .split(" | ")
        .map(|c| c.trim().to_string())
        .skip(1)
        .collect()
}

/// The test error (%) of each run under `records`, evaluated afresh on a copy of the records
/// by the evaluation `commnet eval` runs (the best-validation parameters on the test file).
fn evals_afresh(records: &Path, data: &Path) -> BTreeMap<String, (usize, f64)> {
    let copy = tempfile::tempdir().unwrap();
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(records).unwrap() {
        let p = e.unwrap().path();
        let id = p.file_name().unwrap().to_string_lossy().to_string();
        let dst = copy.path().join(&id);
        std::fs::create_dir_all(&dst).unwrap();
        for f in std::fs::read_dir(&p).unwrap() {
            let f = f.unwrap().path();
            std::fs::copy(&f, dst.join(f.file_name().unwrap())).unwrap();
        }
        let mut s = BabiSession::open(copy.path(), &id, Some(data), 1).unwrap();
        let r = s.test().unwrap();
        assert_eq!(r.task_error.len(), 1, "{id}: one task");
        let (&task, &err) = r.task_error.iter().next().unwrap();
        out.insert(id, (task, 100.0 * err));
    }
    out
}

#[test]
fn table4_trains_its_cells_evaluates_them_as_eval_does_and_shows_what_is_missing() {
    let root = tempfile::tempdir().unwrap();
    let babi = root.path().join("babi");
    data(&babi);
    let records = root.path().join("runs");
    let table = root.path().join("table4.md");
    let only = [
        "--only",
        "task1-commnet",
        "task1-independent",
        "task3-commnet",
    ];

    // Without a data folder, a cell that needs training names both ways of giving one.
    let e = reproduce(&records, &table, &only, false);
    assert!(
        e.contains("--babi-dir") && e.contains("COMMNET_BABI_DIR"),
        "{e}"
    );
    assert!(!table.exists());

    let mut args = only.to_vec();
    args.extend(["--babi-dir", babi.to_str().unwrap()]);
    let log = reproduce(&records, &table, &args, true);
    assert_eq!(log.matches("trained, evaluated").count(), 3, "{log}");
    assert!(log.contains("3 of 40 cells measured, 3 runs"), "{log}");
    let md = std::fs::read_to_string(&table).unwrap();
    // The records keep the tested weights, not Adam's moments nor the previous checkpoint.
    let run = records.join("babi-task1-commnet-s1");
    assert!(!run.join("checkpoint.prev.bin").exists());
    let (_, tensors) = commnet::runs::read_archive(&run.join("checkpoint.bin")).unwrap();
    assert!(
        tensors
            .iter()
            .all(|t| t.name.starts_with("param/") || t.name.starts_with("best/"))
    );

    // Each task's figure is the run's test error, evaluated again here independently.
    let fresh = evals_afresh(&records, &babi);
    assert_eq!(fresh.len(), 3);
    let err = |id: &str| fresh[id].1;
    assert_eq!(fresh["babi-task3-commnet-s1"].0, 3);
    let t1 = task_row(&md, 1);
    assert_eq!(t1[0], "-", "the paper does not print task 1");
    assert_eq!(t1[1], "0.00", "the code's README");
    assert_eq!(t1[2], format!("{:.2}", err("babi-task1-commnet-s1")));
    assert_eq!(t1[4], format!("{:.2}", err("babi-task1-independent-s1")));
    let t3 = task_row(&md, 3);
    assert_eq!(
        t3,
        [
            "68.3".to_string(),
            "68.35".into(),
            format!("{:.2}", err("babi-task3-commnet-s1")),
            "69.5".into(),
            "-".into()
        ]
    );
    assert_eq!(task_row(&md, 2)[2], "-", "no run for task 2");

    // Table 4: the mean over the tasks measured, and the tasks above 5 %.
    let comm = [err("babi-task1-commnet-s1"), err("babi-task3-commnet-s1")];
    let failed = comm.iter().filter(|e| **e > 5.0).count();
    let row = md
        .lines()
        .find(|l| l.starts_with("| CommNet (MLP module) |"))
        .unwrap();
    assert!(
        row.starts_with(&format!(
            "| CommNet (MLP module) | 7.1 | {:.2} | 3 | {failed} | 2 of 20 | 2 |",
            (comm[0] + comm[1]) / 2.0
        )),
        "{row}"
    );
    let row = md
        .lines()
        .find(|l| l.starts_with("| Independent (MLP module) |"))
        .unwrap();
    assert!(
        row.starts_with(&format!(
            "| Independent (MLP module) | 15.2 | {:.2} | 9 |",
            err("babi-task1-independent-s1")
        )),
        "{row}"
    );
    assert!(
        md.contains("| MemN2N | 4.2 | (not trained here) | 3 |"),
        "{md}"
    );
    // Task 3 read its training file from the 1k set, and the table says so.
    assert!(
        md.contains(
            "- Task 3 (CommNet) was trained on `en/qa3_three-supporting-facts_train.txt` here."
        ),
        "{md}"
    );
    assert!(md.contains("`commnet reproduce table4 --set task.train.epochs=2"));
    assert!(md.contains("not the paper's protocol"));

    // Nothing left to do: nothing trained, no data needed, the same bytes.
    let log = reproduce(&records, &table, &only, true);
    assert_eq!(
        log.matches("already trained, evaluation on record").count(),
        3,
        "{log}"
    );
    assert_eq!(std::fs::read_to_string(&table).unwrap(), md);

    // A second seed stopped after its first epoch shows as in progress, not as a result.
    let cfg = cell_config("babi-task1-commnet", 2, &tiny()).unwrap();
    let mut s = BabiSession::create(&records, cfg, Some(&babi), 1).unwrap();
    let stop = AtomicBool::new(false);
    let out = s
        .train(&stop, |_| stop.store(true, Ordering::SeqCst))
        .unwrap();
    assert_eq!(out, TrainOutcome::Stopped);
    drop(s);
    reproduce(&records, &table, &["--no-train"], true);
    let md2 = std::fs::read_to_string(&table).unwrap();
    assert_eq!(
        task_row(&md2, 1)[2],
        format!("{:.2} (s2: epoch 1/2)", err("babi-task1-commnet-s1"))
    );
    assert!(md2.contains("| CommNet (MLP module) | 7.1 | "));

    // `sweep plan table4`: one line per task and model, seed 1.
    let plan = commnet(&["sweep", "plan", "table4"], true);
    let lines: Vec<&str> = plan.lines().collect();
    assert_eq!(lines.len(), 40);
    assert_eq!(
        lines[0],
        r#"{"table":"table4","cell":"task1-commnet","preset":"babi-task1-commnet","seed":1,"overrides":[]}"#
    );
    assert!(lines[39].contains(r#""preset":"babi-task20-independent""#));
}
