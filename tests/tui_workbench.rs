//! The workbench's conveniences: the mouse, the Runs list's filter and sort, the legend, the
//! palette, chart smoothing, the resume offer, cells fitted at 80x24 and the levers views.

mod common;
use commnet::session::Session;
use commnet::train::presets;
use commnet::tui::app::{App, Tab};
use commnet::tui::theme;
use common::*;
use ratatui::crossterm::event::{KeyCode, KeyModifiers, MouseButton, MouseEvent, MouseEventKind};
use std::sync::atomic::{AtomicBool, Ordering};

fn mouse(app: &mut App, kind: MouseEventKind, column: u16, row: u16) {
    app.on_mouse(MouseEvent {
        kind,
        column,
        row,
        modifiers: KeyModifiers::NONE,
    });
}

fn click(app: &mut App, column: u16, row: u16) {
    mouse(app, MouseEventKind::Down(MouseButton::Left), column, row);
}

/// `n` run folders `run-00..` whose config is unreadable (they list, as broken runs).
fn broken_runs(dir: &std::path::Path, n: usize) {
    for i in 0..n {
        let d = dir.join(format!("run-{i:02}"));
        std::fs::create_dir(&d).unwrap();
        std::fs::write(d.join("config.json"), "{ not json").unwrap();
    }
}

/// The column of `text` on row `row` of a screen.
fn column_of(sc: &str, row: usize, text: &str) -> u16 {
    let line = sc.lines().nth(row).unwrap();
    let byte = line
        .find(text)
        .unwrap_or_else(|| panic!("{text} on row {row}: {line}"));
    line[..byte].chars().count() as u16
}

#[test]
fn the_mouse_clicks_tabs_runs_and_agents_and_the_wheel_scrolls() {
    let dir = tempfile::tempdir().unwrap();
    broken_runs(dir.path(), 30);
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    let sc = screen(&app, 120, 36);
    click(&mut app, column_of(&sc, 0, "3 Runs") + 2, 0);
    assert_eq!(app.tab, Tab::Runs, "a click on the tab opens the view");
    // Rows start under the tabs, the border and the header: row 3 + 5 is the sixth run.
    let sc = screen(&app, 120, 36);
    click(&mut app, 10, 3 + 5);
    assert_eq!(app.runs[app.run_sel].listing.id, "run-05");
    for _ in 0..3 {
        mouse(&mut app, MouseEventKind::ScrollDown, 10, 10);
    }
    assert_eq!(app.runs[app.run_sel].listing.id, "run-08");
    let after = screen(&app, 120, 36);
    assert_ne!(sc, after);
    let tmp = dir.path().to_str().unwrap();
    insta::assert_snapshot!("mouse_runs_selected", after.replace(tmp, "DIR"));
    // Far down the list, a click still picks the row under the pointer (the list scrolled).
    for _ in 0..20 {
        mouse(&mut app, MouseEventKind::ScrollDown, 10, 10);
    }
    assert_eq!(app.runs[app.run_sel].listing.id, "run-28");
    let sc = screen(&app, 80, 24);
    assert!(!sc.contains("run-05"), "the list scrolled: {sc}");
    let row = sc.lines().position(|l| l.contains("run-20")).unwrap();
    click(&mut app, 10, row as u16);
    assert_eq!(app.runs[app.run_sel].listing.id, "run-20");
    // The agent table.
    click(&mut app, column_of(&sc, 0, "2 Episode") + 1, 0);
    assert_eq!(app.tab, Tab::Episode);
    let p = app.player.as_ref().unwrap();
    let t = p
        .record
        .frames
        .iter()
        .position(|f| f.agents.len() >= 3)
        .expect("a step with three agents");
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    let sc = screen(&app, 120, 36);
    let header = sc.lines().position(|l| l.contains("P(action)")).unwrap();
    let x = column_of(&sc, header, "P(action)");
    click(&mut app, x, header as u16 + 3);
    assert_eq!(app.player.as_ref().unwrap().selected, 2);
    mouse(&mut app, MouseEventKind::ScrollUp, x, 10);
    assert_eq!(app.player.as_ref().unwrap().selected, 1);
    // The wheel scrolls the help; a click closes it.
    app.term_height = 24;
    key(&mut app, KeyCode::Char('?'));
    mouse(&mut app, MouseEventKind::ScrollDown, 40, 10);
    mouse(&mut app, MouseEventKind::ScrollDown, 40, 10);
    assert_eq!(app.help_scroll, 2);
    click(&mut app, 40, 10);
    assert!(!app.help);
    app.quit();
}

