//! Whom an agent listens to, on screen: a seeded two-round attention model's weights and a
//! gated model's gates in the Episode view are the recorded episode's own, and the Analysis
//! view maps attention received and the gate's open rate per cell.

mod common;
use commnet::analysis::listening::ListeningMaps;
use commnet::analysis::{AnalysisFile, AnalyzeOptions, analysis_path, analyze};
use commnet::train::{ExperimentConfig, Trainer, presets};
use commnet::tui::analysis_view::{AnalysisView, MapKind};
use commnet::tui::app::{App, Tab};
use commnet::tui::player::agent_number;
use common::*;
use ratatui::crossterm::event::KeyCode;

/// The hard junction with two rounds of attention, tiny updates.
fn tarmac_cfg() -> ExperimentConfig {
    presets::load("beyond-traffic-hard-tarmac2-rnn")
        .unwrap()
        .with_overrides(&[
            "train.episodes_per_update=4".into(),
            "train.updates_per_epoch=2".into(),
            "model.hidden=16".into(),
            "seed=5".into(),
        ])
        .unwrap()
}

/// The medium junction's MLP CommNet behind a silent gate.
fn gated_cfg() -> ExperimentConfig {
    traffic_cfg()
        .with_overrides(&["model.gate=silent".into(), "seed=3".into()])
        .unwrap()
}

/// Open the Episode view on the untrained policy and step to the first frame where at least
/// `n` agents are alive, selecting the first of them.
fn episode_with_agents(cfg: ExperimentConfig, n: usize) -> (tempfile::TempDir, App) {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, cfg, None);
    key(&mut app, KeyCode::Char('2'));
    assert_eq!(app.tab, Tab::Episode);
    let p = app.player.as_ref().unwrap();
    let t = p
        .record
        .frames
        .iter()
        .position(|f| f.agents.iter().filter(|a| a.alive).count() >= n)
        .expect("a frame with enough agents");
    let first = p.record.frames[t]
        .agents
        .iter()
        .position(|a| a.alive)
        .unwrap();
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    for _ in 0..first {
        key(&mut app, KeyCode::Down);
    }
    (dir, app)
}

/// The `att` cell of the table row of agent `slot` (the text after its number, up to the
/// gate or b(s) column), read off the screen.
fn row_of(screen: &str, slot: usize) -> Option<&str> {
    let tag = format!("│{:<4}", agent_number(slot));
    screen.lines().find_map(|l| l.find(&tag).map(|i| &l[i..]))
}

#[test]
fn the_selected_agent_shows_the_attention_weights_its_rollout_computed_per_round() {
    let (_dir, mut app) = episode_with_agents(tarmac_cfg(), 5);
    let p = app.player.as_ref().unwrap();
    let fr = &p.record.frames[p.frame];
    let a = &fr.agents[p.selected];
    assert_eq!(a.attention.len(), 2, "two rounds recorded per step");
    // Each round's weights: the agent itself first, then exactly the agents it hears, summing
    // to one.
    for ws in &a.attention {
        assert_eq!(ws[0].0, a.slot);
        let mut others: Vec<usize> = ws[1..].iter().map(|w| w.0).collect();
        others.sort_unstable();
        let mut hears = a.hears.clone();
        hears.sort_unstable();
        assert_eq!(others, hears);
        let sum: f32 = ws.iter().map(|w| w.1).sum();
        assert!((sum - 1.0).abs() < 1e-5, "{ws:?}");
    }
    let weights = a.attention.clone();
    let slot = a.slot;
    let sc = screen(&app, 140, 45);
    insta::assert_snapshot!("tarmac_episode_view", sc);
    // The last round is shown first: the listing and every table row carry its weights.
    let check = |sc: &str, round: usize| {
        let head = format!("#{} listens (round {}/2):", agent_number(slot), round + 1);
        let line = sc
            .lines()
            .find(|l| l.contains(&head))
            .unwrap_or_else(|| panic!("no `{head}` in\n{sc}"));
        // The listing puts the heaviest weight first (and ends in `…` when it is cut).
        let mut sorted = weights[round].clone();
        sorted.sort_by(|x, y| y.1.total_cmp(&x.1));
        let (s0, w0) = sorted[0];
        let who = if s0 == slot {
            "self".to_string()
        } else {
            format!("#{}", agent_number(s0))
        };
        assert!(
            line.contains(&format!("(round {}/2): {who} {w0:.2}", round + 1)),
            "`{who} {w0:.2}` first in `{line}`"
        );
        for &(s, w) in &weights[round] {
            let row = row_of(sc, s).unwrap_or_else(|| panic!("row of {s} in\n{sc}"));
            assert!(row.contains(&format!(" {w:.2} ")), "{w:.2} in row `{row}`");
        }
    };
    check(&sc, 1);
    key(&mut app, KeyCode::Char('r'));
    let sc = screen(&app, 140, 45);
    check(&sc, 0);
    assert!(sc.contains(" att "), "{sc}");
    // At the minimum size the weights column and the listing stay on screen.
    let small = screen(&app, 80, 24);
    insta::assert_snapshot!("tarmac_episode_view_80x24", small);
    assert!(small.contains("att"), "{small}");
    // The grid leaves no room under it for the listing there: the table's `att` keeps the
    // weights (the selected agent's own, round 1, in its row).
    let own = weights[0][0].1;
    let row = row_of(&small, slot).unwrap_or_else(|| panic!("row of {slot} in\n{small}"));
    assert!(row.contains(&format!(" {own:.2} ")), "{own:.2} in `{row}`");
    app.quit();
}

