//! `train`: rollouts, losses, curricula and the training loop, on [`crate::model`].

pub mod babi;
mod babi_presets;
mod beyond_presets;
mod columns;
pub mod config;
pub mod presets;
pub mod rollout;
pub mod seeds;
pub mod trainer;

pub use config::{ExperimentConfig, TaskConfig, TrainConfig};
pub use trainer::{EpochMetrics, EvalReport, TrainError, Trainer};
