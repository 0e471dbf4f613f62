//! What the workbench's screen tests share: a small traffic experiment, the screen rendered
//! into ratatui's TestBackend, keys, and waiting on the training worker.
#![allow(dead_code)]

use commnet::train::{ExperimentConfig, presets};
use commnet::tui::app::App;
use commnet::tui::ui;
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::time::{Duration, Instant};

/// The medium junction with tiny updates, so a test's epochs take milliseconds.
pub fn traffic_cfg() -> ExperimentConfig {
    presets::load("traffic-medium-commnet-mlp")
        .unwrap()
        .with_overrides(&[
            "train.episodes_per_update=8".into(),
            "train.updates_per_epoch=2".into(),
            "train.epochs=50".into(),
        ])
        .unwrap()
}

/// The App drawn once at `w` x `h`.
pub fn buffer(app: &App, w: u16, h: u16) -> Buffer {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| ui::render(app, f)).unwrap();
    t.backend().buffer().clone()
}

/// The App drawn once at `w` x `h`, as text, one line per row.
pub fn screen(app: &App, w: u16, h: u16) -> String {
    let buf = buffer(app, w, h);
    let mut s = String::new();
    for y in 0..buf.area.height {
        for x in 0..buf.area.width {
            s.push_str(buf[(x, y)].symbol());
        }
        s.push('\n');
    }
    s
}

pub fn key(app: &mut App, c: KeyCode) {
    app.on_key(KeyEvent::new(c, KeyModifiers::NONE));
}

/// Polls the worker until `cond` holds (two minutes at most).
pub fn wait_for(app: &mut App, what: &str, mut cond: impl FnMut(&App) -> bool) {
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
