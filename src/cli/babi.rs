//! `commnet train` and `commnet eval` on a bAbI experiment: the data folder comes from
//! `--babi-dir` or `COMMNET_BABI_DIR`, and the evaluation prints the paper's Table 5 layout.

use super::{EvalArgs, TrainArgs, threads};
use anyhow::{Context, Result, bail};
use commnet::session::TrainOutcome;
use commnet::session::babi::{BabiSession, BabiTestReport};
use commnet::train::ExperimentConfig;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Train a new bAbI run, or resume one (`resume` names it), then print its test table.
pub fn train(dir: &Path, a: &TrainArgs, cfg: Option<ExperimentConfig>) -> Result<()> {
    let t = threads(a.threads)?;
    let babi_dir = a.babi_dir.as_deref();
    let mut s = match (&a.resume, cfg) {
        (Some(run), _) => {
            let s = BabiSession::resume(dir, run, babi_dir, t)
                .with_context(|| format!("cannot resume run `{run}`"))?;
            println!(
                "resuming {} at epoch {} (batch {})",
                s.run.path().display(),
                s.trainer.state.epoch,
                s.trainer.state.batch
            );
            s
        }
        (None, Some(cfg)) => {
            let s = BabiSession::create(dir, cfg, babi_dir, t).context("cannot create the run")?;
            let d = &s.trainer.data;
            println!(
                "run {} ({}), seed {}, {} threads: {} training, {} validation, {} test questions, {} words",
                s.run.path().display(),
                s.trainer
                    .cfg
                    .paper_cell
                    .as_deref()
                    .unwrap_or("no paper cell"),
                s.trainer.cfg.seed,
                t,
                d.train.len(),
                d.valid.len(),
                d.test.len(),
                d.vocab.len()
            );
            s
        }
        (None, None) => bail!("nothing to train"),
    };
    let stop = super::commands::install_ctrlc();
    let epochs = s.trainer.babi.train.epochs;
    let started = Instant::now();
    let outcome = s.train(&stop, |m| {
        println!(
            "epoch {:>3}/{epochs}  train loss {:.4} err {:.4}  valid loss {:.4} err {:.4}  best {:.4} (epoch {})  {:.0} q/s  {:.1}s",
            m.epoch,
            m.train_loss,
            m.train_error,
            m.valid_loss,
            m.valid_error,
            m.best_valid_error,
            m.best_epoch,
            m.questions_per_s,
            m.wall_s
        );
    })?;
    match outcome {
        TrainOutcome::Finished => {
            println!(
                "finished {epochs} epochs in {:.1}s (training wall time {:.1}s); run saved in {}",
                started.elapsed().as_secs_f64(),
                s.trainer.state.wall_s,
                s.run.path().display()
            );
            let r = s.test().context("cannot record the evaluation")?;
            print_table(&[(label(&s), r)]);
        }
        TrainOutcome::Stopped => println!(
            "stopped in epoch {} after batch {} (checkpoint saved); resume with: commnet train --resume {}",
            s.trainer.state.epoch + 1,
            s.trainer.state.batch,
            s.run.id()
        ),
    }
    Ok(())
}

fn label(s: &BabiSession) -> String {
    if s.trainer.babi.model.comm {
        "CommNet".into()
    } else {
        "Independent".into()
    }
}

/// Evaluate one or more bAbI runs on their test sets and print one Table 5 row per model.
pub fn eval(dir: &Path, a: &EvalArgs) -> Result<()> {
    let t = threads(a.threads)?;
    let mut rows: Vec<(String, BabiTestReport)> = Vec::new();
    let start = Instant::now();
    for run in std::iter::once(&a.run).chain(&a.and) {
        let mut s = BabiSession::open(dir, run, a.babi_dir.as_deref(), t)
            .with_context(|| format!("cannot open run `{run}`"))?;
        let r = s.test().context("cannot record the evaluation")?;
        println!(
            "run {}: epoch {}, best validation at epoch {}, test error {:.2} %",
            s.run.id(),
            r.epoch,
            r.best_epoch,
            100.0 * r.test_error
        );
        let l = label(&s);
        // Runs of one model on different tasks join into one row.
        match rows.iter_mut().find(|(n, _)| *n == l) {
            Some((_, acc)) => {
                acc.task_error.extend(r.task_error.clone());
                acc.train_files.extend(r.train_files.clone());
            }
            None => rows.push((l, r)),
        }
    }
    print_table(&rows);
    println!("({:.1}s)", start.elapsed().as_secs_f64());
    Ok(())
}

/// The paper's Table 5 layout: error (%) on each of the 20 tasks, the mean, the failed tasks.
fn print_table(rows: &[(String, BabiTestReport)]) {
    let mut head = format!("{:<12}", "");
    for t in 1..=20 {
        head.push_str(&format!("{t:>6}"));
    }
    head.push_str("  Mean error (%)  Failed tasks (err. > 5%)");
    println!("{head}");
    for (name, r) in rows {
        let mut line = format!("{name:<12}");
        for t in 1..=20 {
            match r.task_error.get(&t) {
                Some(e) => line.push_str(&format!("{:>6.1}", 100.0 * e)),
                None => line.push_str(&format!("{:>6}", "-")),
            }
        }
        let (mean, failed) = summary(&r.task_error);
        let n = r.task_error.len();
        line.push_str(&format!(
            "  {:>14.1}  {:>24}",
            100.0 * mean,
            if n == 20 {
                failed.to_string()
            } else {
                format!("{failed} (of {n} tasks)")
            }
        ));
        println!("{line}");
        for (t, p) in &r.train_files {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("?");
            let folder = p
                .parent()
                .and_then(|d| d.file_name())
                .and_then(|n| n.to_str())
                .unwrap_or("?");
            if folder != "en-10k" {
                println!("  task {t} trained on {folder}/{name}");
            }
        }
    }
}

/// Mean error and number of failed tasks (error > 5 %).
fn summary(errors: &BTreeMap<usize, f64>) -> (f64, usize) {
    let n = errors.len().max(1) as f64;
    let mean = errors.values().sum::<f64>() / n;
    (mean, errors.values().filter(|&&e| e > 0.05).count())
}
