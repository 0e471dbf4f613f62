//! The interpretation analysis end to end: a trained (tiny) run analysed, saved, reloaded,
//! exported; corrupt files rejected with the file named, in the library, the CLI and the TUI.

use commnet::analysis::cluster::ClusterChoice;
use commnet::analysis::record::record_episodes;
use commnet::analysis::{AnalysisFile, AnalyzeOptions, analysis_path, analyze, plots};
use commnet::session::Session;
use commnet::train::presets;
use commnet::tui::app::{App, Tab};
use commnet::tui::ui;
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::sync::atomic::AtomicBool;

fn trained(dir: &std::path::Path, preset: &str, sets: &[&str]) -> Session {
    let cfg = presets::load(preset)
        .unwrap()
        .with_overrides(&sets.iter().map(|s| s.to_string()).collect::<Vec<_>>())
        .unwrap();
    let mut s = Session::create(dir, cfg, 1).unwrap();
    let stop = AtomicBool::new(false);
    s.train(&stop, |_, _| {}, |_, _, _| {}).unwrap();
    s
}

fn traffic_run(dir: &std::path::Path) -> Session {
    trained(
        dir,
        "traffic-medium-commnet-mlp",
        &[
            "train.episodes_per_update=16",
            "train.updates_per_epoch=3",
            "train.epochs=1",
        ],
    )
}

fn opts() -> AnalyzeOptions {
    AnalyzeOptions {
        episodes: Some(8),
        clusters: ClusterChoice::Fixed { k: 3 },
        probe_episodes: 30,
        ..AnalyzeOptions::default()
    }
}

fn screen(app: &App, w: u16, h: u16) -> String {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| ui::render(app, f)).unwrap();
    let buf = t.backend().buffer();
    let mut s = String::new();
    for y in 0..buf.area.height {
        for x in 0..buf.area.width {
            s.push_str(buf[(x, y)].symbol());
        }
        s.push('\n');
    }
    s
}

/// JSON path of the first difference (the full documents are megabytes).
fn first_diff(a: &serde_json::Value, b: &serde_json::Value, path: String) -> String {
    use serde_json::Value::*;
    match (a, b) {
        (Object(x), Object(y)) => {
            for (k, v) in x {
                match y.get(k) {
                    Some(w) if w != v => return first_diff(v, w, format!("{path}/{k}")),
                    None => return format!("{path}/{k} missing"),
                    _ => {}
                }
            }
            format!("{path}: keys differ")
        }
        (Array(x), Array(y)) if x.len() == y.len() => {
            for (i, (v, w)) in x.iter().zip(y).enumerate() {
                if v != w {
                    return first_diff(v, w, format!("{path}/{i}"));
                }
            }
            format!("{path}: ?")
        }
        _ => format!("{path}: {a} vs {b}"),
    }
}

