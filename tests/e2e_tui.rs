//! End to end: the real binary in a pseudo-terminal. Keys go in, the screen comes back through
//! a terminal parser; the train view must show a rising epoch counter, and quitting must leave a
//! checkpoint behind; a real mouse click switches views and the wheel scrolls a list.

use portable_pty::{CommandBuilder, PtySize, native_pty_system};
use std::io::{Read, Write};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn epoch_on(screen: &str) -> Option<usize> {
    let i = screen.find(" epoch ")?;
    let rest = &screen[i + 7..];
    rest.split('/').next()?.trim().parse().ok()
}

/// The binary's TUI in a 120x36 pseudo-terminal on a fresh runs folder: its writer, a screen
/// reader, and the child.
struct Tui {
    parser: Arc<Mutex<vt100::Parser>>,
    writer: Box<dyn Write + Send>,
    child: Box<dyn portable_pty::Child + Send + Sync>,
    _dir: tempfile::TempDir,
}

impl Tui {
    fn start(sets: &[&str]) -> Tui {
        let dir = tempfile::tempdir().unwrap();
        let pair = native_pty_system()
            .openpty(PtySize {
                rows: 36,
                cols: 120,
                pixel_width: 0,
                pixel_height: 0,
            })
            .expect("a pseudo-terminal");
        let mut cmd = CommandBuilder::new(env!("CARGO_BIN_EXE_commnet"));
        cmd.args([
            "--dir",
            dir.path().to_str().unwrap(),
            "tui",
            "--threads",
            "1",
        ]);
        for s in sets {
            cmd.args(["--set", s]);
        }
        cmd.env("TERM", "xterm-256color");
        let child = pair.slave.spawn_command(cmd).expect("spawn the binary");
        drop(pair.slave);
        let parser = Arc::new(Mutex::new(vt100::Parser::new(
            std::num::NonZeroU16::new(36).unwrap(),
            std::num::NonZeroU16::new(120).unwrap(),
            0,
        )));
        let mut reader = pair.master.try_clone_reader().unwrap();
        let p2 = parser.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 8192];
            while let Ok(n) = reader.read(&mut buf) {
                if n == 0 {
                    break;
                }
                p2.lock().unwrap().process(&buf[..n]);
            }
        });
        let writer = pair.master.take_writer().unwrap();
        Tui {
            parser,
            writer,
            child,
            _dir: dir,
        }
    }

    fn screen(&self) -> String {
        self.parser.lock().unwrap().screen().contents()
    }

    fn keys(&mut self, k: &[u8]) {
        self.writer.write_all(k).unwrap();
        self.writer.flush().unwrap();
    }

    fn wait(&self, what: &str, secs: u64, cond: impl Fn(&str) -> bool) -> String {
        let start = Instant::now();
        loop {
            let s = self.screen();
            if cond(&s) {
                return s;
            }
            assert!(
                start.elapsed() < Duration::from_secs(secs),
                "timed out waiting for {what}; screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Tui {
    fn drop(&mut self) {
        let _ = self.child.kill();
    }
}

/// (step, last step) of the live episode on screen.
fn live_step(screen: &str) -> Option<(usize, usize)> {
    let i = screen.find("step ")?;
    let (t, rest) = screen[i + 5..].split_once('/')?;
    let last: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    Some((t.trim().parse().ok()?, last.parse().ok()?))
}

/// Seconds of the `elapsed h:mm:ss` clock on screen.
fn elapsed_on(screen: &str) -> Option<u64> {
    let i = screen.find("elapsed ")?;
    let hms: Vec<u64> = screen[i + 8..]
        .split_whitespace()
        .next()?
        .split(':')
        .map(|x| x.parse().ok())
        .collect::<Option<_>>()?;
    (hms.len() == 3).then(|| hms[0] * 3600 + hms[1] * 60 + hms[2])
}

#[test]
fn training_in_the_real_binary_a_live_episode_plays_to_its_last_step_and_the_clock_runs() {
    let mut tui = Tui::start(&["train.episodes_per_update=8", "train.updates_per_epoch=4"]);
    tui.wait("the ready screen", 120, |s| s.contains("READY: press t"));
    // Fastest animation that still shows every step (x4: one step per 100 ms tick).
    tui.keys(b"t+++");
    let first = tui.wait("training", 120, |s| {
        s.contains("TRAINING") && s.contains("speed x4")
    });
    let t0 = elapsed_on(&first).expect("a clock");
    let last = tui.wait("the live episode's last step", 60, |s| {
        live_step(s).is_some_and(|(t, n)| t == n && n > 10)
    });
    assert!(last.contains("episode: "), "{last}");
    let later = tui.wait("the clock to advance", 30, |s| {
        elapsed_on(s).is_some_and(|e| e >= t0 + 2)
    });
    println!("training:\n{first}\nlast step:\n{last}\nlater:\n{later}");
    tui.keys(b"q");
    let start = Instant::now();
    while tui.child.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the binary did not quit"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn the_real_binary_trains_in_a_terminal_and_quits_with_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let pty = native_pty_system();
    let pair = pty
        .openpty(PtySize {
            rows: 36,
            cols: 120,
            pixel_width: 0,
            pixel_height: 0,
        })
        .expect("a pseudo-terminal");
    let mut cmd = CommandBuilder::new(env!("CARGO_BIN_EXE_commnet"));
    cmd.args([
        "--dir",
        dir.path().to_str().unwrap(),
        "tui",
        "--threads",
        "1",
        "--set",
        "train.episodes_per_update=16",
        "--set",
        "train.updates_per_epoch=2",
    ]);
    cmd.env("TERM", "xterm-256color");
    let mut child = pair.slave.spawn_command(cmd).expect("spawn the binary");
    drop(pair.slave);
    let parser = Arc::new(Mutex::new(vt100::Parser::new(
        std::num::NonZeroU16::new(36).unwrap(),
        std::num::NonZeroU16::new(120).unwrap(),
        0,
    )));
    let mut reader = pair.master.try_clone_reader().unwrap();
    let p2 = parser.clone();
    std::thread::spawn(move || {
        let mut buf = [0u8; 8192];
        while let Ok(n) = reader.read(&mut buf) {
            if n == 0 {
                break;
            }
            p2.lock().unwrap().process(&buf[..n]);
        }
    });
    let mut writer = pair.master.take_writer().unwrap();
    let screen = || parser.lock().unwrap().screen().contents();
    let wait = |what: &str, cond: &dyn Fn(&str) -> bool| {
        let start = Instant::now();
        loop {
            let s = screen();
            if cond(&s) {
                return s;
            }
            assert!(
                start.elapsed() < Duration::from_secs(180),
                "timed out waiting for {what}; screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    wait("the ready screen", &|s| s.contains("READY: press t"));
    writer.write_all(b"t").unwrap();
    writer.flush().unwrap();
    let s1 = wait("training", &|s| {
        s.contains("TRAINING") && epoch_on(s).is_some_and(|e| e >= 2)
    });
    let e1 = epoch_on(&s1).unwrap();
    let s2 = wait("a later epoch", &|s| {
        epoch_on(s).is_some_and(|e| e > e1 + 1)
    });
    println!("first:\n{s1}\nlater:\n{s2}");
    writer.write_all(b"q").unwrap();
    writer.flush().unwrap();
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "the binary exits cleanly");
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the binary did not quit"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let runs: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(runs.len(), 1);
    let run = runs[0].as_ref().unwrap().path();
    assert!(
        run.join("checkpoint.bin").exists(),
        "quitting leaves a checkpoint"
    );
    let status = std::fs::read_to_string(run.join("status.json")).unwrap();
    assert!(status.contains("stopped"), "{status}");
}

/// Where `text` starts on a screen: (column, row), both from 0.
fn find_on(screen: &str, text: &str) -> Option<(u16, u16)> {
    screen.lines().enumerate().find_map(|(row, l)| {
        let byte = l.find(text)?;
        Some((l[..byte].chars().count() as u16, row as u16))
    })
}

/// The bytes a terminal sends in SGR mouse mode (1006) for button code `b` at cell
/// (`col`, `row`), from 0: `ESC [ < b ; col+1 ; row+1 M` on press, `m` on release.
fn sgr(b: u8, (col, row): (u16, u16), press: bool) -> Vec<u8> {
    format!(
        "\x1b[<{b};{};{}{}",
        col + 1,
        row + 1,
        if press { 'M' } else { 'm' }
    )
    .into_bytes()
}

/// The real binary reads a real terminal's mouse: a left click on a tab's title switches to
/// that view, and the wheel over the Episode view's agent table moves down the list, the
/// selected agent following the wheel.
#[test]
fn in_the_real_binary_a_click_switches_views_and_the_wheel_scrolls_a_list() {
    let mut tui = Tui::start(&["train.episodes_per_update=8"]);
    let ready = tui.wait("the ready screen", 120, |s| s.contains("READY: press t"));
    let click = |tui: &mut Tui, at: (u16, u16)| {
        tui.keys(&sgr(0, at, true));
        tui.keys(&sgr(0, at, false));
    };
    let runs = find_on(&ready, "3 Runs").expect("the Runs tab");
    click(&mut tui, (runs.0 + 2, runs.1));
    let s = tui.wait("the Runs view", 30, |s| s.contains("No saved runs yet"));
    assert!(!s.contains("READY: press t"), "{s}");
    let episode = find_on(&s, "2 Episode").expect("the Episode tab");
    click(&mut tui, (episode.0 + 3, episode.1));
    tui.wait("the Episode view", 30, |s| s.contains("agents at step"));
    // Step on until the table lists at least four cars.
    let numbers = |s: &str| -> Vec<usize> {
        s.lines()
            .filter_map(|l| {
                let (_, rest) = l.split_once("││")?;
                rest.split_whitespace().next()?.parse().ok()
            })
            .collect()
    };
    let mut s = tui.screen();
    for _ in 0..40 {
        if numbers(&s).len() >= 4 {
            break;
        }
        tui.keys(b"l");
        std::thread::sleep(Duration::from_millis(150));
        s = tui.screen();
    }
    let rows = numbers(&s);
    assert!(rows.len() >= 4, "four cars in the table: {s}");
    assert!(
        s.contains(&format!("forces it for agent {} here", rows[0])),
        "{s}"
    );
    // Three wheel notches down over the table: the selection moves to the fourth row.
    let table = find_on(&s, "agents at step").expect("the agent table");
    let over = (table.0 + 2, table.1 + 3);
    for _ in 0..3 {
        tui.keys(&sgr(65, over, true));
    }
    let fourth = format!("forces it for agent {} here", rows[3]);
    let s = tui.wait("the wheel to move the selection", 30, |s| {
        s.contains(&fourth)
    });
    // And one notch up, back to the third.
    tui.keys(&sgr(64, over, true));
    let third = format!("forces it for agent {} here", rows[2]);
    let back = tui.wait("the wheel up", 30, |s| s.contains(&third));
    println!("after the wheel:\n{s}\nafter one notch up:\n{back}");
    tui.keys(b"q");
    let start = Instant::now();
    while tui.child.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the binary did not quit"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