#[test]
fn the_runs_list_filters_and_sorts() {
    let dir = tempfile::tempdir().unwrap();
    broken_runs(dir.path(), 12);
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    key(&mut app, KeyCode::Char('3'));
    key(&mut app, KeyCode::Char('/'));
    assert!(app.filter_edit);
    for c in "run-1".chars() {
        key(&mut app, KeyCode::Char(c));
    }
    key(&mut app, KeyCode::Enter);
    assert!(!app.filter_edit);
    let ids: Vec<&str> = app
        .visible_runs()
        .iter()
        .map(|&i| app.runs[i].listing.id.as_str())
        .collect();
    assert_eq!(ids, ["run-10", "run-11"]);
    let sc = screen(&app, 120, 36);
    assert!(sc.contains("filter /run-1 (2 shown)"), "{sc}");
    assert!(!sc.contains("run-09"), "{sc}");
    assert_eq!(app.runs[app.run_sel].listing.id, "run-10");
    key(&mut app, KeyCode::Down);
    assert_eq!(app.runs[app.run_sel].listing.id, "run-11");
    key(&mut app, KeyCode::Down);
    assert_eq!(
        app.runs[app.run_sel].listing.id, "run-10",
        "the selection moves among the shown runs only"
    );
    let tmp = dir.path().to_str().unwrap();
    insta::assert_snapshot!("runs_filtered", screen(&app, 100, 24).replace(tmp, "DIR"));
    // Esc while typing clears the filter; O reverses the order.
    key(&mut app, KeyCode::Char('/'));
    key(&mut app, KeyCode::Esc);
    assert_eq!(app.visible_runs().len(), 12);
    key(&mut app, KeyCode::Char('O'));
    assert_eq!(app.runs[0].listing.id, "run-11");
    let sc = screen(&app, 120, 36);
    assert!(
        sc.contains("run▼"),
        "the header marks the sort column: {sc}"
    );
    key(&mut app, KeyCode::Char('o'));
    assert!(screen(&app, 120, 36).contains("task▼"));
    app.quit();
}

#[test]
fn the_palette_switches_and_the_hears_highlight_is_not_navy() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    key(&mut app, KeyCode::Char('2'));
    let p = app.player.as_ref().unwrap();
    let t = p
        .record
        .frames
        .iter()
        .position(|f| f.agents.iter().any(|a| a.alive && !a.hears.is_empty()))
        .expect("a car that hears another");
    let sel = p.record.frames[t]
        .agents
        .iter()
        .position(|a| a.alive && !a.hears.is_empty())
        .unwrap();
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    app.player.as_mut().unwrap().selected = sel;
    let bgs = |app: &App| {
        let b = buffer(app, 120, 36);
        b.content.iter().map(|c| c.bg).collect::<Vec<_>>()
    };
    theme::set(theme::Theme::Dark);
    let (dark_outline, dark_heard) = (theme::outline_bg(), theme::heard_bg());
    let dark = bgs(&app);
    assert!(dark.contains(&dark_outline) && dark.contains(&dark_heard));
    assert!(!dark.contains(&ratatui::style::Color::Rgb(30, 30, 70)));
    key(&mut app, KeyCode::Char('T'));
    assert_eq!(app.theme, theme::Theme::Light);
    let light = bgs(&app);
    theme::set(theme::Theme::Light);
    assert!(light.contains(&theme::outline_bg()) && light.contains(&theme::heard_bg()));
    assert!(!light.contains(&dark_outline));
    // The first two series (the compare view's first two runs) are not red against green.
    for t in [theme::Theme::Dark, theme::Theme::Light] {
        theme::set(t);
        let hue = |c| match c {
            ratatui::style::Color::Rgb(r, g, b) => (r as i32, g as i32, b as i32),
            c => panic!("{c:?}"),
        };
        let (a, b) = (hue(theme::series(0)), hue(theme::series(1)));
        assert!(a.0 > a.2 && b.2 > b.0, "orange against blue: {a:?} {b:?}");
    }
    app.quit();
}

