//! The command line: argument parsing and the headless commands. Everything here is the edge of
//! the program: errors become `anyhow` with context, nothing below panics on user input.

mod babi;
#[macro_use]
pub mod out;
pub mod bench;
mod bench_babi;
mod bench_comm;
mod bench_reference;
pub mod commands;
pub mod compare;
pub mod export;
pub mod reproduce;
pub mod status;

use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "commnet",
    version,
    about = "CommNet Workbench: train, watch and dissect agents that learn to communicate"
)]
pub struct Cli {
    /// Folder of saved runs.
    #[arg(long, global = true, default_value = "saved_runs")]
    pub dir: PathBuf,
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Open the workbench (the default): train and watch, step through episodes, browse runs.
    Tui(TuiArgs),
    /// Train a preset (or resume a saved run), saving config, metrics and checkpoints.
    Train(TrainArgs),
    /// Evaluate a saved run's checkpoint on fresh episodes.
    Eval(EvalArgs),
    /// List saved runs with their key figures.
    Runs,
    /// List the shipped presets and the paper cells they reproduce.
    Presets,
    /// Measure forward+backward and training throughput.
    Bench(BenchArgs),
    /// Play episodes with a saved run's policy: print them, or record them to a file.
    Play(PlayArgs),
    /// Interpretation analysis of a saved run: PCA and clusters of communication vectors and
    /// hidden states, the two-car probe, per-cell maps (traffic), the ID ordering (levers).
    Analyze(AnalyzeArgs),
    /// Regenerate a paper table (docs/results/TABLE.md) from run records, training what is missing.
    Reproduce(reproduce::ReproduceArgs),
    /// Fan a table's runs out: write a plan, or run one line of it (for job arrays).
    Sweep(reproduce::SweepArgs),
    /// Write runs' histories as CSV, JSON Lines, marl-eval JSON or TensorBoard event files.
    Export(export::ExportArgs),
    /// Key figures of several runs side by side.
    Compare(compare::CompareArgs),
}

#[derive(clap::Args, Debug)]
pub struct AnalyzeArgs {
    /// Run id under --dir, or a path to a run folder.
    pub run: String,
    /// Episodes to play (default: 100 traffic episodes, 500 lever games).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Cars N_max in the main traffic study (default: the run's own).
    #[arg(long)]
    pub agents: Option<usize>,
    /// Number of k-means clusters of the communication vectors, or `auto` (best silhouette, 2..=8).
    #[arg(long, default_value = "auto")]
    pub clusters: commnet::analysis::cluster::ClusterChoice,
    /// Which message to analyse, 0-based (default: the last hop that sends one).
    #[arg(long)]
    pub hop: Option<usize>,
    /// Episodes of the two-car probe (0 skips it).
    #[arg(long, default_value_t = 200)]
    pub probe_episodes: usize,
    /// Evaluation seed stream of the played episodes.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Also write the figures (SVG, named after the paper's) into this folder.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Print the run's saved analysis (and write --plots from it) without recomputing.
    #[arg(long)]
    pub show: bool,
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(clap::Args, Debug)]
pub struct PlayArgs {
    /// Run id under --dir, or a path to a run folder.
    pub run: String,
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Evaluation seed stream.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the recorded episodes (versioned JSON, see src/analysis/record.rs) here instead of
    /// printing them. Never inside a run folder; an existing file only with --force.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace the --out file if it exists.
    #[arg(long, requires = "out")]
    pub force: bool,
}

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Preset name (see `commnet presets`).
    #[arg(long, conflicts_with = "resume")]
    pub preset: Option<String>,
    /// Override a config value, e.g. `--set model.hidden=64` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Run seed (fixes initialisation, episodes and sampling).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Continue a saved run (id under --dir, or a path) exactly where its last checkpoint left it.
    #[arg(long, value_name = "RUN")]
    pub resume: Option<String>,
    /// With --resume: start the run over at epoch 0 with its saved configuration, discarding
    /// its checkpoints and metrics (for a run whose history cannot be resumed).
    #[arg(long, requires = "resume")]
    pub restart: bool,
    /// Print one line per epoch only (no per-update progress).
    #[arg(long)]
    pub quiet: bool,
    /// bAbI: the data folder (else the run's saved one, else `COMMNET_BABI_DIR`).
    #[arg(long, value_name = "DIR")]
    pub babi_dir: Option<PathBuf>,
}