#[test]
fn traffic_analysis_matches_the_recorded_episodes() {
    let d = tempfile::tempdir().unwrap();
    let s = traffic_run(d.path());
    let o = opts();
    let a = analyze(&s.trainer, s.run.id(), &o).unwrap();
    let t = a.traffic.as_ref().unwrap();
    let st = &t.main;
    // The same episodes, recorded again (episodes are a pure function of the seed): one sample
    // per alive car and step, and c~ = (C h + b_C) - b_C of the last hop.
    let recs = record_episodes(&s.trainer, 8, o.eval_seed, o.hardness, &[]).episodes;
    let p = &s.trainer.model.params;
    let b = p.get(p.find("c0_b").unwrap());
    let mut k = 0;
    for (e, r) in recs.iter().enumerate() {
        for f in &r.frames {
            for ag in f.agents.iter().filter(|x| x.alive) {
                let x = &st.samples[k];
                assert_eq!(
                    (x.episode as usize, x.t as usize, x.slot as usize),
                    (e, f.t, ag.slot)
                );
                assert_eq!(Some((x.row as i32, x.col as i32)), ag.pos);
                assert_eq!(x.braked, ag.action[0] == 1);
                let m = ag.messages.last().unwrap();
                let n: f32 = m
                    .iter()
                    .zip(b.as_slice())
                    .map(|(m, b)| (m - b) * (m - b))
                    .sum::<f32>()
                    .sqrt();
                assert!(
                    (x.comm_norm - n).abs() < 1e-3 * n.max(1.0),
                    "{} vs {n}",
                    x.comm_norm
                );
                k += 1;
            }
        }
    }
    assert_eq!(k, st.samples.len());
    assert!(k > 20, "too few car-steps to mean anything: {k}");
    // Clusters partition the samples; per-cell visits add up.
    assert_eq!(st.clustering.k, 3);
    assert_eq!(st.clusters.iter().map(|c| c.size).sum::<usize>(), k);
    assert_eq!(st.heat.visits.iter().sum::<u32>() as usize, k);
    assert!(st.comm_pca.explained_ratio.iter().sum::<f64>() <= 1.0 + 1e-9);
    // The probe: two cars at most, only steps where one braked, on the main axes.
    let pr = t.probe.as_ref().expect("probe");
    assert_eq!(pr.n_max, 2);
    assert_eq!(pr.comm_pca, st.comm_pca);
    let mut per_step = std::collections::HashMap::new();
    for x in &pr.samples {
        *per_step.entry((x.episode, x.t)).or_insert(0) += 1;
    }
    assert!(per_step.values().all(|&n| n <= 2));
    for x in &pr.samples {
        let partner_braked = pr
            .samples
            .iter()
            .any(|y| (y.episode, y.t) == (x.episode, x.t) && y.slot != x.slot && y.braked);
        assert!(x.braked || partner_braked || x.other_braked);
    }

    // Saved, reloaded equal (the labels live in the samples), CSV beside it.
    let dir = analysis_path(s.run.path()).parent().unwrap().to_path_buf();
    let path = a.save(&dir).unwrap();
    let back = AnalysisFile::load(&path).unwrap();
    let mut expect = a.clone();
    let et = expect.traffic.as_mut().unwrap();
    et.main.clustering.labels.clear();
    if let Some(p) = et.probe.as_mut() {
        p.clustering.labels.clear();
    }
    if back != expect {
        let (x, y) = (
            serde_json::to_value(&back).unwrap(),
            serde_json::to_value(&expect).unwrap(),
        );
        panic!(
            "reloaded analysis differs at {}",
            first_diff(&x, &y, String::new())
        );
    }
    let csv = std::fs::read_to_string(dir.join("samples.csv")).unwrap();
    assert_eq!(csv.lines().count(), k + 1);
    assert!(dir.join("clusters.csv").is_file() && dir.join("cells.csv").is_file());

    // Figures: every traffic figure, valid SVG with its title.
    let pdir = d.path().join("plots");
    let files = plots::write_plots(&back, &pdir).unwrap();
    assert_eq!(files.len(), 5);
    let left = std::fs::read_to_string(pdir.join("fig3-left-comm-pca.svg")).unwrap();
    assert!(left.starts_with("<svg") && left.contains("Communication vectors"));
    assert!(left.matches("<circle").count() >= k);

    // The TUI opens it from the Runs view, and the selection is linked across panels.
    let mut app = App::new(
        d.path().to_path_buf(),
        1,
        presets::load("levers-commnet-supervised").unwrap(),
        None,
    );
    app.on_key(KeyEvent::new(KeyCode::Char('4'), KeyModifiers::NONE));
    assert_eq!(app.tab, Tab::Analysis);
    let all = screen(&app, 120, 40);
    assert!(
        all.contains("c~ = C h") && all.contains("hidden h"),
        "{all}"
    );
    assert!(all.contains("all c~ emitted at"), "{all}");
    app.on_key(KeyEvent::new(KeyCode::Down, KeyModifiers::NONE));
    assert_eq!(app.analysis.as_ref().unwrap().cluster, Some(0));
    let one = screen(&app, 120, 40);
    assert!(one.contains(" A emitted at "), "{one}");
    app.on_key(KeyEvent::new(KeyCode::Char('m'), KeyModifiers::NONE));
    assert!(screen(&app, 120, 40).contains("mean |c~| per cell"));
    app.on_key(KeyEvent::new(KeyCode::Char('p'), KeyModifiers::NONE));
    assert!(screen(&app, 120, 40).contains("probe (2 cars"));
    app.quit();
}

