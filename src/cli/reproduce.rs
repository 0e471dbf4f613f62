//! `commnet reproduce TABLE` and `commnet sweep plan|run`: the paper's tables from run records.
//!
//! `reproduce` trains what the records lack (each cell's missing seeds, unfinished runs resumed),
//! evaluates each final checkpoint once, then writes the table's Markdown from the records
//! alone. `sweep plan` writes the same runs as a plan, one per line, and `sweep run PLAN
//! --index I` runs line I, so that a job array on other machines can share the work; their
//! records, copied into one folder, give the table through `reproduce TABLE --from DIR`.

use super::{out, threads};
use anyhow::{Context, Result, bail};
use commnet::repro::plan::{self, PlanLine};
use commnet::repro::records::RunIndex;
use commnet::repro::runner::{self, Outcome, Progress, Training};
use commnet::repro::{report, tables};
use std::io::{IsTerminal, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// The records folder when `--dir` is not given.
pub const DEFAULT_RECORDS: &str = "docs/results/runs";
/// Where the tables go when `--out` is not given.
pub const DEFAULT_TABLES: &str = "docs/results";

#[derive(clap::Args, Debug)]
pub struct ReproduceArgs {
    /// The table: table1 (levers), table2 (traffic), fig3-vision, table3 (combat), table4 (bAbI).
    pub table: String,
    /// Seeds per cell, 1..=N (default: each cell's own, see docs/reproduce.md).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// Worker threads of each training (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Train only these cells (the table still shows every cell the records hold).
    #[arg(long, num_args = 1.., value_name = "CELL")]
    pub only: Vec<String>,
    /// Build the table from the records in DIR (a sweep's, copied together), training nothing.
    #[arg(long, value_name = "DIR")]
    pub from: Option<PathBuf>,
    /// Build the table from the records as they are, training and evaluating nothing.
    #[arg(long)]
    pub no_train: bool,
    /// Override a config value of every run, as `train --set` (e.g. a short smoke protocol).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Write the table here (default: docs/results/TABLE.md).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// bAbI (table4): the data folder, to train or evaluate its runs (else `COMMNET_BABI_DIR`).
    #[arg(long, value_name = "DIR")]
    pub babi_dir: Option<PathBuf>,
    /// Keep no weights in the table's finished, evaluated records (the table needs only their
    /// evaluations; by default their final weights are kept, without the optimiser's state).
    #[arg(long)]
    pub drop_weights: bool,
}

#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    #[command(subcommand)]
    pub command: SweepCommand,
}

#[derive(clap::Subcommand, Debug)]
pub enum SweepCommand {
    /// Write the runs of a table as a plan, one JSON line per run (preset, seed, overrides).
    Plan(PlanArgs),
    /// Train and evaluate the run on line INDEX (from 0) of a plan, into --dir.
    Run(RunArgs),
}

#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    pub table: String,
    #[arg(long)]
    pub seeds: Option<u64>,
    #[arg(long, num_args = 1.., value_name = "CELL")]
    pub only: Vec<String>,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Write the plan here (default: standard output).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The plan file.
    pub plan: PathBuf,
    /// The line to run, from 0 (blank and `#` lines not counted), e.g. `$SLURM_ARRAY_TASK_ID`.
    #[arg(long)]
    pub index: usize,
    #[arg(long)]
    pub threads: Option<usize>,
    /// bAbI lines: the data folder (else `COMMNET_BABI_DIR`).
    #[arg(long, value_name = "DIR")]
    pub babi_dir: Option<PathBuf>,
    /// Keep no weights in the line's record once it is finished and evaluated.
    #[arg(long)]
    pub drop_weights: bool,
}

/// The bAbI data folder: `--babi-dir`, else `COMMNET_BABI_DIR`.
fn babi_data(flag: Option<&Path>) -> Option<PathBuf> {
    flag.map(Path::to_path_buf)
        .or_else(|| std::env::var_os("COMMNET_BABI_DIR").map(PathBuf::from))
}

