//! The workbench's Story view of a bAbI run, rendered into ratatui's TestBackend: a small run
//! trained on stories this test writes itself, its test questions as sentence agents, taking
//! the wheel (a hidden sentence changes the answer, checked against the model's equations
//! computed here), stepping through questions, the mouse, 80x24, and the Runs and Train views.

mod common;
use commnet::babi::BabiData;
use commnet::model::babi::{BabiModel, position_encoding};
use commnet::nn::Mat;
use commnet::session::babi::BabiSession;
use commnet::train::{TaskConfig, presets};
use commnet::tui::app::{App, Tab};
use common::*;
use ratatui::crossterm::event::{KeyCode, KeyModifiers, MouseEvent, MouseEventKind};
use std::path::Path;
use std::sync::atomic::AtomicBool;

const NAMES: [&str; 4] = ["mary", "john", "sandra", "daniel"];
const PLACES: [&str; 4] = ["kitchen", "garden", "hallway", "office"];
const VERBS: [&str; 3] = ["went to the", "moved to the", "journeyed to the"];

/// `n` stories of task 1's form: six moves, a question after the third and the sixth (where is
/// someone who moved, with the line of their last move as the supporting fact).
fn stories(n: usize, seed: u64) -> String {
    let mut x = seed;
    let mut next = |m: usize| {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((x >> 33) as usize) % m
    };
    let mut out = String::new();
    for _ in 0..n {
        let mut id = 0;
        let mut last: Vec<Option<(usize, usize)>> = vec![None; NAMES.len()];
        for _ in 0..2 {
            for _ in 0..3 {
                id += 1;
                let (who, place) = (next(NAMES.len()), next(PLACES.len()));
                let verb = VERBS[next(VERBS.len())];
                let name = NAMES[who];
                let cap = format!("{}{}", name[..1].to_uppercase(), &name[1..]);
                out.push_str(&format!("{id} {cap} {verb} {}.\n", PLACES[place]));
                last[who] = Some((id, place));
            }
            let moved: Vec<usize> = (0..NAMES.len()).filter(|&w| last[w].is_some()).collect();
            let who = moved[next(moved.len())];
            let (line, place) = last[who].unwrap();
            id += 1;
            out.push_str(&format!(
                "{id} Where is {}?\t{}\t{line}\n",
                NAMES[who], PLACES[place]
            ));
        }
    }
    out
}

/// A bAbI run trained for a few epochs on the written stories, in `dir/runs`.
fn trained_run(dir: &Path) -> String {
    let data = dir.join("babi");
    std::fs::create_dir_all(&data).unwrap();
    std::fs::write(data.join("qa1_tiny_train.txt"), stories(40, 1)).unwrap();
    std::fs::write(data.join("qa1_tiny_test.txt"), stories(3, 2)).unwrap();
    let mut cfg = presets::load("babi-task1-commnet").unwrap();
    let TaskConfig::Babi(b) = &mut cfg.task else {
        panic!("a bAbI preset")
    };
    b.data.dir = Some(data);
    b.model.hidden = 16;
    b.train.epochs = 40;
    let runs = dir.join("runs");
    std::fs::create_dir_all(&runs).unwrap();
    let mut s = BabiSession::create(&runs, cfg, None, 1).unwrap();
    s.train(&AtomicBool::new(false), |_| {}).unwrap();
    s.test().unwrap();
    s.run.id().to_string()
}

fn open(dir: &Path) -> App {
    let id = trained_run(dir);
    App::new(dir.join("runs"), 1, traffic_cfg(), Some(id))
}