#[test]
fn lever_analysis_orders_hidden_states() {
    let d = tempfile::tempdir().unwrap();
    let s = trained(
        d.path(),
        "levers-commnet-supervised",
        &[
            "train.episodes_per_update=16",
            "train.updates_per_epoch=5",
            "train.epochs=1",
        ],
    );
    let o = AnalyzeOptions {
        episodes: Some(40),
        ..AnalyzeOptions::default()
    };
    let a = analyze(&s.trainer, s.run.id(), &o).unwrap();
    let l = a.levers.as_ref().unwrap();
    assert_eq!(l.samples.len(), 40 * 5);
    // Every game holds ranks 0..5 once; IDs within the pool.
    for g in 0..40 {
        let mut r: Vec<u16> = l
            .samples
            .iter()
            .filter(|x| x.game == g)
            .map(|x| x.rank)
            .collect();
        r.sort();
        assert_eq!(r, vec![0, 1, 2, 3, 4]);
    }
    assert!(l.samples.iter().all(|x| x.id < 500));
    assert!(l.spearman_id.iter().all(|r| r.abs() <= 1.0));
    // Concatenated hops: messages (h of every hop but the last) and the final h.
    assert_eq!(l.dims % s.trainer.cfg.model.hidden, 0);
    assert!(l.dims > s.trainer.cfg.model.hidden);
    assert!(
        analyze(
            &s.trainer,
            "x",
            &AnalyzeOptions {
                agents: Some(3),
                ..o
            }
        )
        .is_err()
    );
    let files = plots::write_plots(&a, &d.path().join("p")).unwrap();
    assert_eq!(files.len(), 1);
}

#[test]
fn corrupt_or_newer_analysis_files_are_named() {
    let d = tempfile::tempdir().unwrap();
    let s = trained(
        d.path(),
        "levers-commnet-supervised",
        &[
            "train.episodes_per_update=8",
            "train.updates_per_epoch=1",
            "train.epochs=1",
        ],
    );
    let path = analysis_path(s.run.path());
    // Missing.
    let e = AnalysisFile::load(&path).unwrap_err().to_string();
    assert!(
        e.contains("analysis.json") && e.contains("commnet analyze"),
        "{e}"
    );
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    // Truncated JSON.
    std::fs::write(&path, b"{\"format_version\": 1, \"run\": \"x\", \"ta").unwrap();
    let e = AnalysisFile::load(&path).unwrap_err().to_string();
    assert!(e.contains("analysis.json") && e.contains("corrupt"), "{e}");
    // The CLI says the same and fails.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_commnet"))
        .arg("--dir")
        .arg(d.path())
        .args(["analyze", s.run.id(), "--show"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && text.contains("analysis.json") && text.contains("corrupt"),
        "{text}"
    );
    // The TUI shows it in the view, and nothing else breaks.
    let mut app = App::new(
        d.path().to_path_buf(),
        1,
        presets::load("levers-commnet-supervised").unwrap(),
        None,
    );
    app.on_key(KeyEvent::new(KeyCode::Char('4'), KeyModifiers::NONE));
    let sc = screen(&app, 120, 36);
    assert!(
        sc.contains("cannot be shown") && sc.contains("corrupt"),
        "{sc}"
    );
    app.on_key(KeyEvent::new(KeyCode::Down, KeyModifiers::NONE));
    app.quit();
    // A newer format.
    std::fs::write(&path, b"{\"format_version\": 99}").unwrap();
    let e = AnalysisFile::load(&path).unwrap_err().to_string();
    assert!(e.contains("newer format") && e.contains("99"), "{e}");
    // Valid JSON with inconsistent contents.
    let a = analyze(
        &s.trainer,
        s.run.id(),
        &AnalyzeOptions {
            episodes: Some(5),
            ..AnalyzeOptions::default()
        },
    )
    .unwrap();
    let mut v = serde_json::to_value(&a).unwrap();
    v["levers"] = serde_json::Value::Null;
    std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
    let e = AnalysisFile::load(&path).unwrap_err().to_string();
    assert!(e.contains("corrupt") && e.contains("neither"), "{e}");
}
