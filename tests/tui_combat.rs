//! The workbench's combat screens, rendered into ratatui's TestBackend: the train view, the
//! episode view with the agent table's combat columns and the map's hits, and take the wheel
//! on a shot.

mod common;
use commnet::train::{ExperimentConfig, presets};
use commnet::tui::app::{App, Tab};
use common::*;
use ratatui::crossterm::event::KeyCode;

/// A 7x7 map with teams placed close (offsets of 2), so the first episode has fighting in it.
fn combat_cfg() -> ExperimentConfig {
    presets::load("combat-commnet-mlp")
        .unwrap()
        .with_overrides(&[
            "train.episodes_per_update=4".into(),
            "train.updates_per_epoch=2".into(),
            "task.dispersion=2".into(),
            "task.size=7".into(),
        ])
        .unwrap()
}

#[test]
fn combat_train_view_ready_screen() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, combat_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let s = screen(&app, 140, 40);
    insta::assert_snapshot!("combat_train_view_ready", s);
    assert!(s.contains("Table 3 (left), CommNet, MLP"), "{s}");
    assert!(s.contains("A marines, B bots"), "{s}");
    app.quit();
}

#[test]
fn combat_episode_view_shows_health_cooldown_target_and_hits() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, combat_cfg(), None);
    key(&mut app, KeyCode::Char('2'));
    assert_eq!(app.tab, Tab::Episode);
    // The first step after which someone was hit: its frame draws the hits.
    let p = app.player.as_ref().unwrap();
    let t = p
        .record
        .frames
        .iter()
        .position(|f| f.trace.as_ref().is_some_and(|tr| !tr.hits.is_empty()))
        .expect("a hit in the first episode");
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    let sc = screen(&app, 140, 40);
    insta::assert_snapshot!("combat_episode_view", sc);
    assert!(sc.contains("hits "), "{sc}");
    for col in ["hp", "cd", "target"] {
        assert!(sc.contains(col), "the agent table has `{col}`: {sc}");
    }
    app.quit();
}

#[test]
fn take_the_wheel_forces_a_marine_to_shoot_and_resimulates() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, combat_cfg(), None);
    key(&mut app, KeyCode::Char('2'));
    let p = app.player.as_ref().unwrap();
    let m = 5;
    // A marine in play that did not choose to shoot bot B1 (action 5 + m).
    let shoot_b1 = (5 + m) as u32;
    let (t, sel) = p
        .record
        .frames
        .iter()
        .enumerate()
        .find_map(|(t, f)| {
            f.agents
                .iter()
                .position(|a| a.alive && a.action[0] != shoot_b1)
                .map(|i| (t, i))
        })
        .expect("a marine in play");
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    for _ in 0..sel {
        key(&mut app, KeyCode::Down);
    }
    for _ in 0..shoot_b1 {
        key(&mut app, KeyCode::Char(']'));
    }
    assert!(screen(&app, 140, 40).contains(" shoot B1 "));
    let before = app.player.as_ref().unwrap().record.clone();
    key(&mut app, KeyCode::Enter);
    let p = app.player.as_ref().unwrap();
    let slot = before.frames[t].agents[sel].slot;
    assert_eq!(p.overrides, vec![(t, 0, slot, shoot_b1)]);
    let after = &p.record;
    for k in 0..=t {
        assert_eq!(
            before.frames[k].trace, after.frames[k].trace,
            "steps up to the forced one are unchanged"
        );
    }
    assert_eq!(after.frames[t].agents[sel].action[0], shoot_b1);
    // The forced step records the marine's shot (5 + unit index of B1 = 5 + m).
    let tr = after.frames[t + 1].trace.as_ref().unwrap();
    let cmd = tr.commands[slot];
    let cd_before = before.frames[t].trace.as_ref().unwrap().units[slot].cooldown;
    if cd_before == 0 {
        assert_eq!(cmd, Some(5 + m), "a ready marine fires");
        assert_eq!(tr.units[slot].cooldown, 1, "and cools down");
    }
    let sc = screen(&app, 140, 40);
    insta::assert_snapshot!("combat_take_the_wheel", sc);
    assert!(app.message.as_deref().unwrap().contains("shoot B1 forced"));
    app.quit();
}

#[test]
fn the_analysis_view_colours_and_tables_a_combat_run_by_action_and_health() {
    use commnet::analysis::cluster::ClusterChoice;
    use commnet::analysis::{AnalyzeOptions, analyze};
    use commnet::train::Trainer;
    use commnet::tui::analysis_view::AnalysisView;
    let cfg = combat_cfg();
    let t = Trainer::new(cfg.clone(), 1).unwrap();
    let opts = AnalyzeOptions {
        episodes: Some(6),
        clusters: ClusterChoice::Fixed { k: 3 },
        ..AnalyzeOptions::default()
    };
    let file = analyze(&t, "combat-run", &opts).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, cfg, None);
    app.analysis = Some(AnalysisView::from_file("combat-run", Ok(file)));
    app.tab = Tab::Analysis;
    let s = screen(&app, 140, 40);
    insta::assert_snapshot!("combat_analysis_view", s);
    for row in ["move", "stay", "shoot", "hp 3"] {
        assert!(s.contains(row), "the table has `{row}`: {s}");
    }
    // The selection steps through the kinds of action; the map shows where the shots were.
    for _ in 0..3 {
        key(&mut app, KeyCode::Down);
    }
    assert_eq!(app.analysis.as_ref().unwrap().cluster, Some(2));
    assert!(screen(&app, 140, 40).contains(" shoot emitted at "));
    app.quit();
}
