//! bAbI: the loader on hand-written stories (every malformed-line error, both folder layouts,
//! the missing folder and file messages), the batch layout, and training runs (determinism,
//! exact resume, learning a tiny generated task).

use commnet::babi::loader::{BabiError, find_task, parse, read_task_file};
use commnet::babi::{BabiData, BabiDataConfig, Batch};
use std::path::Path;

const TASK: &str = "1 Mary moved to the bathroom.\n\
2 John went to the hallway.\n\
3 Where is Mary? \tbathroom\t1\n\
4 Daniel went back to the hallway.\n\
5 Sandra moved to the garden.\n\
6 Where is Daniel?\thallway\t4\n\
1 Sandra travelled to the office.\n\
2 Sandra picked up the apple there.\n\
3 What is Sandra carrying?\tapple football\t2\n";

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).expect("write a test file");
}

#[test]
fn stories_restart_at_id_1_and_questions_see_the_statements_before_them() {
    let s = parse(TASK).expect("valid");
    assert_eq!(s.len(), 2);
    assert_eq!(s[0].sentences.len(), 4);
    assert_eq!(
        s[0].sentences[0],
        ["mary", "moved", "to", "the", "bathroom"]
    );
    let q = &s[0].questions;
    assert_eq!(q.len(), 2);
    assert_eq!(q[0].words, ["where", "is", "mary"]);
    assert_eq!(q[0].answer, "bathroom");
    assert_eq!(
        (q[0].context, q[0].supporting.clone(), q[0].line),
        (2, vec![0], 3)
    );
    // Line 4 is the story's third statement (the question on line 3 is not one).
    assert_eq!((q[1].context, q[1].supporting.clone()), (4, vec![2]));
    // A multi-word answer becomes one word.
    assert_eq!(s[1].questions[0].answer, "apple,football");
    assert_eq!(s[1].questions[0].supporting, vec![1]);
}

fn err_of(text: &str) -> (usize, String) {
    parse(text).expect_err("malformed")
}

#[test]
fn every_malformed_line_is_named_with_its_line_number() {
    let cases: &[(&str, usize, &str)] = &[
        ("1 A b.\nfoo bar\n", 2, "not a line ID"),
        ("1 A b.\n2\n", 2, "expected `ID text`"),
        ("2 A b.\n", 1, "must start at ID 1"),
        ("1 A b.\n2 C d.\n4 E f.\n", 3, "ID 4 follows ID 2"),
        ("1 A b.\n2 Where is A?\t\t1\n", 2, "without an answer"),
        ("1 A b.\n2 Where is A?\tb\tx\n", 2, "`x` is not a line ID"),
        ("1 A b.\n2 Where is A?\tb\t2\n", 2, "not an earlier line"),
        ("1 A b.\n2 Where is A?\tb\t7\n", 2, "not an earlier line"),
        ("1 A b.\n2 Where?\tb\t1\n3 Who?\tb\t2\n", 3, "is a question"),
        ("1 A b.\n2 Where is A?\tb\t1\textra\n", 2, "extra field"),
        ("1 A b.\n2 Where is A?\n", 2, "needs `<TAB>answer"),
        ("1 A b.\n2  .\n", 2, "empty sentence"),
        ("1 A b.\n2 \tb\t1\n", 2, "empty question"),
    ];
    for &(text, line, what) in cases {
        let (l, m) = err_of(text);
        assert_eq!(l, line, "{text:?}: {m}");
        assert!(m.contains(what), "{text:?}: `{m}` should say `{what}`");
    }
    // Through a file, the error names the file and the line.
    let dir = tempfile::tempdir().expect("temp dir");
    write(dir.path(), "qa1_x_train.txt", "1 A b.\n3 C d.\n");
    let e = read_task_file(&dir.path().join("qa1_x_train.txt")).unwrap_err();
    assert!(matches!(e, BabiError::Malformed { line: 2, .. }));
    let msg = e.to_string();
    assert!(msg.contains("qa1_x_train.txt:2:"), "{msg}");
}