/// The model's answer distribution for test question `qi` with the statements `hidden` left
/// out, from its parameters by the equations of docs/babi.md (the code's form: the question
/// fused into the encoder, three hops with the skip term, mean communication over the others).
fn expected_probs(m: &BabiModel, data: &BabiData, qi: usize, hidden: &[usize]) -> Vec<f32> {
    let p = |name: &str| m.params.get(m.params.find(name).unwrap()).clone();
    let d = m.cfg.hidden;
    let w = data.max_words;
    let l = position_encoding(d, w);
    let bag = |table: &Mat, words: &[(usize, u32)]| {
        let mut r = Mat::zeros(d, 1);
        for &(pos, word) in words {
            for k in 0..d {
                r[(k, 0)] += l[(k, pos)] * table[(k, word as usize)];
            }
        }
        r
    };
    let relu = |x: Mat| x.map(|v| v.max(0.0));
    let q = &data.test[qi];
    let n = q.context as usize;
    let rq = bag(
        &p("lut_q"),
        &q.words.iter().copied().enumerate().collect::<Vec<_>>(),
    );
    let lut_s = p("lut_s");
    let rs: Vec<Mat> = (0..n)
        .filter(|k| !hidden.contains(k))
        .map(|k| {
            let mut words: Vec<(usize, u32)> = data.stories[q.story as usize][k]
                .iter()
                .copied()
                .enumerate()
                .collect();
            let t = data.vocab.get(&format!("t={}", n - k)).unwrap();
            words.push((w - 1, t));
            bag(&lut_s, &words)
        })
        .collect();
    let (e, eb) = (p("enc_w"), p("enc_b"));
    let mut h: Vec<Mat> = rs.iter().map(|r| relu(&e * relu(&rq + r) + &eb)).collect();
    for i in 0..m.cfg.hops {
        let (hw, hb) = (p(&format!("hop{i}_h")), p(&format!("hop{i}_hb")));
        let (cw, cb) = (p(&format!("hop{i}_c")), p(&format!("hop{i}_cb")));
        let (ww, wb) = (p(&format!("hop{i}_w")), p(&format!("hop{i}_wb")));
        let a = h.len();
        let total: Mat = h.iter().fold(Mat::zeros(d, 1), |s, x| s + x);
        h = (0..a)
            .map(|j| {
                let c = if a > 1 {
                    (&total - &h[j]) / (a - 1) as f32
                } else {
                    Mat::zeros(d, 1)
                };
                let pre = &hw * &h[j] + &hb + &rs[j] + &cw * c + &cb;
                relu(&ww * relu(pre) + &wb)
            })
            .collect();
    }
    let sum: Mat = h.iter().fold(Mat::zeros(d, 1), |s, x| s + x);
    let logits = p("dec_w") * sum + p("dec_b");
    let max = logits.max();
    let z: f32 = logits.iter().map(|x| (x - max).exp()).sum();
    logits.iter().map(|x| (x - max).exp() / z).collect()
}

/// The view's probability format: 3 decimals, or a power of ten below 0.0005.
fn prob(p: f32) -> String {
    if p >= 0.0005 || p == 0.0 {
        format!("{p:.3}")
    } else {
        format!("{p:>5.0e}")
    }
}

/// The answer lines of a screen: `word p` pairs in the order shown (read from the answers
/// panel's column: at 140 columns the sentences' table is on the same rows).
fn answer_lines(sc: &str) -> Vec<(String, String)> {
    let lines: Vec<Vec<char>> = sc.lines().map(|l| l.chars().collect()).collect();
    let (start, col) = lines
        .iter()
        .enumerate()
        .find_map(|(i, l)| {
            let s: String = l.iter().collect();
            let b = s.find("Q where is")?;
            Some((i, s[..b].chars().count()))
        })
        .expect("the question on screen");
    lines[start + 1..]
        .iter()
        .map(|l| l[col..].iter().collect::<String>())
        .take_while(|l| l.contains('█') || l.contains('·'))
        .map(|l| {
            let inner: Vec<&str> = l.split_whitespace().collect();
            (inner[0].to_string(), inner[1].to_string())
        })
        .collect()
}

/// The table row of sentence agent `i` (the rows follow the header, the list unscrolled).
fn agent_row(sc: &str, i: usize) -> &str {
    let head = sc
        .lines()
        .position(|l| l.contains("sentence (one agent each)"))
        .expect("the sentences' table");
    sc.lines().nth(head + 1 + i).unwrap()
}

