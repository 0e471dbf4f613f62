//! The headless commands: train, eval, runs, presets, play, analyze.

use super::{AnalyzeArgs, EvalArgs, PlayArgs, TrainArgs, TuiArgs, out, threads};
use anyhow::{Context, Result, bail};
use commnet::runs::list_runs;
use commnet::session::{Session, TrainOutcome};
use commnet::train::{TaskConfig, presets};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Raise `stop` on Ctrl-C: training finishes the current update, saves a checkpoint of that
/// exact point (all metrics are already on disk) and exits cleanly. A second Ctrl-C exits at once.
///
/// SIGTERM and SIGHUP (`kill PID`, a closed terminal) stop training the same way.
pub(super) fn install_ctrlc() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let _ = ctrlc::set_handler(move || {
        if s.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\nstopping after the current update (Ctrl-C again to quit now)...");
    });
    stop
}

pub fn train(dir: &Path, a: &TrainArgs) -> Result<()> {
    let t = threads(a.threads)?;
    let mut session = if let Some(run) = &a.resume {
        if !a.sets.is_empty() || a.seed.is_some() {
            bail!(
                "--resume continues a run with its saved configuration: --set and --seed cannot change it"
            );
        }
        if commnet::session::babi::is_babi_run(dir, run) {
            return super::babi::train(dir, a, None);
        }
        if a.restart {
            let s = Session::restart(dir, run, t)
                .with_context(|| format!("cannot restart run `{run}`"))?;
            outln!(
                "restarting {} at epoch 0 (its checkpoints and metrics are discarded)",
                s.run.path().display()
            );
            s
        } else {
            let s = Session::resume(dir, run, t)
                .with_context(|| format!("cannot resume run `{run}`"))?;
            outln!(
                "resuming {} at epoch {} (update {})",
                s.run.path().display(),
                s.trainer.epoch,
                s.trainer.update
            );
            s
        }
    } else {
        let name = a.preset.as_deref().unwrap_or(presets::DEFAULT_PRESET);
        let mut cfg = presets::load(name)?;
        if let Some(seed) = a.seed {
            cfg.seed = seed;
        }
        let cfg = cfg.with_overrides(&a.sets)?;
        if matches!(cfg.task, TaskConfig::Babi(_)) {
            return super::babi::train(dir, a, Some(cfg));
        }
        let s = Session::create(dir, cfg, t).context("cannot create the run")?;
        outln!(
            "run {} ({}), seed {}, {} threads",
            s.run.path().display(),
            s.trainer
                .cfg
                .paper_cell
                .as_deref()
                .unwrap_or("no paper cell"),
            s.trainer.cfg.seed,
            t
        );
        s
    };
    let stop = install_ctrlc();
    let epochs = session.trainer.cfg.train.epochs;
    let upe = session.trainer.cfg.train.updates_per_epoch;
    let quiet = a.quiet;
    let started = Instant::now();
    // The status line's clock and ETA cover this session's share of the run.
    let status = std::cell::RefCell::new(super::status::StatusLine::stderr(quiet));
    let first = session.trainer.epoch as f64;
    let stop_on_closed_pipe = stop.clone();
    let names = session.trainer.outcome_names();
    let outcome = session.train(
        &stop,
        |m, _| {
            // A closed pipe (`| head`) stops training as Ctrl-C does: checkpoint saved, quietly.
            status.borrow_mut().clear();
            let shown = out::try_line(format_args!("{}", epoch_line(m, epochs, names)));
            if !shown {
                stop_on_closed_pipe.store(true, Ordering::SeqCst);
            }
        },
        |tr, i, _| {
            let done = (tr.epoch as f64 + i as f64 / upe.max(1) as f64 - first)
                / (epochs as f64 - first).max(1.0);
            status.borrow_mut().show(&format!(
                "  epoch {}/{epochs}  update {i}/{upe}  elapsed {}  remaining {}",
                tr.epoch + 1,
                super::status::hms(started.elapsed().as_secs_f64()),
                super::status::eta(started, done),
            ));
        },
    )?;
    status.borrow_mut().clear();
    match outcome {
        TrainOutcome::Finished => outln!(
            "finished {} epochs in {:.1}s; run saved in {}",
            epochs,
            started.elapsed().as_secs_f64(),
            session.run.path().display()
        ),
        TrainOutcome::Stopped => outln!(
            "stopped in epoch {} after update {} (checkpoint saved); resume with: commnet train --resume {}",
            session.trainer.epoch + 1,
            session.trainer.update,
            session.run.id()
        ),
    }
    Ok(())
}

