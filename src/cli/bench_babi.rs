//! `commnet bench`'s bAbI rows: training questions per second (forward, backward, clipping and
//! Adam, docs/babi.md) of the CommNet presets on the user's bAbI data, and what that makes the
//! paper's 20-task table cost (100 epochs per task, the validation pass after each included).
//!
//! The data is not shipped, so these rows need `--babi-dir` (or `COMMNET_BABI_DIR`); without
//! it the bench says so and goes on.

use anyhow::{Context, Result};
use commnet::train::babi::{BabiTrainer, Split};
use commnet::train::{ExperimentConfig, TaskConfig, presets};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The data folder: `--babi-dir`, else `COMMNET_BABI_DIR`.
pub fn data_dir(arg: Option<&Path>) -> Option<PathBuf> {
    arg.map(Path::to_path_buf)
        .or_else(|| std::env::var_os("COMMNET_BABI_DIR").map(PathBuf::from))
}

/// The preset `babi-task{task}-commnet` reading `dir`.
fn trainer(dir: &Path, task: usize, threads: usize) -> Result<BabiTrainer> {
    let mut cfg: ExperimentConfig = presets::load(&format!("babi-task{task}-commnet"))?;
    let TaskConfig::Babi(babi) = &mut cfg.task else {
        anyhow::bail!("preset babi-task{task}-commnet is not a bAbI experiment");
    };
    babi.data.dir = Some(dir.to_path_buf());
    let babi = babi.clone();
    BabiTrainer::new(cfg, babi, threads).with_context(|| format!("bAbI task {task} in {dir:?}"))
}

/// One task's measured cost.
pub struct TaskSpeed {
    pub questions_per_s: f64,
    /// CPU seconds of the whole process per training question (every thread, spinning included).
    pub cpu_per_question: f64,
    /// Seconds of one epoch: its minibatches at the measured rate plus one validation pass.
    pub epoch_s: f64,
    pub agents_per_question: f64,
}

/// Time `steps` minibatches after 3 warm-up ones, and one validation pass.
pub fn measure(tr: &mut BabiTrainer, steps: usize) -> Result<TaskSpeed> {
    for _ in 0..3 {
        tr.train_batch()?;
    }
    let (t, cpu0) = (Instant::now(), super::bench::cpu_seconds());
    let mut questions = 0;
    for _ in 0..steps {
        questions += tr.train_batch()?.count;
    }
    let wall = t.elapsed().as_secs_f64();
    let cpu = match (cpu0, super::bench::cpu_seconds()) {
        (Some(a), Some(b)) => b - a,
        _ => f64::NAN,
    };
    let v = Instant::now();
    tr.evaluate(Split::Valid, false);
    let valid_s = v.elapsed().as_secs_f64();
    let q = questions.max(1) as f64;
    let step_s = wall / steps.max(1) as f64;
    let d = &tr.data;
    let agents: usize = d
        .train
        .iter()
        .map(|e| e.agents(d.max_sentences).len())
        .sum();
    Ok(TaskSpeed {
        questions_per_s: q / wall,
        cpu_per_question: cpu / q,
        epoch_s: tr.batches_per_epoch() as f64 * step_s + valid_s,
        agents_per_question: agents as f64 / d.train.len().max(1) as f64,
    })
}

/// `--babi-only N`: N minibatches of one task's CommNet preset, for perf and callgrind.
pub fn only(dir: Option<&Path>, task: usize, threads: usize, steps: usize) -> Result<()> {
    let dir = data_dir(dir).context("--babi-only needs --babi-dir or COMMNET_BABI_DIR")?;
    let mut tr = trainer(&dir, task, threads)?;
    let m = measure(&mut tr, steps)?;
    println!(
        "babi-only: task {task}, {threads} thread(s), {steps} minibatches: {:.0} questions/s, {:.1} ms CPU per minibatch of {}, {:.1} agents per question",
        m.questions_per_s,
        m.cpu_per_question * tr.babi.train.batch_size as f64 * 1e3,
        tr.babi.train.batch_size,
        m.agents_per_question
    );
    Ok(())
}

/// The bench's bAbI section: tasks 1 and 2 (short and long stories) on 1 and 2 threads, then
/// the 20-task table's cost from a short measurement of every task.
pub fn rows(dir: Option<&Path>, quick: bool) -> Result<()> {
    println!(
        "== bAbI training (docs/babi.md: batch 32, hidden 100, 3 hops; the CommNet presets, 10K data)"
    );
    let Some(dir) = data_dir(dir) else {
        println!("  skipped: no bAbI data (pass --babi-dir DIR or set COMMNET_BABI_DIR)");
        return Ok(());
    };
    let steps = if quick { 10 } else { 60 };
    for task in [1, 2] {
        for threads in [1usize, 2] {
            let mut tr = trainer(&dir, task, threads)?;
            let m = measure(&mut tr, steps)?;
            println!(
                "  task {task:>2} ({:4.1} agents per question) {threads} thread{}: {:>6.0} questions/s, {:.2} ms CPU per question, {:.1} s per epoch",
                m.agents_per_question,
                if threads == 1 { " " } else { "s" },
                m.questions_per_s,
                m.cpu_per_question * 1e3,
                m.epoch_s
            );
        }
    }
    let steps = if quick { 5 } else { 20 };
    for threads in [1usize, 2] {
        let (mut wall, mut cpu) = (0.0, 0.0);
        for task in 1..=20 {
            let mut tr = trainer(&dir, task, threads)?;
            let m = measure(&mut tr, steps)?;
            let epochs = tr.babi.train.epochs as f64;
            wall += epochs * m.epoch_s;
            let questions = (tr.batches_per_epoch() * tr.babi.train.batch_size) as f64;
            cpu += epochs * questions * m.cpu_per_question;
        }
        println!(
            "  the 20-task CommNet table (100 epochs each), {threads} thread{}: about {:.0} min wall at this minute's speed, {:.0} CPU-minutes of training",
            if threads == 1 { " " } else { "s" },
            wall / 60.0,
            cpu / 60.0
        );
    }
    Ok(())
}