/// `12s`, `5m12s`, `1h02m`.
fn duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, (s % 3600) / 60),
    }
}

/// A one-line progress display on a terminal's standard error, rewritten in place at most
/// twice a second; nothing at all when standard error is not a terminal.
struct ProgressLine {
    on: bool,
    last: Option<Instant>,
}

impl ProgressLine {
    fn new() -> Self {
        ProgressLine {
            on: std::io::stderr().is_terminal(),
            last: None,
        }
    }

    fn show(&mut self, prefix: &str, p: &Progress<'_>) {
        if !self.on || self.last.is_some_and(|t| t.elapsed().as_secs_f64() < 0.5) {
            return;
        }
        self.last = Some(Instant::now());
        let left = p
            .eta_s
            .map_or_else(String::new, |s| format!(", {} left", duration(s)));
        eprint!(
            "\r\x1b[K{prefix} {}: epoch {}/{}, update {}/{}{left}",
            p.run, p.epoch, p.epochs, p.update, p.updates_per_epoch
        );
        let _ = std::io::stderr().flush();
    }

    fn clear(&mut self) {
        if self.on && self.last.take().is_some() {
            eprint!("\r\x1b[K");
        }
    }
}

fn outcome_text(o: &Outcome) -> String {
    let what = match o.training {
        Training::AlreadyDone => "already trained",
        Training::Trained => "trained",
        Training::Resumed => "resumed and trained to its end",
        Training::Stopped => "stopped (checkpoint saved; the same command resumes it)",
        Training::Busy => "being trained by another process; left to it",
    };
    let eval = if o.evaluated {
        ", evaluated"
    } else if matches!(o.training, Training::Stopped | Training::Busy) {
        ""
    } else {
        ", evaluation on record"
    };
    format!("{}: {what}{eval}", o.run_id)
}

/// Trains and evaluates the plan's lines in order; false if stopped by Ctrl-C.
fn run_lines(
    records: &Path,
    lines: &[PlanLine],
    threads: usize,
    babi_dir: Option<&Path>,
) -> Result<bool> {
    let stop = super::commands::install_ctrlc();
    let mut bar = ProgressLine::new();
    let cells_total = {
        let mut c: Vec<&str> = lines.iter().map(|l| l.cell.as_str()).collect();
        c.dedup();
        c.len()
    };
    for (i, line) in lines.iter().enumerate() {
        // Cells whose every line is before this one.
        let cells_done = {
            let mut c: Vec<&str> = lines[..i]
                .iter()
                .map(|l| l.cell.as_str())
                .filter(|c| !lines[i..].iter().any(|l| l.cell == *c))
                .collect();
            c.dedup();
            c.len()
        };
        let prefix = format!(
            "[cells {cells_done}/{cells_total}, run {}/{}]",
            i + 1,
            lines.len()
        );
        let o = ensure_line(records, line, threads, babi_dir, &stop, &mut |p| {
            bar.show(&prefix, p)
        })?;
        bar.clear();
        outln!(
            "{prefix} {} seed {}: {}",
            line.cell,
            line.seed,
            outcome_text(&o)
        );
        if o.training == Training::Stopped {
            return Ok(false);
        }
    }
    Ok(true)
}

/// Strips a finished, evaluated record of what the records do not keep (docs/reproduce.md).
fn compact(records: &Path, run_id: &str, weights: bool) -> Result<()> {
    runner::compact(records, run_id, weights)
        .with_context(|| format!("cannot compact the record {run_id}"))?;
    Ok(())
}

