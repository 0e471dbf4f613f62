//! The application state and its key handling. Rendering is in [`super::ui`], a pure function
//! of this state.

use super::analysis_view::AnalysisView;
use super::browse::RunSort;
pub use super::eta::Eta;
use super::mouse::Hits;
use super::player::Player;
use super::story_view::{BabiSummary, StoryView};
use super::theme::Theme;
use super::worker::{Control, Snapshot, Source, Worker, WorkerState};
use crate::analysis::record::Recording;
use crate::runs::{RunDir, RunListing, list_runs};
use crate::session::Session;
use crate::train::{EpochMetrics, ExperimentConfig, Trainer};
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::cell::RefCell;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tab {
    Train,
    Episode,
    Runs,
    Analysis,
    /// A bAbI run's test stories (shown as a tab once a bAbI run is open).
    Story,
}

impl Tab {
    pub const ALL: [Tab; 4] = [Tab::Train, Tab::Episode, Tab::Runs, Tab::Analysis];
    pub fn title(self) -> &'static str {
        match self {
            Tab::Train => "1 Train",
            Tab::Episode => "2 Episode",
            Tab::Runs => "3 Runs",
            Tab::Analysis => "4 Analysis",
            Tab::Story => "5 Story",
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
    /// A bAbI run's record (its metrics are not [`EpochMetrics`]).
    pub babi: Option<BabiSummary>,
}

/// Animation steps the last frame of a live episode stays on screen.
pub const END_HOLD: u32 = 3;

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
    /// The live episode being played in the Train view. It plays to its last frame before the
    /// newest one (the snapshot's, from the newest policy) replaces it.
    pub live: Option<Arc<Recording>>,
    /// Ticks the last frame of the live episode has been held.
    pub end_hold: u32,
    /// When the current snapshot arrived, and the time of the frame being drawn: the clock
    /// ticks between snapshots (rendering stays a pure function of the state).
    pub snapshot_at: Instant,
    pub now: Instant,
    /// The smoothed remaining-time estimate.
    pub eta: Eta,
    /// The run the Episode view's policy came from (`None`: the untrained model of the run
    /// being trained) and its epoch, so the view follows the training run.
    pub player_run: Option<String>,
    pub player_epoch: usize,
    /// Lines the help overlay is scrolled by, and the terminal's height (set by the event
    /// loop) to bound it.
    pub help_scroll: u16,
    pub term_height: u16,
    /// Where the last frame drew what a click selects (see [`super::mouse`]).
    pub hits: RefCell<Hits>,
    /// The Runs list's filter text, whether it is being typed, and its sort order.
    pub run_filter: String,
    pub filter_edit: bool,
    pub run_sort: RunSort,
    pub sort_desc: bool,
    /// Colours (dark or light terminal).
    pub theme: Theme,
    /// Weight of the charts' exponential smoothing (0: off), as TensorBoard's slider.
    pub smoothing: f64,
    /// The message on show and the tick it appeared at: it fades after [`MESSAGE_TICKS`].
    message_seen: (Option<String>, u64),
    /// The newest unfinished saved run, offered for resuming on the READY screen.
    pub resume_offer: Option<String>,
    /// The open bAbI run (or preset) of the Story view.
    pub story: Option<StoryView>,
}

/// Ticks (of ~100 ms) a status message stays.
pub const MESSAGE_TICKS: u64 = 60;

/// The smoothing weights `e` cycles through.
pub const SMOOTHING: [f64; 4] = [0.0, 0.6, 0.9, 0.99];

/// What the Analysis view says of a run without a saved analysis.
pub fn no_analysis(id: &str) -> String {
    format!("{id} has no saved analysis yet. Make one with:  commnet analyze {id}")
}