#[test]
fn a_babi_run_opens_on_its_first_test_question_as_sentence_agents() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = open(dir.path());
    assert_eq!(app.tab, Tab::Story);
    assert!(app.worker.is_none(), "bAbI trains from the command line");
    let sc = screen(&app, 140, 45);
    insta::assert_snapshot!("story_view_140x45", sc);
    let v = app.story.as_ref().unwrap();
    let q = &v.data.test[0];
    // One row per statement before the question, the time words counting down to 1.
    for (i, a) in v.trace.agents.iter().enumerate() {
        assert!(sc.contains(&a.words), "sentence {i} on screen: {sc}");
        assert_eq!(a.time, q.context as usize - i);
    }
    assert!(sc.contains(&format!("Q {}?", v.trace.question)), "{sc}");
    assert!(
        sc.contains("5 Story"),
        "the tab appears once a bAbI run is open"
    );
    // The supporting fact is marked, the true answer ticked, the legend explains both.
    let sup = q.supporting[0] as usize;
    let row = agent_row(&sc, sup);
    assert!(row.contains(&v.trace.agents[sup].words), "{row}");
    assert!(row.contains(" * "), "{row}");
    assert!(sc.contains(" ✓"), "{sc}");
    assert!(sc.contains("a supporting fact of the question"), "{sc}");
    // Its numbers: the probabilities shown are the model's, computed here from its equations.
    let want = expected_probs(&v.model, &v.data, 0, &[]);
    for (i, p) in v.trace.probs.iter().enumerate() {
        assert!(
            (p - want[i]).abs() < 1e-4,
            "word {i}: {p} against {}",
            want[i]
        );
    }
    key(&mut app, KeyCode::Char('1'));
    let sc = screen(&app, 140, 45);
    assert!(
        sc.contains("error (%): training"),
        "the Train view's curves: {sc}"
    );
    assert!(sc.contains("best validation error"), "{sc}");
    assert!(sc.contains("cross-entropy per question"), "{sc}");
}

#[test]
fn hiding_a_sentence_recomputes_the_answer_on_screen() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = open(dir.path());
    let before = answer_lines(&screen(&app, 140, 45));
    let v = app.story.as_ref().unwrap();
    let sup = v.data.test[0].supporting[0] as usize;
    for _ in 0..sup {
        key(&mut app, KeyCode::Down);
    }
    key(&mut app, KeyCode::Char(' '));
    let sc = screen(&app, 140, 45);
    let after = answer_lines(&sc);
    assert_ne!(before, after, "the answer distribution changed");
    let v = app.story.as_ref().unwrap();
    assert!(v.trace.agents[sup].hidden);
    let row = agent_row(&sc, sup);
    assert!(row.contains("x* "), "hidden and supporting: {row}");
    // What the screen shows is the model without that sentence, computed independently.
    let want = expected_probs(&v.model, &v.data, 0, &[sup]);
    assert_eq!(after.len(), 8);
    for (word, p) in &after {
        let i = v.data.vocab.get(word).unwrap() as usize;
        assert_eq!(*p, prob(want[i]), "{word}: {sc}");
    }
    let mut ranked: Vec<usize> = (0..want.len()).collect();
    ranked.sort_by(|&a, &b| want[b].total_cmp(&want[a]).then(a.cmp(&b)));
    assert_eq!(after[0].0, v.data.vocab.words[ranked[0]]);
    assert!(sc.contains("1 hidden"), "{sc}");
    // Shown again, the first distribution is back.
    key(&mut app, KeyCode::Char(' '));
    assert_eq!(answer_lines(&screen(&app, 140, 45)), before);
    key(&mut app, KeyCode::Char(' '));
    key(&mut app, KeyCode::Char('x'));
    assert_eq!(answer_lines(&screen(&app, 140, 45)), before, "x shows all");
}