/// The line `commnet train` prints after each epoch. Where the paper's text scores a task by
/// another formula than the code (levers: distinct / m against the code's (distinct - 1) /
/// (m - 1)), that value follows, named as the formula it is.
pub fn epoch_line(m: &commnet::train::EpochMetrics, epochs: usize, names: &[&str]) -> String {
    format!(
        "epoch {:>4}/{epochs}  score {:.3}{}  success {:.3}{}  reward {:>8.3}  base.loss {:.4}{}  {:.0} ep/s  {:.0} agent-steps/s  {:.1}s",
        m.epoch,
        m.score,
        if (m.paper_score - m.score).abs() > 1e-12 {
            format!(" (by the paper's formula {:.3})", m.paper_score)
        } else {
            String::new()
        },
        m.success,
        outcome_fields(&m.outcomes, names),
        m.reward,
        m.baseline_loss,
        m.curriculum_value
            .map(|v| format!("  curric {v:.3}"))
            .unwrap_or_default(),
        m.episodes_per_s,
        m.agent_steps_per_s,
        m.wall_s
    )
}

pub fn eval(dir: &Path, a: &EvalArgs) -> Result<()> {
    if commnet::session::babi::is_babi_run(dir, &a.run) {
        return super::babi::eval(dir, a);
    }
    if let Some(n) = a.episodes {
        commnet::session::check_episodes("--episodes", n)?;
    }
    let s = Session::open(dir, &a.run, threads(a.threads)?)
        .with_context(|| format!("cannot open run `{}`", a.run))?;
    let n = a.episodes.unwrap_or(s.trainer.cfg.train.eval_episodes);
    let start = Instant::now();
    let r = s
        .evaluate(n, a.seed, a.greedy)
        .context("cannot record the evaluation")?;
    outln!(
        "run {} at epoch {}: {} fresh episodes (eval seed {}), actions {}, {:.1}s",
        s.run.id(),
        s.trainer.epoch,
        r.episodes,
        a.seed,
        if a.greedy {
            "greedy (most probable)"
        } else {
            "sampled (as the code)"
        },
        start.elapsed().as_secs_f64()
    );
    // The two lever metrics differ (original-code §7.20); for traffic both are the success rate.
    if matches!(s.trainer.cfg.task, TaskConfig::Levers(_)) {
        outln!(
            "  score        {:.4}   ((distinct-1)/(m-1), the code's Table 1 metric)",
            r.score
        );
        outln!(
            "  paper score  {:.4}   (distinct/m, the paper text's metric)",
            r.paper_score
        );
    }
    outln!("  success      {:.4}", r.success);
    outln!(
        "  failure      {:.4}   95% CI [{:.4}, {:.4}]",
        r.failure,
        r.failure_ci95.0,
        r.failure_ci95.1
    );
    for name in s.trainer.outcome_names() {
        if let Some(v) = r.outcomes.get(*name) {
            outln!("  {name:<12} {v:.4}");
        }
    }
    outln!("  reward       {:.4}", r.reward);
    if let Some(v) = r.curriculum_value {
        outln!("  curriculum   {v:.3}");
    }
    Ok(())
}

/// The task's own outcomes for an epoch line, in the task's order (`  win 0.120  draw ...`).
fn outcome_fields(values: &std::collections::BTreeMap<String, f64>, names: &[&str]) -> String {
    names
        .iter()
        .filter_map(|n| values.get(*n).map(|v| format!("  {n} {v:.3}")))
        .collect()
}

