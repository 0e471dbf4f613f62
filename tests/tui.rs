//! The workbench's screens, rendered into ratatui's TestBackend, and the App driven by keys.

use commnet::session::Session;
use commnet::train::{ExperimentConfig, presets};
use commnet::tui::app::{App, Tab};
use commnet::tui::ui;
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

fn traffic_cfg() -> ExperimentConfig {
    presets::load("traffic-medium-commnet-mlp")
        .unwrap()
        .with_overrides(&[
            "train.episodes_per_update=8".into(),
            "train.updates_per_epoch=2".into(),
            "train.epochs=50".into(),
        ])
        .unwrap()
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

fn key(app: &mut App, c: KeyCode) {
    app.on_key(KeyEvent::new(c, KeyModifiers::NONE));
}

fn wait_for(app: &mut App, what: &str, mut cond: impl FnMut(&App) -> bool) {
    let start = Instant::now();
    while !cond(app) {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(10));
        app.poll_worker();
    }
}

#[test]
fn train_view_ready_screen() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let s = screen(&app, 120, 36);
    insta::assert_snapshot!("train_view_ready", s);
    assert!(s.contains("READY: press t to start training"));
    assert!(s.contains("Table 2 (left), CommNet, MLP"));
    assert!(
        std::fs::read_dir(dir.path()).is_err()
            || std::fs::read_dir(dir.path()).unwrap().next().is_none(),
        "no run folder before training starts"
    );
    app.quit();
}

#[test]
fn training_from_the_app_advances_and_quitting_saves_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "ready", |a| a.snapshot.is_some());
    key(&mut app, KeyCode::Char('t'));
    wait_for(&mut app, "two epochs", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.epoch >= 2)
    });
    let s = screen(&app, 120, 36);
    assert!(s.contains("TRAINING"), "{s}");
    assert!(
        s.contains("score "),
        "the curves have a title with the last score"
    );
    // Pause, then quit: the checkpoint holds the exact update reached.
    key(&mut app, KeyCode::Char('p'));
    wait_for(&mut app, "paused", |a| {
        matches!(
            a.worker_state(),
            Some(commnet::tui::worker::WorkerState::Paused)
        )
    });
    let updates = app.snapshot.as_ref().unwrap().updates;
    key(&mut app, KeyCode::Char('q'));
    assert!(!app.running);
    let run = commnet::runs::list_runs(dir.path()).remove(0);
    let rd = commnet::runs::RunDir::open(&run.path).unwrap();
    let (meta, _) = rd.load_checkpoint().unwrap();
    assert_eq!(meta["trainer"]["update"].as_u64(), Some(updates));
    assert!(rd.read_metrics::<serde_json::Value>().unwrap().len() >= 2);
}

#[test]
fn episode_view_steps_and_take_the_wheel_resimulates_from_there() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    key(&mut app, KeyCode::Char('2'));
    assert_eq!(app.tab, Tab::Episode);
    // Find a step where some agent is alive.
    let p = app.player.as_ref().unwrap();
    let (t, sel) = p
        .record
        .frames
        .iter()
        .enumerate()
        .find_map(|(t, f)| {
            f.agents
                .iter()
                .position(|a| a.alive && a.action[0] == 0)
                .map(|i| (t, i))
        })
        .expect("an alive agent pressing gas");
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    for _ in 0..sel {
        key(&mut app, KeyCode::Down);
    }
    let before = app.player.as_ref().unwrap().record.clone();
    let s = screen(&app, 120, 36);
    assert!(s.contains(&format!("step {t}/")), "{s}");
    assert!(s.contains("agents at step"));
    key(&mut app, KeyCode::Char('b'));
    let p = app.player.as_ref().unwrap();
    assert_eq!(p.overrides.len(), 1);
    let after = &p.record;
    for k in 0..=t {
        assert_eq!(
            before.frames[k].grid, after.frames[k].grid,
            "steps up to the forced one are unchanged"
        );
    }
    assert_ne!(
        before.frames[t + 1].grid,
        after.frames[t + 1].grid,
        "the braking car stays put"
    );
    assert_eq!(after.frames[t].agents[sel].action[0], 1);
    assert!(screen(&app, 120, 36).contains("forced: t"));
    app.quit();
}

#[test]
fn runs_view_lists_broken_runs_and_deletes_after_confirmation() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = traffic_cfg();
    cfg.train.epochs = 1;
    let mut s = Session::create(dir.path(), cfg, 1).unwrap();
    s.train(&AtomicBool::new(false), |_, _| {}, |_, _, _| {})
        .unwrap();
    let broken = dir.path().join("broken-run");
    std::fs::create_dir(&broken).unwrap();
    std::fs::write(broken.join("config.json"), "{ not json").unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    key(&mut app, KeyCode::Char('3'));
    let sc = screen(&app, 120, 36);
    assert!(sc.contains("traffic-medium-commnet-mlp-s1"), "{sc}");
    assert!(sc.contains("BROKEN"), "{sc}");
    // broken-run sorts first.
    assert_eq!(app.runs[app.run_sel].listing.id, "broken-run");
    key(&mut app, KeyCode::Enter);
    assert!(
        app.message.as_deref().unwrap_or("").contains("broken"),
        "opening a broken run explains itself"
    );
    key(&mut app, KeyCode::Char('d'));
    assert!(screen(&app, 120, 36).contains("delete broken-run? y / n"));
    key(&mut app, KeyCode::Char('n'));
    assert!(broken.exists());
    key(&mut app, KeyCode::Char('d'));
    key(&mut app, KeyCode::Char('y'));
    assert!(!broken.exists());
    assert_eq!(app.runs.len(), 1);
    // Open the good run in the episode view.
    key(&mut app, KeyCode::Enter);
    assert_eq!(app.tab, Tab::Episode);
    assert!(screen(&app, 120, 36).contains("@ epoch 1"));
    // Compare overlay.
    key(&mut app, KeyCode::Char('3'));
    key(&mut app, KeyCode::Char(' '));
    key(&mut app, KeyCode::Char('c'));
    assert!(screen(&app, 120, 36).contains("score per epoch (marked runs"));
    app.quit();
}

#[test]
fn small_terminal_and_help_overlay() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    let s = screen(&app, 60, 20);
    assert!(s.contains("needs at least 80x24"), "{s}");
    key(&mut app, KeyCode::Char('?'));
    let s = screen(&app, 120, 36);
    assert!(s.contains("take the wheel"), "{s}");
    key(&mut app, KeyCode::Char('x'));
    assert!(!app.help, "any key closes the help");
    app.quit();
}
