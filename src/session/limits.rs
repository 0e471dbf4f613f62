//! Sane limits on a run's configuration, checked before anything is
//! allocated.
//!
//! A mistyped value (`--set model.hidden=100000000`, `--threads 10000`,
//! `eval --episodes 100000000`) must be an error that says what range is
//! accepted, not an allocation failure that aborts the process minutes
//! later. The bounds are far above anything the paper's experiments use
//! (hidden 50-128, a few hundred episodes per update) and well inside what
//! one machine can hold.

use crate::train::ExperimentConfig;
use crate::train::config::OptimizerConfig;

/// Worker threads accepted (a thread pool of more than this is a typo).
pub const MAX_THREADS: usize = 1024;
/// Largest hidden size `model.hidden`.
pub const MAX_HIDDEN: usize = 8192;
/// Largest `train.episodes_per_update` and evaluation episode count per
/// batch.
pub const MAX_EPISODES_PER_UPDATE: usize = 1_000_000;
/// Largest `train.updates_per_epoch` and `train.epochs`.
pub const MAX_COUNT: usize = 100_000_000;
/// Largest `model.hops`.
pub const MAX_HOPS: usize = 64;
/// The memory the model's weights, gradients and optimiser state may take.
pub const MAX_MODEL_BYTES: u64 = 4 << 30;

/// A configuration value outside its accepted range.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{key} = {value} is out of range: {accepted}")]
pub struct LimitError {
    pub key: String,
    pub value: String,
    pub accepted: String,
}

fn out_of_range(key: &str, value: impl ToString, accepted: impl Into<String>) -> LimitError {
    LimitError {
        key: key.into(),
        value: value.to_string(),
        accepted: accepted.into(),
    }
}

/// Checks a thread count.
pub fn check_threads(threads: usize) -> Result<(), LimitError> {
    if threads == 0 || threads > MAX_THREADS {
        return Err(out_of_range(
            "--threads",
            threads,
            format!("accepted 1 ..= {MAX_THREADS}"),
        ));
    }
    Ok(())
}

/// Checks an evaluation or playback episode count.
pub fn check_episodes(key: &str, episodes: usize) -> Result<(), LimitError> {
    if episodes == 0 || episodes > MAX_COUNT {
        return Err(out_of_range(
            key,
            episodes,
            format!("accepted 1 ..= {MAX_COUNT}"),
        ));
    }
    Ok(())
}

fn positive_finite(key: &str, v: f32) -> Result<(), LimitError> {
    if !(v.is_finite() && v > 0.0) {
        return Err(out_of_range(key, v, "accepted a finite number > 0"));
    }
    Ok(())
}

fn non_negative_finite(key: &str, v: f32) -> Result<(), LimitError> {
    if !(v.is_finite() && v >= 0.0) {
        return Err(out_of_range(key, v, "accepted a finite number >= 0"));
    }
    Ok(())
}

fn count(key: &str, v: usize, max: usize) -> Result<(), LimitError> {
    if v == 0 || v > max {
        return Err(out_of_range(key, v, format!("accepted 1 ..= {max}")));
    }
    Ok(())
}

/// An upper bound on the bytes of weights, gradients (one set per thread)
/// and optimiser state of a model with hidden size `h` and `hops`
/// communication steps: each hop holds at most three `h x h` matrices
/// (H, C and the recurrent cell's), plus the encoder and heads, counted as
/// two more; eight extra for the LSTM's gates.
pub fn model_bytes_bound(hidden: usize, hops: usize, threads: usize) -> u64 {
    let h = hidden as u64;
    let per_copy = h
        .saturating_mul(h)
        .saturating_mul(3 * hops as u64 + 10)
        .saturating_mul(4);
    // Weights, two optimiser moments, the summed gradient, one per thread.
    per_copy.saturating_mul(threads as u64 + 4)
}

/// Checks every size and rate of `cfg` for a run on `threads` threads.
pub fn check_config(cfg: &ExperimentConfig, threads: usize) -> Result<(), LimitError> {
    check_threads(threads)?;
    let m = &cfg.model;
    count("model.hidden", m.hidden, MAX_HIDDEN)?;
    count("model.hops", m.hops, MAX_HOPS)?;
    let bytes = model_bytes_bound(m.hidden, m.hops, threads);
    if bytes > MAX_MODEL_BYTES {
        return Err(out_of_range(
            "model.hidden",
            m.hidden,
            format!(
                "with model.hops = {} and {threads} threads the model would need about {} MiB \
                 (weights, gradients and optimiser state), more than the {} MiB allowed",
                m.hops,
                bytes >> 20,
                MAX_MODEL_BYTES >> 20
            ),
        ));
    }
    let t = &cfg.train;
    count("train.epochs", t.epochs, MAX_COUNT)?;
    count("train.updates_per_epoch", t.updates_per_epoch, MAX_COUNT)?;
    count(
        "train.episodes_per_update",
        t.episodes_per_update,
        MAX_EPISODES_PER_UPDATE,
    )?;
    count(
        "train.shard_episodes",
        t.shard_episodes,
        MAX_EPISODES_PER_UPDATE,
    )?;
    check_episodes("train.eval_episodes", t.eval_episodes)?;
    match t.optimizer {
        OptimizerConfig::RmsProp { lr, .. }
        | OptimizerConfig::Adam { lr, .. }
        | OptimizerConfig::Sgd { lr, .. } => positive_finite("train.optimizer.lr", lr)?,
    }
    if let Some(lr) = t.lr_final {
        non_negative_finite("train.lr_final", lr)?;
    }
    non_negative_finite("train.max_grad_norm", t.max_grad_norm)?;
    non_negative_finite("train.alpha", t.alpha)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::presets;

    fn base() -> ExperimentConfig {
        presets::load(presets::DEFAULT_PRESET).unwrap()
    }

    fn refused(sets: &[&str], threads: usize) -> LimitError {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let cfg = base().with_overrides(&sets).unwrap();
        check_config(&cfg, threads).unwrap_err()
    }

    #[test]
    fn presets_pass_the_limits() {
        for name in presets::names() {
            let cfg = presets::load(name).unwrap();
            check_config(&cfg, 2).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn oversized_and_invalid_values_are_refused_with_the_accepted_range() {
        let e = refused(&["model.hidden=100000000"], 2);
        assert_eq!(e.key, "model.hidden");
        assert!(e.accepted.contains("1 ..= 8192"), "{e}");
        let e = refused(&["model.hidden=6000"], 2);
        assert!(e.to_string().contains("MiB"), "{e}");
        assert_eq!(refused(&[], 0).key, "--threads");
        assert_eq!(
            refused(&[], 10_000).to_string(),
            "--threads = 10000 is out of range: accepted 1 ..= 1024"
        );
        let e = refused(&["train.epochs=0"], 2);
        assert_eq!(
            e.to_string(),
            "train.epochs = 0 is out of range: accepted 1 ..= 100000000"
        );
        let e = refused(&["train.optimizer.lr=0"], 2);
        assert_eq!(e.key, "train.optimizer.lr");
        assert!(e.accepted.contains("> 0"));
        assert_eq!(
            refused(&["train.optimizer.lr=-0.1"], 2).key,
            "train.optimizer.lr"
        );
        let e = refused(&["train.max_grad_norm=-1"], 2);
        assert_eq!(e.key, "train.max_grad_norm");
        assert!(e.accepted.contains(">= 0"));
        assert_eq!(
            refused(&["train.episodes_per_update=2000000"], 2).key,
            "train.episodes_per_update"
        );
    }
}