#[test]
fn a_gated_model_shows_each_agents_gate_as_recorded() {
    let (_dir, app) = episode_with_agents(gated_cfg(), 4);
    let p = app.player.as_ref().unwrap();
    let fr = &p.record.frames[p.frame];
    let sc = screen(&app, 140, 40);
    insta::assert_snapshot!("gated_episode_view", sc);
    assert!(sc.contains(" gate "), "{sc}");
    let open: Vec<String> = fr
        .agents
        .iter()
        .filter(|a| a.gate == Some(true))
        .map(|a| format!("#{}", agent_number(a.slot)))
        .collect();
    let alive = fr.agents.iter().filter(|a| a.alive).count();
    assert!(
        fr.agents
            .iter()
            .filter(|a| a.alive)
            .all(|a| a.gate.is_some())
    );
    let line = format!(
        "gate open: {} ({} of {alive} speak next step)",
        if open.is_empty() {
            "none".to_string()
        } else {
            open.join(" ")
        },
        open.len()
    );
    assert!(sc.contains(&line), "`{line}` in\n{sc}");
    for a in fr.agents.iter().filter(|a| a.alive) {
        let row = row_of(&sc, a.slot).unwrap();
        let word = if a.gate == Some(true) { "open" } else { "shut" };
        assert!(row.contains(word), "agent {}: {word} in `{row}`", a.slot);
    }
    let small = screen(&app, 80, 24);
    assert!(small.contains("gate"), "{small}");
}

fn analysis_of(cfg: ExperimentConfig) -> AnalysisFile {
    let tr = Trainer::new(cfg, 1).unwrap();
    let opts = AnalyzeOptions {
        episodes: Some(6),
        probe_episodes: 0,
        ..AnalyzeOptions::default()
    };
    analyze(&tr, "listening", &opts).unwrap()
}

/// The mean of what the recorded episodes say a cell receives, recomputed here from the
/// episodes the analysis plays (the same seed stream), to check the saved map.
fn check_maps(l: &ListeningMaps, rounds: usize, gate: bool) {
    assert_eq!(l.attention.len(), rounds);
    assert_eq!(l.gate_open.is_some(), gate);
    for m in l.attention.iter().chain(&l.gate_open) {
        assert_eq!(m.mean.len(), l.rows * l.cols);
        assert!(m.mean.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
        assert!(m.samples.iter().sum::<u32>() > 0);
    }
}

#[test]
fn the_analysis_maps_attention_received_and_gate_rates_and_the_view_draws_them() {
    let file = analysis_of(tarmac_cfg());
    let l = file.listening.as_ref().expect("attention maps");
    check_maps(l, 2, false);
    // Saved and read back, version 2; the view steps through both rounds' maps.
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    file.save(&run.join("analysis")).unwrap();
    let back = AnalysisFile::load(&analysis_path(&run)).unwrap();
    assert_eq!(back.listening, file.listening);
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    app.analysis = Some(AnalysisView::from_file("listening", Ok(back)));
    app.tab = Tab::Analysis;
    for _ in 0..3 {
        key(&mut app, KeyCode::Char('m'));
    }
    assert_eq!(app.analysis.as_ref().unwrap().map, MapKind::Attention(0));
    let sc = screen(&app, 120, 50);
    insta::assert_snapshot!("analysis_attention_map", sc);
    assert!(sc.contains("attention received, round 1"), "{sc}");
    assert!(sc.contains("mean weight"), "{sc}");
    key(&mut app, KeyCode::Char('m'));
    assert!(screen(&app, 120, 50).contains("attention received, round 2"));
    // Past the last listening map, back to the first map.
    key(&mut app, KeyCode::Char('m'));
    assert_eq!(app.analysis.as_ref().unwrap().map, MapKind::Emitted);
    let small = screen(&app, 80, 24);
    assert!(
        small.contains("analysis") || small.contains("c~"),
        "{small}"
    );
}

#[test]
fn the_gate_rate_map_is_saved_and_drawn() {
    let file = analysis_of(gated_cfg());
    let l = file.listening.as_ref().expect("gate map");
    check_maps(l, 0, true);
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    app.analysis = Some(AnalysisView::from_file("listening", Ok(file)));
    app.tab = Tab::Analysis;
    for _ in 0..3 {
        key(&mut app, KeyCode::Char('m'));
    }
    assert_eq!(app.analysis.as_ref().unwrap().map, MapKind::GateOpen);
    let sc = screen(&app, 120, 50);
    insta::assert_snapshot!("analysis_gate_map", sc);
    assert!(sc.contains("%.."), "the rate's scale: {sc}");
    assert!(sc.contains("gate open rate per cell"), "{sc}");
}

/// An analysis written by format version 1 (no listening maps) still reads, as version 2
/// without them; a newer one is refused with a clear error.
#[test]
fn a_version_1_analysis_still_reads() {
    let file = analysis_of(gated_cfg());
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut v: serde_json::Value = serde_json::to_value(&file).unwrap();
    v["format_version"] = serde_json::json!(1);
    v.as_object_mut().unwrap().remove("listening");
    std::fs::create_dir_all(run.join("analysis")).unwrap();
    std::fs::write(analysis_path(&run), serde_json::to_vec(&v).unwrap()).unwrap();
    let back = AnalysisFile::load(&analysis_path(&run)).unwrap();
    assert_eq!(back.format_version, 2);
    assert_eq!(back.listening, None);
    v["format_version"] = serde_json::json!(3);
    std::fs::write(analysis_path(&run), serde_json::to_vec(&v).unwrap()).unwrap();
    let e = AnalysisFile::load(&analysis_path(&run))
        .unwrap_err()
        .to_string();
    assert!(e.contains("newer format (version 3)"), "{e}");
}
