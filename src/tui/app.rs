//! The application state and its key handling. Rendering is in [`super::ui`], a pure function
//! of this state.

use super::analysis_view::AnalysisView;
use super::player::Player;
use super::worker::{Control, Snapshot, Source, Worker, WorkerState};
use crate::runs::{RunDir, RunListing, list_runs};
use crate::session::Session;
use crate::train::{EpochMetrics, ExperimentConfig, Trainer};
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tab {
    Train,
    Episode,
    Runs,
    Analysis,
}

impl Tab {
    pub const ALL: [Tab; 4] = [Tab::Train, Tab::Episode, Tab::Runs, Tab::Analysis];
    pub fn title(self) -> &'static str {
        match self {
            Tab::Train => "1 Train",
            Tab::Episode => "2 Episode",
            Tab::Runs => "3 Runs",
            Tab::Analysis => "4 Analysis",
        }
    }
}

/// A saved run as the runs view lists it.
pub struct RunRow {
    pub listing: RunListing,
    pub best: Option<f64>,
    pub metrics: Vec<EpochMetrics>,
    /// Whether `commnet analyze` saved an analysis for it.
    pub has_analysis: bool,
}

pub struct App {
    pub dir: PathBuf,
    pub threads: usize,
    pub tab: Tab,
    pub running: bool,
    pub help: bool,
    pub message: Option<String>,
    pub worker: Option<Worker>,
    pub snapshot: Option<Snapshot>,
    /// Animation: frame index into the live episode, and frames advanced per tick.
    pub anim_frame: usize,
    pub anim_speed: usize,
    pub tick: u64,
    pub player: Option<Player>,
    pub runs: Vec<RunRow>,
    pub run_sel: usize,
    pub marked: Vec<String>,
    pub confirm_delete: bool,
    pub compare: bool,
    pub fps: f64,
    /// Selected alive agent of the live episode (train view).
    pub train_sel: usize,
    /// The saved analysis on show in the Analysis view.
    pub analysis: Option<AnalysisView>,
}

impl App {
    /// The workbench on a new run of `cfg` (ready to train), or on saved run `open`.
    pub fn new(dir: PathBuf, threads: usize, cfg: ExperimentConfig, open: Option<String>) -> App {
        let mut app = App {
            dir: dir.clone(),
            threads,
            tab: Tab::Train,
            running: true,
            help: false,
            message: None,
            worker: None,
            snapshot: None,
            anim_frame: 0,
            anim_speed: 1,
            tick: 0,
            player: None,
            runs: Vec::new(),
            run_sel: 0,
            marked: Vec::new(),
            confirm_delete: false,
            compare: false,
            fps: 0.0,
            train_sel: 0,
            analysis: None,
        };
        app.refresh_runs();
        match open {
            Some(run) => {
                app.open_run(&run);
                app.worker = Some(Worker::spawn(Source::Resume { dir, run }, threads));
            }
            None => {
                if let Ok(t) = Trainer::new(cfg.clone(), 1) {
                    app.player = Some(Player::new(t, format!("{} (untrained)", cfg.name), 0));
                }
                app.worker = Some(Worker::spawn(
                    Source::New {
                        dir,
                        cfg: Box::new(cfg),
                    },
                    threads,
                ));
            }
        }
        app
    }

    /// Take the newest snapshot (latest wins: older ones are dropped unseen).
    pub fn poll_worker(&mut self) {
        if let Some(w) = &self.worker {
            let mut latest = None;
            while let Ok(s) = w.rx.try_recv() {
                latest = Some(s);
            }
            if let Some(s) = latest {
                let new_episode = match (&self.snapshot, &s.episode) {
                    (Some(old), Some(e)) => old
                        .episode
                        .as_ref()
                        .is_none_or(|o| !std::sync::Arc::ptr_eq(o, e)),
                    _ => true,
                };
                if new_episode {
                    self.anim_frame = 0;
                }
                if let Some(m) = &s.message {
                    self.message = Some(m.clone());
                }
                self.snapshot = Some(s);
            }
        }
    }

