//! The training thread. It owns the [`Session`]; the UI only ever sees owned [`Snapshot`]s sent
//! over a channel (latest wins), and talks back through [`Control`] messages plus a shared stop
//! flag that interrupts training between two updates. Training never waits for the UI.

use crate::analysis::record::{Recording, record_episodes};
use crate::session::{Session, TrainOutcome};
use crate::train::rollout::ShardStats;
use crate::train::{EpochMetrics, ExperimentConfig, Trainer};
use std::cell::{Cell, RefCell};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the UI asks of the trainer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    Start,
    Pause,
    Resume,
    SaveNow,
    Quit,
}

#[derive(Clone, Debug, PartialEq)]
pub enum WorkerState {
    /// Model built, waiting for Start (no run folder yet).
    Ready,
    Running,
    Paused,
    Finished,
    Failed(String),
    Stopped,
}

/// Everything the train view draws, owned.
#[derive(Clone, Debug)]
pub struct Snapshot {
    pub run_id: Option<String>,
    pub title: String,
    /// The task's label (`levers`, `traffic`, ...) and whether training is supervised (no
    /// reward, no baseline: those charts are not drawn).
    pub task: &'static str,
    pub supervised: bool,
    /// The names of the task's own outcomes, in the task's order (combat: win, draw, loss,
    /// enemy_health), so the charts draw them whatever the task.
    pub outcome_names: &'static [&'static str],
    pub paper_cell: String,
    pub epoch: usize,
    pub epochs: usize,
    pub update_in_epoch: usize,
    pub updates_per_epoch: usize,
    pub updates: u64,
    pub metrics: Vec<EpochMetrics>,
    /// The epoch in progress, one point per update (at epoch `epoch + u / updates_per_epoch`),
    /// so the charts move before the first epoch ends.
    pub partial: Vec<UpdatePoint>,
    pub episodes_per_s: f64,
    pub agent_steps_per_s: f64,
    pub elapsed_s: f64,
    pub state: WorkerState,
    pub message: Option<String>,
    /// The live episode (one), with the geometry to draw it.
    pub episode: Option<Arc<Recording>>,
}

/// One update's statistics, on the charts' epoch axis (`x` is fractional within an epoch).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UpdatePoint {
    pub x: f64,
    pub score: f64,
    pub failure: f64,
    pub reward: f64,
    pub baseline_loss: f64,
    pub xent: f64,
    /// The task's own outcomes over the update's episodes, by name (as an epoch's
    /// [`EpochMetrics::outcomes`]); empty for a task without any.
    pub outcomes: std::collections::BTreeMap<String, f64>,
}

impl UpdatePoint {
    /// The same quantities an epoch's metrics report, over one update's episodes.
    pub fn of(tr: &Trainer, s: &ShardStats) -> Self {
        let eps = s.episodes.max(1) as f64;
        let upe = tr.cfg.train.updates_per_epoch.max(1) as f64;
        let j = tr.slots() as f64;
        UpdatePoint {
            x: tr.epoch as f64 + tr.progress.updates as f64 / upe,
            score: s.score / eps,
            failure: 1.0 - s.successes as f64 / eps,
            reward: s.reward / eps,
            baseline_loss: if s.return_count > 0 {
                s.baseline_sq / s.return_count as f64
            } else {
                0.0
            },
            xent: s.xent / (eps * j),
            outcomes: s.outcome_means(tr.outcome_names()),
        }
    }
}

/// Where the worker's run comes from.
pub enum Source {
    /// A new run of this experiment, created under `dir` when training starts.
    New {
        dir: PathBuf,
        cfg: Box<ExperimentConfig>,
    },
    /// A saved run to resume.
    Resume { dir: PathBuf, run: String },
}