pub fn runs(dir: &Path) -> Result<()> {
    let runs = list_runs(dir);
    if runs.is_empty() {
        outln!("no saved runs in {}", dir.display());
        return Ok(());
    }
    outln!(
        "{:<40} {:<8} {:<14} {:<6} {:<9} {:>7} {:>8} {:>8}",
        "run",
        "task",
        "model",
        "module",
        "status",
        "epochs",
        "score",
        "failure"
    );
    for r in runs {
        match r.summary {
            Ok(s) => {
                let c = &s.config;
                let task = c
                    .pointer("/task/name")
                    .and_then(|v| v.as_str())
                    .unwrap_or("?");
                let kind = c
                    .pointer("/model/kind")
                    .and_then(|v| v.as_str())
                    .unwrap_or("?");
                let module = c
                    .pointer("/model/module")
                    .and_then(|v| v.as_str())
                    .unwrap_or("?");
                let status = s.state_label();
                let get = |k: &str| {
                    s.last_metric
                        .as_ref()
                        .and_then(|m| m.get(k))
                        .and_then(|v| v.as_f64())
                        .map(|v| format!("{v:.3}"))
                        .unwrap_or_else(|| "-".into())
                };
                outln!(
                    "{:<40} {:<8} {:<14} {:<6} {:<9} {:>7} {:>8} {:>8}",
                    r.id,
                    task,
                    kind,
                    module,
                    status,
                    s.epochs,
                    get("score"),
                    get("failure")
                );
                if let Some(d) = &s.damage {
                    outln!("  damaged: {d}");
                }
            }
            Err(e) => outln!("{:<40} ERROR: {e}", r.id),
        }
    }
    Ok(())
}

pub fn list_presets() -> Result<()> {
    for name in presets::names() {
        let c = presets::load(name)?;
        outln!("{:<34} {}", name, c.paper_cell.unwrap_or_default());
    }
    Ok(())
}

pub fn play(dir: &Path, a: &PlayArgs) -> Result<()> {
    use commnet::analysis::record::{EpisodeFile, FORMAT_VERSION, record_episodes};
    commnet::session::check_episodes("--episodes", a.episodes)?;
    if let Some(path) = &a.out {
        commnet::runs::check_output_path(path, a.force).map_err(|e| match e {
            commnet::runs::RunError::AlreadyExists { .. } => {
                anyhow::anyhow!("{e}; --force replaces it")
            }
            e => e.into(),
        })?;
    }
    let s =
        Session::open(dir, &a.run, 1).with_context(|| format!("cannot open run `{}`", a.run))?;
    let recs = record_episodes(&s.trainer, a.episodes, a.seed, 1.0, &[]);
    match &a.out {
        Some(path) => {
            let file = EpisodeFile {
                format_version: FORMAT_VERSION,
                task: serde_json::to_value(&s.trainer.cfg.task)?,
                model: serde_json::to_value(&s.trainer.cfg.model)?,
                run: Some(s.run.id().to_string()),
                scene: recs.scene,
                episodes: recs.episodes,
            };
            let bytes = serde_json::to_vec(&file)?;
            commnet::runs::atomic_write(path, &bytes)
                .with_context(|| format!("cannot write {}", path.display()))?;
            outln!("wrote {} episode(s) to {}", a.episodes, path.display());
        }
        None => {
            use std::fmt::Write as _;
            let mut text = String::new();
            for r in &recs.episodes {
                for f in &r.frames {
                    let _ = writeln!(text, "step {}", f.t);
                    for row in &f.grid {
                        let _ = writeln!(text, "  {row}");
                    }
                }
                let _ = writeln!(
                    text,
                    "episode {}: {}, total reward {:.3}",
                    r.index,
                    if r.success { "success" } else { "failure" },
                    r.total_reward
                );
            }
            out::text(&text);
        }
    }
    Ok(())
}