    /// One animation tick (every ~100 ms).
    pub fn on_tick(&mut self) {
        self.tick += 1;
        let frames = self
            .snapshot
            .as_ref()
            .and_then(|s| s.episode.as_ref())
            .and_then(|r| r.episodes.first())
            .map_or(0, |e| e.frames.len());
        if frames > 0
            && self
                .tick
                .is_multiple_of((4 / self.anim_speed.min(4)).max(1) as u64)
        {
            self.anim_frame = (self.anim_frame + self.anim_speed.saturating_sub(3).max(1)) % frames;
        }
        if let Some(p) = &mut self.player
            && p.playing
            && self.tick.is_multiple_of(3)
        {
            if p.frame + 1 >= p.n_frames() {
                p.playing = false;
            } else {
                p.step(1);
            }
        }
    }

    pub fn refresh_runs(&mut self) {
        self.runs = list_runs(&self.dir)
            .into_iter()
            .map(|listing| {
                let metrics: Vec<EpochMetrics> = RunDir::open(&listing.path)
                    .ok()
                    .and_then(|r| r.read_metrics().ok())
                    .unwrap_or_default();
                let best = metrics
                    .iter()
                    .map(|m| m.score)
                    .fold(None, |a: Option<f64>, b| Some(a.map_or(b, |a| a.max(b))));
                RunRow {
                    has_analysis: crate::analysis::analysis_path(&listing.path).is_file(),
                    listing,
                    best,
                    metrics,
                }
            })
            .collect();
        self.run_sel = self.run_sel.min(self.runs.len().saturating_sub(1));
    }

    fn open_run(&mut self, run: &str) {
        match Session::open(&self.dir, run, 1) {
            Ok(s) => {
                let src = format!("{} @ epoch {}", s.run.id(), s.trainer.epoch);
                self.player = Some(Player::new(s.trainer, src, 0));
                self.tab = Tab::Episode;
                self.message = Some(format!("opened {run}"));
            }
            Err(e) => self.message = Some(format!("cannot open {run}: {e}")),
        }
    }

    pub fn worker_state(&self) -> Option<&WorkerState> {
        self.snapshot.as_ref().map(|s| &s.state)
    }

    /// Quit: a running training saves a checkpoint first (the worker does it on Quit).
    pub fn quit(&mut self) {
        if let Some(w) = self.worker.take() {
            w.shutdown();
        }
        self.running = false;
    }