#[test]
fn both_folder_layouts_are_found_and_missing_ones_are_named() {
    let root = tempfile::tempdir().expect("temp dir");
    // v1.2: the tarball's root with `en-10k/` and `en/`, task 3's 10k training file absent.
    let r = root.path();
    std::fs::create_dir_all(r.join("en-10k")).unwrap();
    std::fs::create_dir_all(r.join("en")).unwrap();
    write(
        &r.join("en-10k"),
        "qa1_single-supporting-fact_train.txt",
        TASK,
    );
    write(
        &r.join("en-10k"),
        "qa1_single-supporting-fact_test.txt",
        TASK,
    );
    write(
        &r.join("en-10k"),
        "qa3_three-supporting-facts_test.txt",
        TASK,
    );
    write(&r.join("en"), "qa3_three-supporting-facts_train.txt", TASK);
    let p = find_task(r, "en-10k", None, 1).expect("task 1");
    assert!(
        p.train
            .ends_with("en-10k/qa1_single-supporting-fact_train.txt")
    );
    let e = find_task(r, "en-10k", None, 3).unwrap_err().to_string();
    assert!(e.contains("qa3_*_train.txt") && e.contains("en-10k"), "{e}");
    let p = find_task(r, "en-10k", Some("en"), 3).expect("task 3 from en/");
    assert!(p.train.ends_with("en/qa3_three-supporting-facts_train.txt"));
    assert!(
        p.test
            .ends_with("en-10k/qa3_three-supporting-facts_test.txt")
    );
    let e = find_task(r, "en-10k", None, 2).unwrap_err().to_string();
    assert!(e.contains("task 2") && e.contains("qa2_*_test.txt"), "{e}");
    // The older 1.x layout (and the authors' data folder): the files in the named folder.
    let p = find_task(&r.join("en"), "en-10k", None, 3);
    assert!(p.is_err(), "no test file there");
    write(&r.join("en"), "qa3_three-supporting-facts_test.txt", TASK);
    let p = find_task(&r.join("en"), "en-10k", None, 3).expect("flat layout");
    assert!(p.train.ends_with("en/qa3_three-supporting-facts_train.txt"));
    // A folder that does not exist.
    let e = find_task(&r.join("nope"), "en-10k", None, 1).unwrap_err();
    assert!(matches!(e, BabiError::MissingDir(_)));
    assert!(e.to_string().contains("nope"));
    let cfg = BabiDataConfig::default();
    assert!(matches!(BabiData::load(&cfg), Err(BabiError::NoDir)));
}

#[test]
fn the_dataset_holds_out_the_last_tenth_and_batches_lay_agents_out_per_question() {
    let root = tempfile::tempdir().expect("temp dir");
    let mut train = String::new();
    for i in 0..10 {
        train.push_str(&format!(
            "1 Mary moved to the room{i}.\n2 Where is Mary?\troom{i}\t1\n"
        ));
    }
    write(root.path(), "qa1_a_train.txt", &train);
    write(root.path(), "qa1_a_test.txt", TASK);
    let cfg = BabiDataConfig {
        dir: Some(root.path().to_path_buf()),
        ..BabiDataConfig::default()
    };
    let d = BabiData::load(&cfg).expect("load");
    assert_eq!((d.train.len(), d.valid.len(), d.test.len()), (9, 1, 3));
    assert_eq!(d.vocab.words[0], "nil");
    assert_eq!(
        d.vocab.get("room9").map(|w| w as usize),
        Some(d.valid[0].answer as usize)
    );
    // Longest sentence: 6 words ("daniel went back to the hallway"), plus the time slot.
    assert_eq!(d.max_words, 7);
    // Time words: up to the longest context (4 statements).
    assert_eq!(d.vocab.n_time, 4);
    assert_eq!(d.vocab.len(), d.vocab.n_words + 4);
    let mut b = Batch::default();
    b.fill(&d, d.test.iter());
    assert_eq!(b.groups, vec![0..2, 2..6, 6..8]);
    assert_eq!(b.row_question, vec![0, 0, 1, 1, 1, 1, 2, 2]);
    // Agent 0 of question 0: "mary moved to the bathroom" + time word t=2 in the last slot.
    let bag: Vec<(u32, u32)> = b.sentences.idx
        [b.sentences.offsets[0] as usize..b.sentences.offsets[1] as usize]
        .iter()
        .map(|&i| (b.sentences.pos[i as usize], b.sentences.word[i as usize]))
        .collect();
    let w = |s: &str| d.vocab.get(s).expect("known word");
    assert_eq!(
        bag,
        vec![
            (0, w("mary")),
            (1, w("moved")),
            (2, w("to")),
            (3, w("the")),
            (4, w("bathroom")),
            (6, w("t=2"))
        ]
    );
    // Agent 1 is the last sentence before the question: t=1.
    let last = b.sentences.idx[b.sentences.offsets[2] as usize - 1] as usize;
    assert_eq!(b.sentences.word[last], w("t=1"));
    // "the" at position 3 is one pair shared by every sentence that has it there.
    let the3 = (0..b.sentences.word.len())
        .filter(|&i| b.sentences.word[i] == w("the") && b.sentences.pos[i] == 3)
        .count();
    assert_eq!(the3, 1);
    assert_eq!(b.answers[2], w("apple,football"));
    // With max_sentences 2, question 1 keeps its last two statements.
    let d2 = BabiData::load(&BabiDataConfig {
        max_sentences: 2,
        ..cfg
    })
    .expect("load");
    b.fill(&d2, d2.test.iter());
    assert_eq!(b.groups, vec![0..2, 2..4, 4..6]);
}

// ---------------------------------------------------------------------------------------------
// Training runs on a tiny generated task.

use commnet::session::TrainOutcome;
use commnet::session::babi::BabiSession;
use commnet::train::ExperimentConfig;
use commnet::train::babi::BabiConfig;
use std::sync::atomic::{AtomicBool, Ordering};