#[test]
fn keys_step_through_test_questions_and_the_wheel_scrolls_the_sentences() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = open(dir.path());
    let n = app.story.as_ref().unwrap().n_questions();
    assert!(screen(&app, 140, 45).contains(&format!("test question 1/{n}")));
    key(&mut app, KeyCode::Down);
    key(&mut app, KeyCode::Char(' '));
    key(&mut app, KeyCode::Right);
    let sc = screen(&app, 140, 45);
    let v = app.story.as_ref().unwrap();
    assert_eq!(v.index, 1);
    assert!(sc.contains(&format!("test question 2/{n}")), "{sc}");
    assert!(sc.contains(&format!("Q {}?", v.trace.question)), "{sc}");
    assert_eq!(v.trace.n_hidden(), 0, "a new question shows every sentence");
    // The second question of a story reads all six statements before it.
    assert_eq!(v.trace.agents.len(), 6);
    key(&mut app, KeyCode::Char('n'));
    assert_eq!(app.story.as_ref().unwrap().index, 2, "n: the next story");
    key(&mut app, KeyCode::Char('N'));
    assert_eq!(
        app.story.as_ref().unwrap().index,
        0,
        "N: the previous story"
    );
    key(&mut app, KeyCode::End);
    assert_eq!(app.story.as_ref().unwrap().index, n - 1);
    key(&mut app, KeyCode::Home);
    assert_eq!(app.story.as_ref().unwrap().index, 0);
    // The wheel moves the selected sentence, a click selects the row under the pointer.
    let wheel = |app: &mut App, kind| {
        app.on_mouse(MouseEvent {
            kind,
            column: 10,
            row: 8,
            modifiers: KeyModifiers::NONE,
        })
    };
    key(&mut app, KeyCode::Right);
    for _ in 0..6 {
        key(&mut app, KeyCode::Up);
    }
    screen(&app, 80, 24);
    wheel(&mut app, MouseEventKind::ScrollDown);
    wheel(&mut app, MouseEventKind::ScrollDown);
    assert_eq!(app.story.as_ref().unwrap().selected, 2);
    wheel(&mut app, MouseEventKind::ScrollUp);
    assert_eq!(app.story.as_ref().unwrap().selected, 1);
    let sc = screen(&app, 80, 24);
    let words = app.story.as_ref().unwrap().trace.agents[4].words.clone();
    let row = sc.lines().position(|l| l.contains(&words)).unwrap();
    app.on_mouse(MouseEvent {
        kind: MouseEventKind::Down(ratatui::crossterm::event::MouseButton::Left),
        column: 10,
        row: row as u16,
        modifiers: KeyModifiers::NONE,
    });
    assert_eq!(app.story.as_ref().unwrap().selected, 4);
}

#[test]
fn at_80x24_the_story_view_keeps_its_sentences_answers_and_keys() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = open(dir.path());
    key(&mut app, KeyCode::Right);
    let sc = screen(&app, 80, 24);
    insta::assert_snapshot!("story_view_80x24", sc);
    let v = app.story.as_ref().unwrap();
    for a in &v.trace.agents {
        assert!(sc.contains(&a.words), "every sentence fits: {sc}");
    }
    for col in ["Δh1", "Δh3", "D·h"] {
        assert!(sc.contains(col), "{col}: {sc}");
    }
    assert!(sc.contains(&format!("Q {}?", v.trace.question)), "{sc}");
    assert_eq!(answer_lines(&sc).len(), 3);
    assert!(sc.contains("space  hide") && sc.contains("?  help"), "{sc}");
    // The Runs view lists the run with its task and test error.
    key(&mut app, KeyCode::Char('3'));
    let sc = screen(&app, 80, 24);
    let r = app.runs.iter().find(|r| r.babi.is_some()).unwrap();
    let err = r.babi.as_ref().unwrap().test_error.unwrap();
    let line = sc.lines().find(|l| l.contains("babi-task1")).unwrap();
    assert!(line.contains("bAbI 1"), "{line}");
    assert!(line.contains(&format!("{:.1}%", 100.0 * err)), "{line}");
    key(&mut app, KeyCode::Enter);
    assert_eq!(app.tab, Tab::Story, "Enter on a bAbI run opens its stories");
}
