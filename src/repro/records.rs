//! Finding a cell's runs among the records, and reading what they measured.
//!
//! A run belongs to a cell when its saved configuration is the cell's: the preset with the
//! cell's overrides, any seed. Names of folders are never trusted (a second run of a preset
//! and seed gets a `-2` suffix, a copied folder may be renamed): the configuration is compared,
//! with the two free-text fields (`description`, `paper_cell`) left out, so rewording a preset
//! keeps its runs. A preset whose protocol changes no longer matches its old runs, which is the
//! point: they measured something else.

use super::ReproError;
use crate::runs::{RunDir, RunState, list_runs};
use crate::train::{ExperimentConfig, TaskConfig, presets};
use serde_json::Value;
use std::path::Path;

/// The evaluation protocol of `reproduce`: the final checkpoint on this stream of fresh
/// episodes (training never sees it, `src/train/seeds.rs`), actions sampled as the code does.
pub const EVAL_SEED: u64 = 0;

/// The configuration of `preset` at `seed` with `overrides` (`key=value`, as `train --set`).
pub fn cell_config(
    preset: &str,
    seed: u64,
    overrides: &[String],
) -> Result<ExperimentConfig, ReproError> {
    let mut cfg = presets::load(preset)?;
    cfg.seed = seed;
    Ok(cfg.with_overrides(overrides)?)
}

/// The part of a configuration that decides what a run measures. A bAbI run saves the data
/// folder it was given (`--babi-dir`), a path of the machine it trained on: which data it read
/// is `data.set` (and the checkpoint's file hashes), so the folder is not compared.
fn protocol(cfg: &ExperimentConfig) -> ExperimentConfig {
    let mut p = ExperimentConfig {
        description: None,
        paper_cell: None,
        ..cfg.clone()
    };
    if let TaskConfig::Babi(b) = &mut p.task {
        b.data.dir = None;
    }
    p
}

/// Whether the configuration is a bAbI one (trained by its own session, evaluated on the test
/// files rather than on fresh episodes).
pub fn is_babi(cfg: &ExperimentConfig) -> bool {
    matches!(cfg.task, TaskConfig::Babi(_))
}

/// The epochs the configuration trains (bAbI keeps them in `task.train`).
pub fn epochs_of(cfg: &ExperimentConfig) -> usize {
    match &cfg.task {
        TaskConfig::Babi(b) => b.train.epochs,
        _ => cfg.train.epochs,
    }
}

/// One saved run with its configuration.
#[derive(Clone, Debug)]
pub struct Indexed {
    pub run: RunDir,
    pub cfg: ExperimentConfig,
}

/// The runs of a records folder, read once.
#[derive(Clone, Debug, Default)]
pub struct RunIndex {
    runs: Vec<Indexed>,
}

impl RunIndex {
    /// Reads every run's configuration under `dir`, sorted by id. Folders that are not runs of
    /// this build (no config, a damaged or newer one) cannot match a cell and are left out.
    pub fn scan(dir: &Path) -> RunIndex {
        let runs = list_runs(dir)
            .into_iter()
            .filter_map(|l| {
                let run = RunDir::open(&l.path).ok()?;
                let cfg: ExperimentConfig = run.read_config().ok()?;
                Some(Indexed { run, cfg })
            })
            .collect();
        RunIndex { runs }
    }

    /// Every run whose protocol is `cfg`'s up to the seed, in id order.
    pub fn matching_any_seed<'a>(
        &'a self,
        cfg: &ExperimentConfig,
    ) -> impl Iterator<Item = &'a Indexed> + 'a {
        let want = protocol(cfg);
        self.runs.iter().filter(move |r| {
            let mut got = protocol(&r.cfg);
            got.seed = want.seed;
            got == want
        })
    }

    /// The run of exactly `cfg` (seed included): a finished one if there is one, else the
    /// first by id.
    pub fn find(&self, cfg: &ExperimentConfig) -> Option<&Indexed> {
        let mine: Vec<&Indexed> = self
            .matching_any_seed(cfg)
            .filter(|r| r.cfg.seed == cfg.seed)
            .collect();
        mine.iter()
            .find(|r| is_finished(&r.run, &r.cfg))
            .or(mine.first())
            .copied()
    }
}

/// Whether the run has trained all its epochs.
pub fn is_finished(run: &RunDir, cfg: &ExperimentConfig) -> bool {
    let finished = matches!(
        run.read_status(),
        Ok(Some(s)) if s.state == RunState::Finished && s.epochs_done == epochs_of(cfg)
    );
    finished
        && run
            .read_metrics::<Value>()
            .is_ok_and(|m| m.len() == epochs_of(cfg))
}

/// Whether `e` is an evaluation under the protocol ([`EVAL_SEED`], sampled, `episodes`
/// episodes; for bAbI: the test files, best-validation parameters, as `commnet eval`).
fn under_protocol(e: &Value, cfg: &ExperimentConfig, episodes: usize) -> bool {
    let u = |k: &str| e.get(k).and_then(Value::as_u64);
    if is_babi(cfg) {
        return e.get("task_error").is_some_and(Value::is_object);
    }
    u("eval_seed") == Some(EVAL_SEED)
        && u("episodes") == Some(episodes as u64)
        && e.get("greedy").and_then(Value::as_bool) == Some(false)
}