#[test]
fn the_train_view_explains_its_glyphs_and_smooths_its_charts() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let mut s = app.snapshot.clone().unwrap();
    s.metrics = (1..=8)
        .map(|e| metric(e, if e % 2 == 0 { 0.3 } else { 0.1 }))
        .collect();
    app.accept(s);
    let sc = screen(&app, 140, 45);
    for glyph in ["car 3 braking", "collision", "entry; the arrow", "vision"] {
        assert!(sc.contains(glyph), "legend entry {glyph}: {sc}");
    }
    assert!(sc.contains("failure: share of episodes"), "{sc}");
    assert!(!sc.contains("smoothed"));
    key(&mut app, KeyCode::Char('e'));
    assert_eq!(app.smoothing, 0.6);
    let sc = screen(&app, 140, 45);
    assert!(sc.contains("smoothed 0.60 (e)"), "{sc}");
    insta::assert_snapshot!("train_view_legend_smoothed", sc);
    for _ in 0..3 {
        key(&mut app, KeyCode::Char('e'));
    }
    assert_eq!(app.smoothing, 0.0, "e cycles back to off");
    // A message fades after a few seconds instead of staying for minutes.
    key(&mut app, KeyCode::Char('t'));
    assert_eq!(app.message.as_deref(), Some("training started"));
    for _ in 0..commnet::tui::app::MESSAGE_TICKS + 1 {
        app.on_tick();
    }
    assert_eq!(app.message, None);
    app.quit();
}

fn metric(epoch: usize, failure: f64) -> commnet::train::EpochMetrics {
    serde_json::from_value(serde_json::json!({
        "epoch": epoch, "updates": epoch as u64 * 2, "success": 1.0 - failure, "failure": failure,
        "reward": -1.0 - failure, "baseline_loss": 0.01, "alive": 3.0,
        "score": 1.0 - failure, "paper_score": 1.0 - failure, "xent": 0.5 / epoch as f64,
        "hardness": 1.0, "curriculum_value": null, "episodes_per_s": 10.0,
        "agent_steps_per_s": 100.0, "epoch_s": 1.0, "wall_s": epoch as f64
    }))
    .unwrap()
}

#[test]
fn reopening_offers_to_resume_the_last_unfinished_run() {
    let dir = tempfile::tempdir().unwrap();
    let stop = AtomicBool::new(false);
    let mut s = Session::create(dir.path(), traffic_cfg(), 1).unwrap();
    s.train(
        &stop,
        |_, _| stop.store(true, Ordering::SeqCst),
        |_, _, _| {},
    )
    .unwrap();
    let id = s.run.id().to_string();
    drop(s);
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    assert_eq!(app.resume_offer.as_deref(), Some(id.as_str()));
    wait_for(&mut app, "ready", |a| a.snapshot.is_some());
    let sc = screen(&app, 80, 24);
    assert!(
        sc.contains(&format!("resumes the unfinished run {id}")),
        "{sc}"
    );
    key(&mut app, KeyCode::Char('r'));
    assert_eq!(app.message, Some(format!("resuming {id}")));
    wait_for(&mut app, "the resumed run", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.run_id.as_deref() == Some(id.as_str()))
    });
    assert!(!screen(&app, 80, 24).contains("resumes the unfinished"));
    app.quit();
}

#[test]
fn at_80x24_cells_lose_decimals_or_end_in_an_ellipsis_never_a_silent_cut() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let sc = screen(&app, 80, 24);
    let line2 = sc.lines().nth(2).unwrap();
    assert!(line2.trim_end().ends_with('…'), "{sc}");
    key(&mut app, KeyCode::Char('2'));
    let p = app.player.as_ref().unwrap();
    let t = p
        .record
        .frames
        .iter()
        .position(|f| f.agents.iter().any(|a| a.alive))
        .unwrap();
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    let sc = screen(&app, 80, 24);
    insta::assert_snapshot!("episode_view_80x24", sc);
    app.quit();
}

#[test]
fn levers_views_number_agents_from_one_and_explain_their_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = presets::load("levers-commnet-supervised").unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, cfg, None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let n = app.live.as_ref().unwrap().episodes[0].frames.len();
    // The last frame (the outcome) still counts the agents that played.
    app.anim_frame = n - 1;
    let sc = screen(&app, 140, 45);
    assert!(sc.contains("agents 5"), "{sc}");
    assert!(sc.contains("agent 1 id"), "{sc}");
    assert!(!sc.contains("agent 0 "), "{sc}");
    assert!(sc.contains("score = (distinct-1)/(m-1)"), "{sc}");
    assert!(sc.contains("cross-entropy"), "{sc}");
    assert!(
        !sc.contains("reward per episode") && !sc.contains("baseline loss"),
        "no REINFORCE charts for supervised training: {sc}"
    );
    insta::assert_snapshot!("levers_train_view", sc);
    app.quit();
}