fn ensure_line(
    records: &Path,
    line: &PlanLine,
    threads: usize,
    babi_dir: Option<&Path>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<Outcome> {
    let cfg = line.config()?;
    runner::ensure(records, &cfg, threads, babi_dir, stop, progress)
        .with_context(|| format!("cell {} seed {} ({})", line.cell, line.seed, line.preset))
}

pub fn reproduce(records: &Path, a: &ReproduceArgs) -> Result<()> {
    let table = tables::table(&a.table)?;
    let records = a.from.as_deref().unwrap_or(records);
    if a.from.is_none() && !a.no_train {
        let t = threads(a.threads)?;
        let lines = plan::plan(&table, a.seeds, &a.only, &a.sets)?;
        if !run_lines(
            records,
            &lines,
            t,
            babi_data(a.babi_dir.as_deref()).as_deref(),
        )? {
            // Non-zero, so that a script or job runner knows the table was not written.
            bail!("stopped before the table was written; run the same command to resume");
        }
    } else {
        // Refuse the same typos a training would.
        plan::plan(&table, a.seeds, &a.only, &a.sets)?;
    }
    let index = RunIndex::scan(records);
    let cells = report::summarize(&table, &index, &a.sets)
        .with_context(|| format!("cannot read the records in {}", records.display()))?;
    if a.from.is_none() {
        // The records keep what the table needs (docs/reproduce.md); a sweep's folder given
        // with --from is read, never written.
        for r in cells.iter().flat_map(|c| &c.records.done) {
            compact(records, &r.run_id, !a.drop_weights)?;
        }
    }
    let md = report::render(&table, &cells, &a.sets);
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| Path::new(DEFAULT_TABLES).join(format!("{}.md", table.id)));
    commnet::runs::check_output_path(&out, true)?;
    commnet::runs::atomic_write(&out, md.as_bytes())
        .with_context(|| format!("cannot write {}", out.display()))?;
    let measured = cells.iter().filter(|c| c.mean.is_some()).count();
    let seeds: usize = cells.iter().map(|c| c.values.len()).sum();
    outln!(
        "wrote {}: {measured} of {} cells measured, {seeds} runs, from {}",
        out.display(),
        cells.len(),
        records.display()
    );
    Ok(())
}

pub fn sweep(records: &Path, a: &SweepArgs) -> Result<()> {
    match &a.command {
        SweepCommand::Plan(p) => {
            let table = tables::table(&p.table)?;
            let lines = plan::plan(&table, p.seeds, &p.only, &p.sets)?;
            let text = plan::to_jsonl(&lines);
            match &p.out {
                Some(path) => {
                    commnet::runs::check_output_path(path, true)?;
                    commnet::runs::atomic_write(path, text.as_bytes())
                        .with_context(|| format!("cannot write {}", path.display()))?;
                    outln!("wrote {} runs to {}", lines.len(), path.display());
                }
                None => out::text(&text),
            }
        }
        SweepCommand::Run(r) => {
            let text = std::fs::read_to_string(&r.plan)
                .with_context(|| format!("cannot read {}", r.plan.display()))?;
            let lines = plan::parse(&text)?;
            let Some(line) = lines.get(r.index) else {
                bail!(
                    "--index {} is past the plan's {} runs (indices 0 ..= {})",
                    r.index,
                    lines.len(),
                    lines.len().saturating_sub(1)
                );
            };
            let t = threads(r.threads)?;
            let stop = super::commands::install_ctrlc();
            let mut bar = ProgressLine::new();
            let prefix = format!("[plan line {} of {}]", r.index, lines.len());
            let data = babi_data(r.babi_dir.as_deref());
            let o = ensure_line(records, line, t, data.as_deref(), &stop, &mut |p| {
                bar.show(&prefix, p)
            })?;
            bar.clear();
            outln!(
                "{prefix} {} seed {}: {}",
                line.cell,
                line.seed,
                outcome_text(&o)
            );
            if matches!(o.training, Training::Stopped | Training::Busy) {
                // Non-zero, so that a job array or `parallel --resume-failed` runs the line again.
                bail!(
                    "plan line {} stopped before its end; run it again to resume",
                    r.index
                );
            }
            compact(records, &o.run_id, !r.drop_weights)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::duration;

    #[test]
    fn durations_read_at_a_glance() {
        assert_eq!(duration(12.4), "12s");
        assert_eq!(duration(312.0), "5m12s");
        assert_eq!(duration(3720.0), "1h02m");
    }
}