/// The run's evaluation under the protocol ([`EVAL_SEED`], sampled, `episodes` episodes) of its
/// final checkpoint, if it was recorded.
pub fn final_eval(
    run: &RunDir,
    cfg: &ExperimentConfig,
    episodes: usize,
) -> Result<Option<Value>, ReproError> {
    let evals: Vec<Value> = run.read_evals()?;
    Ok(evals.into_iter().find(|e| {
        e.get("epoch").and_then(Value::as_u64) == Some(epochs_of(cfg) as u64)
            && under_protocol(e, cfg, episodes)
    }))
}

/// The latest evaluation under the protocol of a checkpoint before the end (a run still in
/// progress evaluated on the way), as (epoch, report).
pub fn latest_eval(
    run: &RunDir,
    cfg: &ExperimentConfig,
    episodes: usize,
) -> Result<Option<(usize, Value)>, ReproError> {
    let evals: Vec<Value> = run.read_evals()?;
    Ok(evals
        .into_iter()
        .filter(|e| under_protocol(e, cfg, episodes))
        .filter_map(|e| Some((e.get("epoch")?.as_u64()? as usize, e)))
        .max_by_key(|(epoch, _)| *epoch))
}

/// One seed's contribution to a cell.
#[derive(Clone, Debug, PartialEq)]
pub struct SeedResult {
    pub seed: u64,
    pub run_id: String,
    /// The metric in the report's own unit (a fraction or a score).
    pub value: f64,
    pub episodes: usize,
    /// Training wall time, seconds (the last epoch's `wall_s`: it adds up across resumes).
    pub wall_s: f64,
    /// The whole evaluation report (a task's own outcomes, bAbI's training files).
    pub eval: Value,
}

/// A seed whose run exists but is unfinished or not yet evaluated.
#[derive(Clone, Debug, PartialEq)]
pub struct Pending {
    pub seed: u64,
    pub run_id: String,
    /// Epochs trained so far, of `epochs`.
    pub epochs_done: usize,
    pub epochs: usize,
    /// The latest evaluation under the protocol on the way, if any: (epoch, the metric in the
    /// report's own unit). Not a result: the run has not ended.
    pub provisional: Option<(usize, f64)>,
}

/// What the records hold for a cell.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CellRecords {
    /// Finished and evaluated runs, one per seed, by seed.
    pub done: Vec<SeedResult>,
    /// Seeds whose run exists but is unfinished or not yet evaluated, by seed.
    pub pending: Vec<Pending>,
}

/// Collects the cell's results from `index`: for every seed, the run [`RunIndex::find`]
/// would pick, if finished and evaluated.
pub fn cell_records(
    index: &RunIndex,
    cfg: &ExperimentConfig,
    metric_key: &str,
) -> Result<CellRecords, ReproError> {
    let mut seeds: Vec<u64> = index.matching_any_seed(cfg).map(|r| r.cfg.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let mut out = CellRecords::default();
    for seed in seeds {
        let mut want = cfg.clone();
        want.seed = seed;
        let Some(r) = index.find(&want) else { continue };
        // bAbI is tested on its test files: no episodes.
        let episodes = if is_babi(&r.cfg) {
            0
        } else {
            r.cfg.train.eval_episodes
        };
        let eval = if is_finished(&r.run, &r.cfg) {
            final_eval(&r.run, &r.cfg, episodes)?
        } else {
            None
        };
        let number = |e: &Value| {
            e.get(metric_key)
                .and_then(Value::as_f64)
                .ok_or_else(|| ReproError::Record {
                    run: r.run.id().to_string(),
                    detail: format!("its evaluation has no number `{metric_key}`"),
                })
        };
        let Some(eval) = eval else {
            let epochs_done = match r.run.read_status() {
                Ok(Some(s)) => s.epochs_done,
                _ => r.run.read_metrics::<Value>().map_or(0, |m| m.len()),
            };
            let provisional = match latest_eval(&r.run, &r.cfg, episodes)? {
                Some((epoch, e)) => Some((epoch, number(&e)?)),
                None => None,
            };
            out.pending.push(Pending {
                seed,
                run_id: r.run.id().to_string(),
                epochs_done,
                epochs: epochs_of(&r.cfg),
                provisional,
            });
            continue;
        };
        let value = number(&eval)?;
        let metrics: Vec<Value> = r.run.read_metrics()?;
        let wall_s = metrics
            .last()
            .and_then(|m| m.get("wall_s"))
            .and_then(Value::as_f64)
            .unwrap_or(0.0);
        out.done.push(SeedResult {
            seed,
            run_id: r.run.id().to_string(),
            value,
            episodes,
            wall_s,
            eval,
        });
    }
    Ok(out)
}