/// Fraction of the run trained at a snapshot.
pub fn progress(s: &Snapshot) -> f64 {
    if s.epochs == 0 {
        return 0.0;
    }
    ((s.epoch as f64 + s.update_in_epoch as f64 / s.updates_per_epoch.max(1) as f64)
        / s.epochs as f64)
        .clamp(0.0, 1.0)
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
            live: None,
            end_hold: 0,
            snapshot_at: Instant::now(),
            now: Instant::now(),
            eta: Eta::default(),
            player_run: None,
            player_epoch: 0,
            help_scroll: 0,
            term_height: crate::tui::ui::MIN_HEIGHT,
            hits: RefCell::new(Hits::default()),
            run_filter: String::new(),
            filter_edit: false,
            run_sort: RunSort::default(),
            sort_desc: false,
            theme: Theme::default(),
            smoothing: 0.0,
            message_seen: (None, 0),
            resume_offer: None,
            story: None,
        };
        app.refresh_runs();
        // bAbI is trained from the command line: the workbench shows its stories and curves.
        let babi_run = open
            .as_deref()
            .is_some_and(|r| crate::session::babi::is_babi_run(&app.dir, r));
        if babi_run || (open.is_none() && matches!(cfg.task, crate::train::TaskConfig::Babi(_))) {
            match open {
                Some(run) => app.open_story(&run),
                None => match StoryView::untrained(&cfg) {
                    Ok(v) => {
                        app.story = Some(v);
                        app.tab = Tab::Story;
                    }
                    Err(e) => app.message = Some(format!("cannot build {}: {e}", cfg.name)),
                },
            }
            return app;
        }
        match open {
            Some(run) => {
                app.open_run(&run);
                app.worker = Some(Worker::spawn(Source::Resume { dir, run }, threads));
            }
            None => {
                app.resume_offer = app.last_unfinished_run();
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
        let latest = self
            .worker
            .as_ref()
            .and_then(|w| std::iter::from_fn(|| w.rx.try_recv().ok()).last());
        if let Some(s) = latest {
            self.accept(s);
        }
    }

    /// A snapshot from the trainer. The live episode on screen is kept until it has played
    /// to its end (see [`App::on_tick`]); only the first one starts at once.
    pub fn accept(&mut self, s: Snapshot) {
        if self.live.is_none() {
            self.live = s.episode.clone();
            self.anim_frame = 0;
            self.end_hold = 0;
        }
        if let Some(m) = &s.message {
            self.message = Some(m.clone());
        }
        if s.state == WorkerState::Running {
            self.eta.update(s.elapsed_s, progress(&s));
        }
        self.snapshot_at = Instant::now();
        self.now = self.snapshot_at;
        self.snapshot = Some(s);
        let untouched = self
            .player
            .as_ref()
            .is_none_or(|p| p.frame == 0 && !p.playing && p.overrides.is_empty());
        if self.tab == Tab::Episode && untouched {
            self.follow_training();
        }
    }

    /// Training seconds at the frame being drawn: the snapshot's, plus the time since it
    /// arrived while training runs.
    pub fn elapsed_s(&self) -> f64 {
        self.snapshot.as_ref().map_or(0.0, |s| {
            let since = if s.state == WorkerState::Running {
                self.now.saturating_duration_since(self.snapshot_at)
            } else {
                Duration::ZERO
            };
            s.elapsed_s + since.as_secs_f64()
        })
    }

    /// Remaining seconds and whether that is still a guess, at the frame being drawn.
    pub fn remaining_s(&self) -> Option<(f64, bool)> {
        let s = self.snapshot.as_ref()?;
        let (rem, guess) = self.eta.remaining(progress(s))?;
        let since = self.elapsed_s() - s.elapsed_s;
        Some(((rem - since).max(0.0), guess))
    }

    /// One animation tick (every ~100 ms). The live episode advances every `4 / speed` ticks
    /// (several frames a tick above x4); its last frame is held for [`END_HOLD`] ticks, then
    /// the newest episode the trainer sent starts from its first frame.
    pub fn on_tick(&mut self) {
        self.tick += 1;
        if self.message != self.message_seen.0 {
            self.message_seen = (self.message.clone(), self.tick);
        } else if self.tick - self.message_seen.1 >= MESSAGE_TICKS {
            self.message = None;
            self.message_seen.0 = None;
        }
        let frames = self
            .live
            .as_ref()
            .and_then(|r| r.episodes.first())
            .map_or(0, |e| e.frames.len());
        if frames > 0
            && self
                .tick
                .is_multiple_of((4 / self.anim_speed.min(4)).max(1) as u64)
        {
            if self.anim_frame + 1 >= frames {
                self.end_hold += 1;
                if self.end_hold >= END_HOLD {
                    if let Some(e) = self.snapshot.as_ref().and_then(|s| s.episode.clone()) {
                        self.live = Some(e);
                    }
                    self.anim_frame = 0;
                    self.end_hold = 0;
                }
            } else {
                self.anim_frame =
                    (self.anim_frame + self.anim_speed.saturating_sub(3).max(1)).min(frames - 1);
            }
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
                    babi: BabiSummary::read(&listing.path),
                    listing,
                    best,
                    metrics,
                }
            })
            .collect();
        self.run_sel = self.run_sel.min(self.runs.len().saturating_sub(1));
        self.sort_runs();
    }

    /// The newest saved run that stopped, paused or was interrupted before its last epoch.
    fn last_unfinished_run(&self) -> Option<String> {
        self.runs
            .iter()
            .filter_map(|r| Some((r, r.listing.summary.as_ref().ok()?)))
            .filter(|(_, s)| {
                s.damage.is_none()
                    && matches!(s.state_label(), "stopped" | "paused" | "interrupted")
            })
            .max_by_key(|(_, s)| {
                s.status
                    .as_ref()
                    .map_or(s.modified_unix, |x| x.updated_unix)
            })
            .map(|(r, _)| r.listing.id.clone())
    }

    fn open_run(&mut self, run: &str) {
        if crate::session::babi::is_babi_run(&self.dir, run) {
            return self.open_story(run);
        }
        match Session::open(&self.dir, run, 1) {
            Ok(s) => {
                let src = format!("{} @ epoch {}", s.run.id(), s.trainer.epoch);
                self.player_run = Some(s.run.id().to_string());
                self.player_epoch = s.trainer.epoch;
                self.player = Some(Player::new(s.trainer, src, 0));
                self.tab = Tab::Episode;
                self.message = Some(format!("opened {run}"));
            }
            Err(e) => self.message = Some(format!("cannot open {run}: {e}")),
        }
    }

    /// Open a saved bAbI run in the Story view. A new run waiting to start is dropped, so the
    /// Train view shows the bAbI run's curves; a training in progress is kept (and shown).
    fn open_story(&mut self, run: &str) {
        match StoryView::open(&self.dir, run) {
            Ok(v) => {
                if matches!(
                    self.worker_state(),
                    None | Some(WorkerState::Ready) | Some(WorkerState::Failed(_))
                ) && let Some(w) = self.worker.take()
                {
                    w.shutdown();
                    self.snapshot = None;
                    self.live = None;
                    self.player = None;
                }
                self.message = Some(format!(
                    "opened {run}: ←/→ question, ↑/↓ sentence, space hides it"
                ));
                self.story = Some(v);
                self.tab = Tab::Story;
            }
            Err(e) => self.message = Some(format!("cannot open {run}: {e}")),
        }
    }

    /// The tabs on show: the Story view's once a bAbI run is open.
    pub fn tabs(&self) -> Vec<Tab> {
        let mut t = Tab::ALL.to_vec();
        if self.story.is_some() {
            t.push(Tab::Story);
        }
        t
    }

    /// Switch views: the Runs view re-reads the runs folder, the Episode view catches up with
    /// the run being trained, the Analysis view opens the first saved analysis if none is.
    pub fn set_tab(&mut self, t: Tab) {
        match t {
            Tab::Runs => self.refresh_runs(),
            Tab::Episode => self.follow_training(),
            Tab::Analysis => return self.show_analysis(),
            Tab::Story if self.story.is_none() => {
                self.message = Some("no bAbI run open: open one from the Runs view (3)".into());
                return;
            }
            Tab::Train | Tab::Story => {}
        }
        self.tab = t;
    }

    /// The Episode view follows the run being trained: once an epoch newer than its policy has
    /// been checkpointed, that checkpoint replaces the policy (same episode seed). A policy
    /// opened from another saved run is left alone.
    fn follow_training(&mut self) {
        let Some(s) = &self.snapshot else { return };
        let Some(id) = s.run_id.clone() else { return };
        let behind = self.player.is_none() || s.epoch > self.player_epoch;
        if !behind || self.player_run.as_ref().is_some_and(|r| *r != id) {
            return;
        }
        // No checkpoint yet (the first epoch is still running): keep what is shown.
        if let Ok(sess) = Session::open(&self.dir, &id, 1) {
            let seed = self.player.as_ref().map_or(0, |p| p.seed);
            let epoch = sess.trainer.epoch;
            let src = format!("{id} @ epoch {epoch}");
            self.player = Some(Player::new(sess.trainer, src, seed));
            self.player_run = Some(id);
            self.player_epoch = epoch;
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
            let max = crate::tui::ui::help_max_scroll(self.term_height);
            match k.code {
                KeyCode::Down | KeyCode::Char('j') => {
                    self.help_scroll = (self.help_scroll + 1).min(max)
                }
                KeyCode::Up | KeyCode::Char('k') => {
                    self.help_scroll = self.help_scroll.saturating_sub(1)
                }
                KeyCode::PageDown => self.help_scroll = (self.help_scroll + 10).min(max),
                KeyCode::PageUp => self.help_scroll = self.help_scroll.saturating_sub(10),
                _ => self.help = false,
            }
            return;
        }
        if self.filter_edit {
            return self.filter_key(k);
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
            KeyCode::Char('?') => {
                self.help = true;
                self.help_scroll = 0;
            }
            KeyCode::Char('1') => self.set_tab(Tab::Train),
            KeyCode::Char('2') => self.set_tab(Tab::Episode),
            KeyCode::Char('3') => self.set_tab(Tab::Runs),
            KeyCode::Char('4') => self.set_tab(Tab::Analysis),
            KeyCode::Char('5') => self.set_tab(Tab::Story),
            KeyCode::Char('T') => {
                self.theme = self.theme.next();
                self.message = Some(format!("colours for a {} terminal", self.theme.name()));
            }
            KeyCode::Tab => {
                let tabs = self.tabs();
                let i = tabs.iter().position(|&t| t == self.tab).unwrap_or(0);
                self.set_tab(tabs[(i + 1) % tabs.len()]);
            }
            _ => match self.tab {
                Tab::Train => self.train_key(k),
                Tab::Episode => self.episode_key(k),
                Tab::Runs => self.runs_key(k),
                Tab::Analysis => self.analysis_key(k),
                Tab::Story => self.story_key(k),
            },
        }
    }

    fn train_key(&mut self, k: KeyEvent) {
        if k.code == KeyCode::Char('e') {
            let i = SMOOTHING
                .iter()
                .position(|&w| w == self.smoothing)
                .unwrap_or(0);
            self.smoothing = SMOOTHING[(i + 1) % SMOOTHING.len()];
            self.message = Some(format!("chart smoothing {:.2} (e cycles)", self.smoothing));
            return;
        }
        if k.code == KeyCode::Char('r')
            && matches!(self.worker_state(), Some(WorkerState::Ready))
            && let Some(id) = self.resume_offer.clone()
        {
            return self.resume(&id);
        }
        let Some(w) = &self.worker else {
            if let Some(v) = &self.story
                && matches!(k.code, KeyCode::Char('t') | KeyCode::Char(' '))
            {
                self.message = Some(format!(
                    "bAbI trains from the command line: commnet train --preset {} --babi-dir DIR",
                    v.preset_hint()
                ));
            }
            return;
        };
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
            KeyCode::Char('[') => {
                p.cycle_pick(-1);
                self.message = Some(format!("Enter forces {}", p.action_name(p.pick)));
            }
            KeyCode::Char(']') => {
                p.cycle_pick(1);
                self.message = Some(format!("Enter forces {}", p.action_name(p.pick)));
            }
            KeyCode::Enter | KeyCode::Char('g') | KeyCode::Char('b') => {
                let action = match k.code {
                    KeyCode::Char('g')
                        if p.scene.action_names.first().is_some_and(|n| n == "gas") =>
                    {
                        0
                    }
                    KeyCode::Char('b')
                        if p.scene.action_names.get(1).is_some_and(|n| n == "brake") =>
                    {
                        1
                    }
                    KeyCode::Enter => p.pick,
                    _ => {
                        self.message = Some("g / b are gas / brake on traffic: pick an action with [ / ], then Enter".into());
                        return;
                    }
                };
                let name = p.action_name(action);
                self.message = Some(if p.take_wheel(action) {
                    format!(
                        "took the wheel: {name} forced at step {}; re-simulated with seed {}",
                        p.frame, p.seed
                    )
                } else {
                    "cannot steer here (pick an alive agent before the last step)".into()
                });
            }
            KeyCode::Char('r') if !p.cycle_round() => {
                self.message = Some("one round of attention here (or none)".into());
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
            KeyCode::Down | KeyCode::Char('j') => self.move_run_sel(1),
            KeyCode::Up | KeyCode::Char('k') => self.move_run_sel(-1),
            KeyCode::Char('/') => {
                self.filter_edit = true;
                self.message = Some(format!(
                    "filter: {}_  (type a run, task or model; Enter keeps it, Esc clears it)",
                    self.run_filter
                ));
            }
            KeyCode::Char('o') => self.sort_key(false),
            KeyCode::Char('O') => self.sort_key(true),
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
                    let id = r.listing.id.clone();
                    if r.babi.is_some() {
                        self.message = Some(format!(
                            "bAbI trains from the command line: commnet train --resume {id}"
                        ));
                    } else {
                        self.resume(&id);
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

    /// Resume training saved run `id` in the Train view (unless a training is running).
    pub fn resume(&mut self, id: &str) {
        if matches!(self.worker_state(), Some(WorkerState::Running)) {
            self.message = Some("a training is running: pause or finish it first".into());
            return;
        }
        if let Some(w) = self.worker.take() {
            w.shutdown();
        }
        self.snapshot = None;
        self.live = None;
        self.eta = Eta::default();
        self.resume_offer = None;
        let w = Worker::spawn(
            Source::Resume {
                dir: self.dir.clone(),
                run: id.to_string(),
            },
            self.threads,
        );
        w.send(Control::Resume);
        self.worker = Some(w);
        self.tab = Tab::Train;
        self.message = Some(format!("resuming {id}"));
    }

    /// Load a run's saved analysis into the Analysis view (an unreadable one shows its error).
    pub fn open_analysis(&mut self, id: &str, path: &std::path::Path) {
        if !crate::analysis::analysis_path(path).is_file() {
            self.message = Some(format!("no analysis yet: run `commnet analyze {id}`"));
            let mut v = AnalysisView::from_file(id, Err(no_analysis(id)));
            v.missing = true;
            self.analysis = Some(v);
            self.tab = Tab::Analysis;
            return;
        }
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
            KeyCode::Char('m') => v.next_map(),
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