#[derive(clap::Args, Debug, Default)]
pub struct TuiArgs {
    /// A saved run to open (id under --dir, or a path); otherwise a new run of --preset.
    pub run: Option<String>,
    /// Experiment for a new run (default: traffic junction medium, CommNet-MLP).
    #[arg(long)]
    pub preset: Option<String>,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    #[arg(long)]
    pub seed: Option<u64>,
    #[arg(long)]
    pub threads: Option<usize>,
    /// bAbI preset: the data folder of its Story view (else `COMMNET_BABI_DIR`; a saved run
    /// reads the folder it was trained on).
    #[arg(long, value_name = "DIR")]
    pub babi_dir: Option<std::path::PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Run id under --dir, or a path to a run folder.
    pub run: String,
    /// Fresh episodes to play (default: the run's train.eval_episodes).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Evaluation seed stream (episodes never seen in training).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub threads: Option<usize>,
    /// Take each agent's most probable action instead of sampling (the code samples).
    #[arg(long)]
    pub greedy: bool,
    /// bAbI: the data folder (else the run's saved one, else `COMMNET_BABI_DIR`).
    #[arg(long, value_name = "DIR")]
    pub babi_dir: Option<PathBuf>,
    /// bAbI: further runs (other tasks of the same table) to evaluate into one table.
    #[arg(long = "and", value_name = "RUN")]
    pub and: Vec<String>,
}

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Shorter measurement (for a smoke run).
    #[arg(long)]
    pub quick: bool,
    /// Only the communication modules' training throughput (CommNet's mean, attention, the
    /// gate) on 2 threads.
    #[arg(long)]
    pub comm_only: bool,
    /// Only the combat training throughput (CommNet-MLP and -LSTM, 1 and 2 threads).
    #[arg(long)]
    pub combat_only: bool,
    /// Run only N single-threaded forward+backward steps of the reference network (for callgrind).
    #[arg(long, hide = true, value_name = "N")]
    pub autodiff_only: Option<usize>,
    /// Run only N single-threaded forward+backward steps of our Controller (for callgrind).
    #[arg(long, hide = true, value_name = "N")]
    pub controller_only: Option<usize>,
    /// Run only N single-threaded steps of the hand-fused reference (for perf).
    #[arg(long, hide = true, value_name = "N")]
    pub reference_only: Option<usize>,
    /// Run only N training updates of `--preset` at curriculum `--hardness` (for perf).
    #[arg(long, hide = true, value_name = "N")]
    pub train_only: Option<usize>,
    /// bAbI: the data folder of the bAbI rows (else `COMMNET_BABI_DIR`; without either they
    /// are skipped).
    #[arg(long, value_name = "DIR")]
    pub babi_dir: Option<PathBuf>,
    /// Run only N bAbI training minibatches of task `--babi-task` (for perf and callgrind).
    #[arg(long, hide = true, value_name = "N")]
    pub babi_only: Option<usize>,
    #[arg(long, hide = true, default_value_t = 1)]
    pub babi_task: usize,
    #[arg(long, hide = true, default_value = "traffic-medium-commnet-mlp")]
    pub preset: String,
    #[arg(long, hide = true, default_value_t = 1.0)]
    pub hardness: f64,
    #[arg(long, hide = true, default_value_t = 1)]
    pub threads: usize,
    /// With `--train-only`: full BPTT instead of the preset's truncation (the paper's text).
    #[arg(long, hide = true, requires = "train_only")]
    pub full_bptt: bool,
    /// With `--train-only`: `key=value` config overrides, as for `train --set` (to time a
    /// variant, such as another `train.shard_episodes`).
    #[arg(
        long = "set",
        hide = true,
        requires = "train_only",
        value_name = "KEY=VALUE"
    )]
    pub sets: Vec<String>,
}

/// Threads to use: the flag (refused outside 1 ..= 1024), or every core.
pub fn threads(flag: Option<usize>) -> anyhow::Result<usize> {
    match flag {
        Some(t) => {
            commnet::session::check_threads(t)?;
            Ok(t)
        }
        None => Ok(std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .clamp(1, commnet::session::limits::MAX_THREADS)),
    }
}