pub struct Worker {
    pub tx: Sender<Control>,
    pub rx: Receiver<Snapshot>,
    pub stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl Worker {
    pub fn spawn(source: Source, threads: usize) -> Worker {
        let (ctx, crx) = channel();
        let (stx, srx) = channel();
        let stop = Arc::new(AtomicBool::new(false));
        let st = stop.clone();
        let handle = std::thread::Builder::new()
            .name("trainer".into())
            .spawn(move || worker_main(source, threads, crx, stx, st))
            .ok();
        Worker {
            tx: ctx,
            rx: srx,
            stop,
            handle,
        }
    }

    /// Send a control; interrupts the current update loop when it must.
    pub fn send(&self, c: Control) {
        if matches!(c, Control::Pause | Control::SaveNow | Control::Quit) {
            self.stop.store(true, Ordering::SeqCst);
        }
        let _ = self.tx.send(c);
    }

    /// Ask the worker to save and stop, and wait for it (quitting).
    pub fn shutdown(mut self) {
        self.send(Control::Quit);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn snapshot(
    tr: &Trainer,
    run_id: Option<&str>,
    metrics: &[EpochMetrics],
    state: WorkerState,
    episode: Option<Arc<Recording>>,
    rate: (f64, f64),
    message: Option<String>,
) -> Snapshot {
    Snapshot {
        run_id: run_id.map(str::to_string),
        title: tr.cfg.name.clone(),
        task: tr.cfg.task.label(),
        supervised: tr.cfg.train.method == crate::train::config::Method::Supervised,
        outcome_names: tr.outcome_names(),
        paper_cell: tr.cfg.paper_cell.clone().unwrap_or_default(),
        epoch: tr.epoch,
        epochs: tr.cfg.train.epochs,
        update_in_epoch: tr.progress.updates,
        updates_per_epoch: tr.cfg.train.updates_per_epoch,
        updates: tr.update,
        metrics: metrics.to_vec(),
        partial: Vec::new(),
        episodes_per_s: rate.0,
        agent_steps_per_s: rate.1,
        elapsed_s: tr.wall_s,
        state,
        message,
        episode,
    }
}

fn live_episode(tr: &Trainer, n: u64) -> Option<Arc<Recording>> {
    let h = tr.hardness(tr.epoch + 1);
    Some(Arc::new(record_episodes(tr, 1, 1_000_000 + n, h, &[])))
}

fn worker_main(
    source: Source,
    threads: usize,
    crx: Receiver<Control>,
    stx: Sender<Snapshot>,
    stop: Arc<AtomicBool>,
) {
    // Build the session (or, for a new run, a model to show until Start).
    let mut session: Option<Session> = None;
    let mut pending: Option<(PathBuf, Box<ExperimentConfig>)> = None;
    let preview: Trainer = match source {
        Source::Resume { dir, run } => match Session::resume(&dir, &run, threads) {
            Ok(s) => {
                let cfg = s.trainer.cfg.clone();
                session = Some(s);
                match Trainer::new(cfg, 1) {
                    Ok(t) => t,
                    Err(e) => return fail(&stx, e.to_string()),
                }
            }
            Err(e) => return fail(&stx, format!("cannot resume {run}: {e}")),
        },
        Source::New { dir, cfg } => match Trainer::new((*cfg).clone(), 1) {
            Ok(t) => {
                pending = Some((dir, cfg));
                t
            }
            Err(e) => return fail(&stx, e.to_string()),
        },
    };
    let mut metrics: Vec<EpochMetrics> = session
        .as_ref()
        .and_then(|s| s.run.read_metrics().ok())
        .unwrap_or_default();
    let mut n_ep = 0u64;
    let shown = session.as_ref().map_or(&preview, |s| &s.trainer);
    // A saved run that has trained all its epochs opens as finished, not paused.
    let finished = session
        .as_ref()
        .is_some_and(|s| s.trainer.epoch >= s.trainer.cfg.train.epochs);
    let _ = stx.send(snapshot(
        shown,
        session.as_ref().map(|s| s.run.id()),
        &metrics,
        match (&session, finished) {
            (None, _) => WorkerState::Ready,
            (Some(_), true) => WorkerState::Finished,
            (Some(_), false) => WorkerState::Paused,
        },
        live_episode(shown, 0),
        (0.0, 0.0),
        finished.then(|| format!("finished: all {} epochs trained", shown.cfg.train.epochs)),
    ));
    // Wait for Start / Resume.
    loop {
        match crx.recv() {
            Ok(Control::Start) | Ok(Control::Resume) => break,
            Ok(Control::Quit) | Err(_) => return,
            Ok(_) => {}
        }
    }
    if session.is_none()
        && let Some((dir, cfg)) = pending.take()
    {
        match Session::create(&dir, *cfg, threads) {
            Ok(s) => session = Some(s),
            Err(e) => return fail(&stx, format!("cannot create the run: {e}")),
        }
    }
    let Some(mut session) = session else { return };
    let run_id = session.run.id().to_string();
    loop {
        stop.store(false, Ordering::SeqCst);
        let mut last_send = Instant::now();
        let mut window = (Instant::now(), 0usize, 0u64);
        let mut last_episode = Instant::now();
        let live: RefCell<Option<Arc<Recording>>> = RefCell::new(None);
        let rate = Cell::new((0.0, 0.0));
        let shared_metrics = RefCell::new(std::mem::take(&mut metrics));
        let partial: RefCell<Vec<UpdatePoint>> = RefCell::new(Vec::new());
        // The trainer adds to its wall time only at epoch ends and stops: the clock the UI shows
        // is that total plus the time trained since this loop started.
        let (wall0, t0) = (session.trainer.wall_s, Instant::now());
        let running = |tr: &Trainer, live: Option<Arc<Recording>>, rate| {
            let mut s = snapshot(
                tr,
                Some(&run_id),
                &shared_metrics.borrow(),
                WorkerState::Running,
                live,
                rate,
                None,
            );
            s.elapsed_s = wall0 + t0.elapsed().as_secs_f64();
            s.partial = partial.borrow().clone();
            s
        };
        let res = {
            let stx2 = stx.clone();
            session.train(
                &stop,
                |m, tr| {
                    shared_metrics.borrow_mut().push(m.clone());
                    partial.borrow_mut().clear();
                    let _ = stx2.send(running(tr, live.borrow().clone(), rate.get()));
                },
                |tr, _, s| {
                    partial.borrow_mut().push(UpdatePoint::of(tr, s));
                    window.1 += s.episodes;
                    window.2 += s.agent_steps;
                    let dt = window.0.elapsed().as_secs_f64();
                    if dt > 1.0 {
                        rate.set((window.1 as f64 / dt, window.2 as f64 / dt));
                        window = (Instant::now(), 0, 0);
                    }
                    if last_episode.elapsed() > Duration::from_secs(3) || live.borrow().is_none() {
                        n_ep += 1;
                        *live.borrow_mut() = live_episode(tr, n_ep);
                        last_episode = Instant::now();
                    }
                    if last_send.elapsed() > Duration::from_millis(100) {
                        let _ = stx2.send(running(tr, live.borrow().clone(), rate.get()));
                        last_send = Instant::now();
                    }
                },
            )
        };
        metrics = shared_metrics.into_inner();
        let rate = rate.get();
        let shown = &session.trainer;
        match res {
            Ok(TrainOutcome::Finished) => {
                let _ = stx.send(snapshot(
                    shown,
                    Some(&run_id),
                    &metrics,
                    WorkerState::Finished,
                    live_episode(shown, n_ep),
                    rate,
                    Some("training finished".into()),
                ));
                // Stay alive for Quit.
                while let Ok(c) = crx.recv() {
                    if c == Control::Quit {
                        return;
                    }
                }
                return;
            }
            Err(e) => return fail(&stx, e.to_string()),
            Ok(TrainOutcome::Stopped) => {
                // The session saved a checkpoint of this exact point. Now see why we stopped.
                let mut paused = false;
                loop {
                    let c = match crx.recv() {
                        Ok(c) => c,
                        Err(_) => return,
                    };
                    match c {
                        Control::Quit => {
                            let _ = stx.send(snapshot(
                                shown,
                                Some(&run_id),
                                &metrics,
                                WorkerState::Stopped,
                                None,
                                rate,
                                Some("checkpoint saved".into()),
                            ));
                            return;
                        }
                        Control::SaveNow if !paused => {
                            let _ = stx.send(snapshot(
                                shown,
                                Some(&run_id),
                                &metrics,
                                WorkerState::Running,
                                live_episode(shown, n_ep),
                                rate,
                                Some(format!("checkpoint saved at update {}", shown.update)),
                            ));
                            break;
                        }
                        Control::SaveNow => {
                            let _ = stx.send(snapshot(
                                shown,
                                Some(&run_id),
                                &metrics,
                                WorkerState::Paused,
                                None,
                                rate,
                                Some(format!("checkpoint saved at update {}", shown.update)),
                            ));
                        }
                        Control::Pause => {
                            paused = true;
                            let _ = session.set_status(crate::runs::RunState::Paused, None);
                            let _ = stx.send(snapshot(
                                shown,
                                Some(&run_id),
                                &metrics,
                                WorkerState::Paused,
                                live_episode(shown, n_ep),
                                rate,
                                Some("paused (checkpoint saved)".into()),
                            ));
                        }
                        Control::Resume | Control::Start => break,
                    }
                }
            }
        }
    }
}

fn fail(stx: &Sender<Snapshot>, msg: String) {
    let _ = stx.send(Snapshot {
        run_id: None,
        title: String::new(),
        task: "",
        supervised: false,
        outcome_names: &[],
        paper_cell: String::new(),
        epoch: 0,
        epochs: 0,
        update_in_epoch: 0,
        updates_per_epoch: 0,
        updates: 0,
        metrics: Vec::new(),
        partial: Vec::new(),
        episodes_per_s: 0.0,
        agent_steps_per_s: 0.0,
        elapsed_s: 0.0,
        state: WorkerState::Failed(msg),
        message: None,
        episode: None,
    });
}