    pub fn on_key(&mut self, k: KeyEvent) {
        if k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL) {
            self.quit();
            return;
        }
        if self.help {
            self.help = false;
            return;
        }
        if self.confirm_delete {
            self.confirm_delete = false;
            if k.code == KeyCode::Char('y') {
                self.delete_selected();
            } else {
                self.message = Some("delete cancelled".into());
            }
            return;
        }
        match k.code {
            KeyCode::Char('q') => self.quit(),
            KeyCode::Char('?') => self.help = true,
            KeyCode::Char('1') => self.tab = Tab::Train,
            KeyCode::Char('2') => self.tab = Tab::Episode,
            KeyCode::Char('3') => {
                self.refresh_runs();
                self.tab = Tab::Runs;
            }
            KeyCode::Char('4') => self.show_analysis(),
            KeyCode::Tab => {
                let i = Tab::ALL.iter().position(|&t| t == self.tab).unwrap_or(0);
                self.tab = Tab::ALL[(i + 1) % Tab::ALL.len()];
                if self.tab == Tab::Runs {
                    self.refresh_runs();
                }
            }
            _ => match self.tab {
                Tab::Train => self.train_key(k),
                Tab::Episode => self.episode_key(k),
                Tab::Runs => self.runs_key(k),
                Tab::Analysis => self.analysis_key(k),
            },
        }
    }

    fn train_key(&mut self, k: KeyEvent) {
        let Some(w) = &self.worker else { return };
        let state = self.snapshot.as_ref().map(|s| s.state.clone());
        match k.code {
            KeyCode::Char('t') | KeyCode::Enter | KeyCode::Char(' ') | KeyCode::Char('p') => {
                match state {
                    Some(WorkerState::Ready) => {
                        w.send(Control::Start);
                        self.message = Some("training started".into());
                    }
                    Some(WorkerState::Running) => {
                        w.send(Control::Pause);
                        self.message = Some("pausing after this update...".into());
                    }
                    Some(WorkerState::Paused) | Some(WorkerState::Stopped) => {
                        w.send(Control::Resume);
                        self.message = Some("resumed".into());
                    }
                    _ => {}
                }
            }
            KeyCode::Char('s') => {
                if matches!(
                    state,
                    Some(WorkerState::Running) | Some(WorkerState::Paused)
                ) {
                    w.send(Control::SaveNow);
                    self.message = Some("saving a checkpoint...".into());
                } else {
                    self.message = Some("nothing to save yet: start training with t".into());
                }
            }
            KeyCode::Char('+') | KeyCode::Char('=') => {
                self.anim_speed = (self.anim_speed + 1).min(8)
            }
            KeyCode::Char('-') => self.anim_speed = self.anim_speed.saturating_sub(1).max(1),
            KeyCode::Down | KeyCode::Char('j') => self.train_sel = self.train_sel.saturating_add(1),
            KeyCode::Up | KeyCode::Char('k') => self.train_sel = self.train_sel.saturating_sub(1),
            _ => {}
        }
    }

    fn episode_key(&mut self, k: KeyEvent) {
        let Some(p) = &mut self.player else {
            self.message = Some("no policy loaded: open a run from the Runs view (3)".into());
            return;
        };
        match k.code {
            KeyCode::Right | KeyCode::Char('l') => p.step(1),
            KeyCode::Left | KeyCode::Char('h') => p.step(-1),
            KeyCode::Home => p.jump_start(),
            KeyCode::End => p.jump_end(),
            KeyCode::Char(' ') => p.playing = !p.playing,
            KeyCode::Down | KeyCode::Char('j') => p.select(1),
            KeyCode::Up | KeyCode::Char('k') => p.select(-1),
            KeyCode::Char('n') => {
                let s = p.seed + 1;
                p.reseed(s);
                self.message = Some(format!("episode seed {s}"));
            }
            KeyCode::Char('N') => {
                let s = p.seed.saturating_sub(1);
                p.reseed(s);
                self.message = Some(format!("episode seed {s}"));
            }
            KeyCode::Char('g') | KeyCode::Char('b') | KeyCode::Char('0'..='9') => {
                let action = match k.code {
                    KeyCode::Char('g') => 0,
                    KeyCode::Char('b') => 1,
                    KeyCode::Char(c) => c.to_digit(10).unwrap_or(0),
                    _ => 0,
                };
                self.message = Some(if p.take_wheel(action) {
                    format!(
                        "took the wheel: action {action} forced at step {}; re-simulated with seed {}",
                        p.frame, p.seed
                    )
                } else {
                    "cannot steer here (pick an alive agent before the last step)".into()
                });
            }
            KeyCode::Char('x') => {
                p.overrides.clear();
                let s = p.seed;
                p.reseed(s);
                self.message = Some("overrides cleared".into());
            }
            _ => {}
        }
    }

    fn runs_key(&mut self, k: KeyEvent) {
        let n = self.runs.len();
        match k.code {
            KeyCode::Down | KeyCode::Char('j') if n > 0 => self.run_sel = (self.run_sel + 1) % n,
            KeyCode::Up | KeyCode::Char('k') if n > 0 => self.run_sel = (self.run_sel + n - 1) % n,
            KeyCode::Char('R') => self.refresh_runs(),
            KeyCode::Enter => {
                if let Some(r) = self.runs.get(self.run_sel) {
                    let id = r.listing.id.clone();
                    if r.listing.summary.is_err() {
                        self.message = Some(format!(
                            "{id} cannot be opened: its files are broken (d deletes it)"
                        ));
                    } else {
                        self.open_run(&id);
                    }
                }
            }
            KeyCode::Char('r') => {
                if let Some(r) = self.runs.get(self.run_sel) {
                    let busy = matches!(self.worker_state(), Some(WorkerState::Running));
                    if busy {
                        self.message =
                            Some("a training is running: pause or finish it first".into());
                    } else {
                        let id = r.listing.id.clone();
                        if let Some(w) = self.worker.take() {
                            w.shutdown();
                        }
                        self.snapshot = None;
                        let w = Worker::spawn(
                            Source::Resume {
                                dir: self.dir.clone(),
                                run: id.clone(),
                            },
                            self.threads,
                        );
                        w.send(Control::Resume);
                        self.worker = Some(w);
                        self.tab = Tab::Train;
                        self.message = Some(format!("resuming {id}"));
                    }
                }
            }
            KeyCode::Char(' ') => {
                if let Some(r) = self.runs.get(self.run_sel) {
                    let id = r.listing.id.clone();
                    if let Some(i) = self.marked.iter().position(|m| *m == id) {
                        self.marked.remove(i);
                    } else {
                        self.marked.push(id);
                    }
                }
            }
            KeyCode::Char('c') => self.compare = !self.compare,
            KeyCode::Char('a') => {
                if let Some(r) = self.runs.get(self.run_sel) {
                    let (id, path) = (r.listing.id.clone(), r.listing.path.clone());
                    self.open_analysis(&id, &path);
                }
            }
            KeyCode::Char('d') if n > 0 => {
                self.confirm_delete = true;
            }
            _ => {}
        }
    }

    /// Load a run's saved analysis into the Analysis view (an unreadable one shows its error).
    pub fn open_analysis(&mut self, id: &str, path: &std::path::Path) {
        let v = AnalysisView::load(id, path);
        self.message = Some(match &v.file {
            Ok(_) => format!("analysis of {id}: ↑/↓ cluster, m map, p probe, z PC2/PC3"),
            Err(e) => format!("cannot read the analysis of {id}: {e}"),
        });
        self.analysis = Some(v);
        self.tab = Tab::Analysis;
    }

    /// The Analysis view; with nothing loaded yet, the first saved run that has an analysis
    /// (the shipped example on a fresh clone).
    fn show_analysis(&mut self) {
        if self.analysis.is_none() {
            if self.runs.is_empty() {
                self.refresh_runs();
            }
            let found = self
                .runs
                .iter()
                .find(|r| r.has_analysis)
                .map(|r| (r.listing.id.clone(), r.listing.path.clone()));
            if let Some((id, path)) = found {
                return self.open_analysis(&id, &path);
            }
        }
        self.tab = Tab::Analysis;
    }

    fn analysis_key(&mut self, k: KeyEvent) {
        let Some(v) = &mut self.analysis else {
            self.message = Some("no analysis: press a on a run in the Runs view (3)".into());
            return;
        };
        match k.code {
            KeyCode::Down | KeyCode::Char('j') => v.select(1),
            KeyCode::Up | KeyCode::Char('k') => v.select(-1),
            KeyCode::Char('m') => v.map = v.map.next(),
            KeyCode::Char('z') => v.pc3 = !v.pc3,
            KeyCode::Char('p') => {
                if let Err(e) = v.toggle_probe() {
                    self.message = Some(e);
                } else {
                    v.cluster = None;
                }
            }
            _ => {}
        }
    }

    fn delete_selected(&mut self) {
        let Some(r) = self.runs.get(self.run_sel) else {
            return;
        };
        let id = r.listing.id.clone();
        if self.snapshot.as_ref().and_then(|s| s.run_id.as_deref()) == Some(id.as_str()) {
            self.message = Some(format!(
                "{id} is the run being trained: quit or switch first"
            ));
            return;
        }
        let res = RunDir::open(&r.listing.path).and_then(|d| d.delete());
        self.message = Some(match res {
            Ok(()) => format!("deleted {id}"),
            Err(e) => format!("cannot delete {id}: {e}"),
        });
        self.marked.retain(|m| *m != id);
        self.refresh_runs();
    }
}
