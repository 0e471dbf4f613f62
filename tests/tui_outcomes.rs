//! The Train view charts a task's own outcomes through the shared chart: combat's win, draw
//! and loss rates per epoch (from `metrics.jsonl` lines) and per update of the epoch in
//! progress, with a legend; its enemy health left, not a rate, goes to the title.

mod common;
use commnet::train::{EpochMetrics, ExperimentConfig, presets};
use commnet::tui::app::App;
use commnet::tui::worker::{UpdatePoint, WorkerState};
use common::*;

fn combat_cfg() -> ExperimentConfig {
    presets::load("combat-commnet-mlp")
        .unwrap()
        .with_overrides(&[
            "train.episodes_per_update=4".into(),
            "train.updates_per_epoch=2".into(),
            "task.size=7".into(),
        ])
        .unwrap()
}

/// An epoch's line of `metrics.jsonl` with the given outcomes.
fn epoch(e: usize, win: f64, draw: f64) -> EpochMetrics {
    let line = format!(
        r#"{{"epoch":{e},"updates":{},"success":{win},"failure":{},"reward":-1.5,"baseline_loss":0.3,"alive":5.0,"score":{win},"paper_score":{win},"xent":0.0,"hardness":1.0,"curriculum_value":null,"episodes_per_s":100.0,"agent_steps_per_s":2000.0,"epoch_s":1.0,"wall_s":{e}.0,"outcomes":{{"win":{win},"draw":{draw},"loss":{},"enemy_health":{}}}}}"#,
        e * 2,
        1.0 - win,
        1.0 - win - draw,
        9.0 - 6.0 * win
    );
    serde_json::from_str(&line).unwrap()
}

#[test]
fn a_combat_run_charts_win_draw_and_loss_with_a_legend() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, combat_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let mut s = app.snapshot.clone().unwrap();
    assert_eq!(s.outcome_names, ["win", "draw", "loss", "enemy_health"]);
    s.state = WorkerState::Paused;
    s.message = None;
    s.metrics = (1..=12)
        .map(|e| epoch(e, 0.05 * e as f64, 0.6 - 0.02 * e as f64))
        .collect();
    // Two updates of epoch 13 in progress.
    s.partial = (1..=2)
        .map(|u| UpdatePoint {
            x: 12.0 + u as f64 / 2.0,
            outcomes: [
                ("win", 0.7),
                ("draw", 0.2),
                ("loss", 0.1),
                ("enemy_health", 4.0),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
            ..Default::default()
        })
        .collect();
    s.epoch = 12;
    s.update_in_epoch = 2;
    app.accept(s);
    let sc = screen(&app, 140, 40);
    insta::assert_snapshot!("combat_train_view_outcomes", sc);
    // The title gives the newest value of each; the legend names the three rates.
    assert!(
        sc.contains("win 0.700  draw 0.200  loss 0.100  enemy_health 4.00"),
        "{sc}"
    );
    for name in ["win", "draw", "loss"] {
        assert!(
            sc.lines().any(|l| l.contains(&format!("│{name}"))
                || l.contains(&format!(" {name} ")) && !l.contains("enemy_health")),
            "legend entry `{name}`: {sc}"
        );
    }
    assert!(
        !sc.contains("│failure│"),
        "score/failure give way to the outcomes: {sc}"
    );
    // Curves, not an empty chart: braille dots in the outcomes panel.
    let braille = sc
        .chars()
        .filter(|c| ('\u{2801}'..='\u{28ff}').contains(c))
        .count();
    assert!(braille > 40, "{sc}");
    // At 80x24 the chart keeps its title.
    let small = screen(&app, 80, 24);
    assert!(small.contains("win 0.700"), "{small}");
    app.quit();
}

#[test]
fn a_task_without_outcomes_keeps_score_and_failure() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let mut s = app.snapshot.clone().unwrap();
    assert!(s.outcome_names.is_empty());
    s.state = WorkerState::Paused;
    s.metrics = (1..=5)
        .map(|e| {
            let mut m = epoch(e, 0.1 * e as f64, 0.0);
            m.outcomes.clear();
            m
        })
        .collect();
    app.accept(s);
    let sc = screen(&app, 140, 40);
    assert!(sc.contains("score 0.500  failure 0.500"), "{sc}");
    assert!(!sc.contains("draw"), "{sc}");
    app.quit();
}