/// "Where is X?" after each of three people has moved once: the answer is in one sentence
/// chosen by the question, so an agent must know the question and the others must stay quiet.
fn generated(n: usize, seed: u64) -> String {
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
        out.push_str(&format!(
            "4 Where is {}?\t{}\t{}\n",
            people[q],
            rooms[at[q]],
            q + 1
        ));
    }
    out
}

fn tiny_experiment(dir: &Path, epochs: usize, comm: bool) -> ExperimentConfig {
    write(dir, "qa1_gen_train.txt", &generated(400, 1));
    write(dir, "qa1_gen_test.txt", &generated(100, 2));
    let mut cfg: ExperimentConfig =
        commnet::train::presets::load("babi-task1-commnet").expect("preset");
    let commnet::train::TaskConfig::Babi(b) = &mut cfg.task else {
        panic!("a bAbI preset")
    };
    let b: &mut BabiConfig = b;
    b.data.dir = Some(dir.to_path_buf());
    b.model.hidden = 16;
    b.model.comm = comm;
    b.train.epochs = epochs;
    cfg.seed = 3;
    cfg
}

fn metrics_without_times(run: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(run.join("metrics.jsonl")).expect("metrics");
    text.lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).expect("json line");
            for k in ["questions_per_s", "epoch_s", "wall_s"] {
                v.as_object_mut().expect("object").remove(k);
            }
            v
        })
        .collect()
}

#[test]
fn a_seed_fixes_the_run_for_any_thread_count_and_a_resume_is_exact() {
    let data = tempfile::tempdir().expect("temp dir");
    let runs = tempfile::tempdir().expect("temp dir");
    let cfg = tiny_experiment(data.path(), 3, true);
    let never = AtomicBool::new(false);
    let mut a = BabiSession::create(runs.path(), cfg.clone(), None, 1).expect("create");
    assert_eq!(
        a.train(&never, |_| {}).expect("train"),
        TrainOutcome::Finished
    );
    let mut b = BabiSession::create(runs.path(), cfg.clone(), None, 2).expect("create");
    b.train(&never, |_| {}).expect("train");
    assert_eq!(a.trainer.model.params, b.trainer.model.params);
    assert_eq!(a.trainer.best, b.trainer.best);
    let ma = metrics_without_times(a.run.path());
    assert_eq!(ma.len(), 3);
    assert_eq!(ma, metrics_without_times(b.run.path()));
    // Stop after the first epoch, then resume from the checkpoint: the same bits.
    let mut c = BabiSession::create(runs.path(), cfg, None, 2).expect("create");
    let stop = AtomicBool::new(false);
    let out = c
        .train(&stop, |_| stop.store(true, Ordering::SeqCst))
        .expect("train");
    assert_eq!(out, TrainOutcome::Stopped);
    let id = c.run.id().to_string();
    // One writer per run: while `c` holds the run, a second training session is refused.
    let e = BabiSession::resume(runs.path(), &id, None, 1)
        .err()
        .expect("a second writer is refused")
        .to_string();
    assert!(e.contains("being trained"), "{e}");
    drop(c);
    let mut c = BabiSession::resume(runs.path(), &id, None, 1).expect("resume");
    assert_eq!(c.trainer.state.epoch, 1);
    c.train(&never, |_| {}).expect("train");
    assert_eq!(a.trainer.model.params, c.trainer.model.params);
    assert_eq!(ma, metrics_without_times(c.run.path()));
    // The test report uses the best-validation parameters.
    let r = a.test().expect("test");
    assert_eq!(r.task_error.len(), 1);
    assert_eq!(
        r.best_epoch,
        ma.iter()
            .min_by(|x, y| x["valid_error"]
                .as_f64()
                .partial_cmp(&y["valid_error"].as_f64())
                .expect("finite"))
            .map(|m| m["epoch"].as_u64().expect("epoch") as usize)
            .expect("epochs")
    );
    // A different data file refuses the resume.
    write(data.path(), "qa1_gen_train.txt", &generated(400, 9));
    let e = BabiSession::resume(runs.path(), &id, None, 1)
        .err()
        .expect("refused");
    assert!(e.to_string().contains("differ"), "{e}");
}

#[test]
fn commnet_learns_the_tiny_task_and_beats_chance_by_far() {
    let data = tempfile::tempdir().expect("temp dir");
    let runs = tempfile::tempdir().expect("temp dir");
    let cfg = tiny_experiment(data.path(), 20, true);
    let never = AtomicBool::new(false);
    let mut s = BabiSession::create(runs.path(), cfg, None, 2).expect("create");
    let mut first = None;
    s.train(&never, |m| {
        first.get_or_insert(m.train_loss);
    })
    .expect("train");
    let m = metrics_without_times(s.run.path());
    let last = m.last().expect("epochs");
    // Chance is 3/4 wrong; the answer is one of four rooms named in one of three sentences.
    let r = s.test().expect("test");
    assert!(r.test_error < 0.4, "test error {}", r.test_error);
    assert!(
        last["train_loss"].as_f64().expect("loss") < 0.5 * first.expect("an epoch"),
        "{m:?}"
    );
}
