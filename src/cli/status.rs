//! A one-line progress display on standard error for long headless work (`train`, `analyze`),
//! drawn over itself with a carriage return, as `indicatif` would. Only on a terminal: piped or
//! redirected, standard error gets nothing from here, so logs stay clean.

use std::io::{IsTerminal, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// `h:mm:ss`.
pub fn hms(s: f64) -> String {
    let s = s.max(0.0) as u64;
    format!("{}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
}

/// The status line: drawn at most five times a second, cleared before normal output.
pub struct StatusLine {
    on: bool,
    last: Option<Instant>,
}

impl StatusLine {
    /// A status line on standard error, drawn only if that is a terminal and not `quiet`.
    pub fn stderr(quiet: bool) -> StatusLine {
        StatusLine {
            on: !quiet && std::io::stderr().is_terminal(),
            last: None,
        }
    }

    /// Show `text` (rate-limited; cut to the terminal's width).
    pub fn show(&mut self, text: &str) {
        if !self.on
            || self
                .last
                .is_some_and(|t| t.elapsed() < Duration::from_millis(200))
        {
            return;
        }
        self.last = Some(Instant::now());
        let width = crossterm::terminal::size().map_or(80, |(w, _)| w as usize);
        let text: String = text.chars().take(width.saturating_sub(1)).collect();
        let mut e = std::io::stderr().lock();
        let _ = write!(e, "\r\x1b[K{text}");
        let _ = e.flush();
    }

    /// Erase the line (before a line of normal output, and at the end).
    pub fn clear(&mut self) {
        if self.on && self.last.is_some() {
            let mut e = std::io::stderr().lock();
            let _ = write!(e, "\r\x1b[K");
            let _ = e.flush();
            self.last = None;
        }
    }
}

/// Remaining time from the fraction done since `start` (linear), as the status line shows it.
pub fn eta(start: Instant, done: f64) -> String {
    let el = start.elapsed().as_secs_f64();
    if done <= 0.0 || el < 1.0 {
        return "estimating".into();
    }
    hms(el * (1.0 - done).max(0.0) / done)
}

/// A status line redrawn by its own thread while work that reports no progress runs: the
/// elapsed time and the time left of an `expected_s` estimate, until dropped.
pub struct Ticker {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Ticker {
    pub fn start(what: String, expected_s: f64, quiet: bool) -> Ticker {
        let stop = Arc::new(AtomicBool::new(false));
        let s2 = stop.clone();
        let mut line = StatusLine::stderr(quiet);
        let handle = line.on.then(|| {
            std::thread::spawn(move || {
                let t0 = Instant::now();
                while !s2.load(Ordering::Relaxed) {
                    let el = t0.elapsed().as_secs_f64();
                    let left = if el < expected_s {
                        format!("about {} left", hms(expected_s - el))
                    } else {
                        "finishing".into()
                    };
                    line.show(&format!("{what}  {} elapsed, {left}", hms(el)));
                    std::thread::sleep(Duration::from_millis(250));
                }
                line.clear();
            })
        });
        Ticker { stop, handle }
    }
}

impl Drop for Ticker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