pub fn tui(dir: &Path, a: &TuiArgs) -> Result<()> {
    use std::io::IsTerminal;
    if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
        bail!(
            "the workbench needs an interactive terminal; for a headless run use `commnet train --preset NAME` (see `commnet --help`)"
        );
    }
    let name = a.preset.as_deref().unwrap_or(presets::DEFAULT_PRESET);
    let mut cfg = presets::load(name)?;
    if let Some(seed) = a.seed {
        cfg.seed = seed;
    }
    let mut cfg = cfg.with_overrides(&a.sets)?;
    if let (Some(d), TaskConfig::Babi(b)) = (&a.babi_dir, &mut cfg.task) {
        b.data.dir = Some(d.clone());
    }
    if let Some(run) = &a.run {
        // Fail early, before the terminal switches screens, if the run cannot be found.
        commnet::runs::RunDir::resolve(dir, run)
            .with_context(|| format!("cannot open run `{run}`"))?;
    }
    let app =
        commnet::tui::app::App::new(dir.to_path_buf(), threads(a.threads)?, cfg, a.run.clone());
    commnet::tui::run(app).context("terminal error")?;
    Ok(())
}

pub fn analyze(dir: &Path, a: &AnalyzeArgs) -> Result<()> {
    use commnet::analysis::{AnalysisFile, AnalyzeOptions, analysis_path, analyze, plots, summary};
    use commnet::runs::RunDir;
    if let Some(n) = a.episodes {
        commnet::session::check_episodes("--episodes", n)?;
    }
    let run =
        RunDir::resolve(dir, &a.run).with_context(|| format!("cannot open run `{}`", a.run))?;
    let path = analysis_path(run.path());
    let file = if a.show {
        AnalysisFile::load(&path).context("cannot read the saved analysis")?
    } else {
        let t = threads(a.threads)?;
        let s = Session::open(dir, &a.run, t)
            .with_context(|| format!("cannot open run `{}`", a.run))?;
        let opts = AnalyzeOptions {
            episodes: a.episodes,
            agents: a.agents,
            clusters: a.clusters,
            hop: a.hop,
            probe_episodes: a.probe_episodes,
            eval_seed: a.seed,
            threads: t,
            ..AnalyzeOptions::default()
        };
        let t0 = Instant::now();
        // No progress comes out of the analysis: the status line's estimate is the time of
        // two episodes, scaled to the episodes it plays.
        let n = match s.trainer.cfg.task {
            TaskConfig::Levers(_) => opts.episodes.unwrap_or(500),
            TaskConfig::Traffic(_) => opts.episodes.unwrap_or(100) + opts.probe_episodes,
            _ => 0,
        };
        let t_ep = Instant::now();
        if n > 0 {
            commnet::analysis::record::record_episodes(&s.trainer, 2, opts.eval_seed, 1.0, &[]);
        }
        let per_episode = t_ep.elapsed().as_secs_f64() / 2.0;
        let ticker = super::status::Ticker::start(
            format!("analysing {}", s.run.id()),
            per_episode * n as f64,
            false,
        );
        let file = analyze(&s.trainer, s.run.id(), &opts);
        drop(ticker);
        let file = file?;
        // The run's own artifact folder, never written through a symbolic link.
        let out_dir = s.run.subdir("analysis")?;
        let saved = file.save(&out_dir)?;
        outln!(
            "analysed in {:.1} s; saved {} (and CSV tables beside it)",
            t0.elapsed().as_secs_f64(),
            saved.display()
        );
        file
    };
    out::text(&summary::summary(&file));
    if let Some(pdir) = &a.plots {
        let written = plots::write_plots(&file, pdir).map_err(anyhow::Error::msg)?;
        for p in written {
            outln!("wrote {}", p.display());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::epoch_line;

    #[test]
    fn the_epoch_line_names_the_papers_formula_as_a_formula() {
        let m: commnet::train::EpochMetrics = serde_json::from_value(serde_json::json!({
            "epoch": 3, "updates": 30, "success": 0.4, "failure": 0.6, "reward": 0.8,
            "baseline_loss": 0.0, "alive": 5.0, "score": 0.813, "paper_score": 0.85,
            "xent": 0.0, "hardness": 1.0, "curriculum_value": null, "episodes_per_s": 10.0,
            "agent_steps_per_s": 50.0, "epoch_s": 1.0, "wall_s": 3.0
        }))
        .unwrap();
        let l = epoch_line(&m, 10, &[]);
        assert!(
            l.contains("score 0.813 (by the paper's formula 0.850)"),
            "{l}"
        );
        assert!(!l.contains("(paper 0.850)"), "{l}");
    }
}
