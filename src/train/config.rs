//! The experiment configuration: one serde struct with defaults, saved beside every run, plus
//! `--set key=value` overrides that reject unknown keys by name.

use crate::envs::combat::CombatConfig;
use crate::envs::levers::LeversConfig;
use crate::envs::traffic::TrafficConfig;
use crate::model::ModelConfig;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use thiserror::Error;

/// Which task, with its settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "snake_case")]
pub enum TaskConfig {
    Levers(LeversConfig),
    Traffic(TrafficConfig),
    Combat(CombatConfig),
    /// bAbI question answering, one agent per sentence (trained by [`crate::train::babi`]).
    Babi(crate::train::babi::BabiConfig),
}

impl TaskConfig {
    pub fn label(&self) -> &'static str {
        match self {
            TaskConfig::Levers(_) => "levers",
            TaskConfig::Traffic(_) => "traffic",
            TaskConfig::Combat(_) => "combat",
            TaskConfig::Babi(_) => "babi",
        }
    }
}

/// Training signal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// REINFORCE with a baseline (Appendix A, Eq. 6).
    Reinforce,
    /// Cross-entropy against a target action (levers: the rank of the agent's ID).
    Supervised,
}

/// The baseline b(s) subtracted from the return.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum BaselineConfig {
    /// The model's extra head B h, trained with weight `alpha` (paper Appendix A, original-code §5.2).
    Learned,
    /// A scalar moving average b <- decay b + (1 - decay) mean(R), from 0 (the lever code, original-code §5.7).
    MovingAverage { decay: f32 },
}

/// How a slot's return is formed from the team's rewards.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReturnMode {
    /// The code's cooperative averaging: the mean over all N_max slots of the slots' undiscounted
    /// reward-to-go (original-code §5.2), i.e. the paper's r(t) divided by N_max.
    SlotMean,
    /// The paper's Eq. (6) literally: the sum over the team of the reward-to-go.
    TeamSum,
}

/// How the summed loss is normalised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossScale {
    /// Divide by the number of episodes in the update (traffic and combat code, original-code §5.4).
    PerEpisode,
    /// No division (the lever code sums over batch x agents, original-code §5.7).
    Sum,
}

/// Optimiser and its hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type", deny_unknown_fields)]
pub enum OptimizerConfig {
    /// Torch RMSProp (original-code §5.4): defaults lr 0.003, decay 0.97, eps 1e-8.
    RmsProp { lr: f32, decay: f32, eps: f32 },
    /// Adam with bias correction.
    Adam {
        lr: f32,
        beta1: f32,
        beta2: f32,
        eps: f32,
    },
    /// Plain SGD with the lever code's annealing lr A / (s - 1 + A) and floor 1e-5 lr (original-code §5.7).
    Sgd { lr: f32, anneal: f32 },
}

/// Curriculum: hardness h rises linearly from 0 at `start_epoch` to 1 at `end_epoch` (original-code §5.6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Curriculum {
    pub start_epoch: usize,
    pub end_epoch: usize,
}

impl Curriculum {
    /// h at the start of epoch `epoch` (counting from 1), as `train.lua` computes it.
    pub fn hardness(&self, epoch: usize) -> f64 {
        if self.end_epoch <= self.start_epoch {
            return if epoch >= self.end_epoch { 1.0 } else { 0.0 };
        }
        ((epoch as f64 - self.start_epoch as f64) / (self.end_epoch - self.start_epoch) as f64)
            .clamp(0.0, 1.0)
    }
}

/// Backpropagation through time for recurrent modules.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type", deny_unknown_fields)]
pub enum Bptt {
    Full,
    /// The code's truncated BPTT (original-code §5.3): losses in chunks of `chunk` steps from the end, each
    /// backpropagated from the chunk's last step down to `window` steps before it (`--unroll`;
    /// `window + 1` steps per pass, 40 down to 30 for the last chunk).
    Truncated {
        window: usize,
        chunk: usize,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub method: Method,
    /// Episodes per update (288 = 18 workers x 16 in the code, original-code §5.5).
    pub episodes_per_update: usize,
    /// Episodes per shard, the unit of work a thread takes (the update's episodes are cut into
    /// `ceil(episodes_per_update / shard_episodes)` shards, and into more only when there are
    /// more threads than that). Threads take shards as they free up, and the shards' gradients
    /// are summed in shard order, so the result does not depend on the thread count (within
    /// that bound) and a slow core does not hold the update. Why 72: 4 shards of 72 balance 2
    /// threads and keep a step's matrices small enough for the caches, at no cost against one
    /// shard per thread (decisions §5).
    pub shard_episodes: usize,
    pub updates_per_epoch: usize,
    pub epochs: usize,
    pub optimizer: OptimizerConfig,
    /// Weight of the baseline loss (alpha = 0.03, Appendix A).
    pub alpha: f32,
    pub baseline: BaselineConfig,
    pub returns: ReturnMode,
    pub loss_scale: LossScale,
    /// Global gradient-norm clipping (0 = off, the code's default `--max_grad_norm 0`).
    pub max_grad_norm: f32,
    /// Linear learning-rate decay: from the optimiser's lr at epoch 1 to this value at the last
    /// epoch (`None` keeps it constant, as the paper and the traffic code do).
    #[serde(default)]
    pub lr_final: Option<f32>,
    pub curriculum: Option<Curriculum>,
    pub bptt: Bptt,
    /// Episodes used by `commnet eval` by default.
    pub eval_episodes: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            method: Method::Reinforce,
            episodes_per_update: 288,
            shard_episodes: 72,
            updates_per_epoch: 100,
            epochs: 300,
            optimizer: OptimizerConfig::RmsProp {
                lr: 0.003,
                decay: 0.97,
                eps: 1e-8,
            },
            alpha: 0.03,
            baseline: BaselineConfig::Learned,
            returns: ReturnMode::SlotMean,
            loss_scale: LossScale::PerEpisode,
            max_grad_norm: 0.0,
            lr_final: None,
            curriculum: None,
            bptt: Bptt::Truncated {
                window: 10,
                chunk: 4,
            },
            eval_episodes: 1000,
        }
    }
}

/// A whole experiment: task, model, training and seed. Saved as the run's `config.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Preset name this run came from.
    pub name: String,
    /// The paper table cell this experiment reproduces, if any.
    #[serde(default)]
    pub paper_cell: Option<String>,
    #[serde(default)]
    pub description: Option<String>,
    pub task: TaskConfig,
    #[serde(default)]
    pub model: ModelConfig,
    #[serde(default)]
    pub train: TrainConfig,
    #[serde(default)]
    pub seed: u64,
}

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("unknown key `{key}`; accepted keys here: {accepted}")]
    UnknownKey { key: String, accepted: String },
    #[error("`--set {0}`: expected key=value")]
    BadSet(String),
    #[error("invalid value for `{key}`: {message}")]
    BadValue { key: String, message: String },
    #[error("{0}")]
    Invalid(String),
    #[error("unknown preset `{name}`; available: {available}")]
    UnknownPreset { name: String, available: String },
}

impl ExperimentConfig {
    /// Apply `key=value` overrides (dotted keys into the JSON form; the value is parsed as JSON,
    /// or taken as a string when it is not JSON). Unknown keys are rejected with the accepted
    /// ones; values that do not fit are rejected with serde's message (which lists the variants).
    pub fn with_overrides(&self, sets: &[String]) -> Result<Self, ConfigError> {
        let mut v = serde_json::to_value(self).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        for s in sets {
            let (key, raw) = s
                .split_once('=')
                .ok_or_else(|| ConfigError::BadSet(s.clone()))?;
            let key = key.trim();
            let value: Value =
                serde_json::from_str(raw).unwrap_or_else(|_| Value::String(raw.to_string()));
            set_path(&mut v, key, value)?;
            // Re-check after every key so the error names the key that broke it.
            serde_json::from_value::<ExperimentConfig>(v.clone()).map_err(|e| {
                ConfigError::BadValue {
                    key: key.to_string(),
                    message: e.to_string(),
                }
            })?;
        }
        serde_json::from_value(v).map_err(|e| ConfigError::Invalid(e.to_string()))
    }
}

fn set_path(root: &mut Value, key: &str, value: Value) -> Result<(), ConfigError> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = root;
    for (i, part) in parts.iter().enumerate() {
        let obj = match cur {
            Value::Object(m) => m,
            _ => {
                return Err(ConfigError::UnknownKey {
                    key: key.to_string(),
                    accepted: "(not an object)".into(),
                });
            }
        };
        if !obj.contains_key(*part) {
            // Optional fields serialised as null still appear; a missing key is unknown.
            let mut keys: Vec<&String> = obj.keys().collect();
            keys.sort();
            let accepted = keys
                .iter()
                .map(|k| k.as_str())
                .collect::<Vec<_>>()
                .join(", ");
            return Err(ConfigError::UnknownKey {
                key: key.to_string(),
                accepted,
            });
        }
        if i + 1 == parts.len() {
            obj.insert(part.to_string(), value);
            return Ok(());
        }
        cur = obj.get_mut(*part).expect("checked above");
        if cur.is_null() {
            *cur = Value::Object(Default::default());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> ExperimentConfig {
        ExperimentConfig {
            name: "t".into(),
            paper_cell: None,
            description: None,
            task: TaskConfig::Levers(LeversConfig::default()),
            model: ModelConfig::default(),
            train: TrainConfig::default(),
            seed: 1,
        }
    }

    #[test]
    fn overrides_apply_and_unknown_keys_are_named() {
        let c = base()
            .with_overrides(&[
                "model.hidden=64".into(),
                "train.epochs=3".into(),
                "model.kind=independent".into(),
            ])
            .unwrap();
        assert_eq!(c.model.hidden, 64);
        assert_eq!(c.train.epochs, 3);
        let e = base()
            .with_overrides(&["model.hiden=3".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("model.hiden") && e.contains("hidden"), "{e}");
        let e = base()
            .with_overrides(&["model.kind=telepathy".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("model.kind") && e.contains("comm_net"), "{e}");
        let e = base()
            .with_overrides(&["seed".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("key=value"));
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = base();
        let s = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<ExperimentConfig>(&s).unwrap(), c);
        let bad = s.replace("\"pool\":500", "\"pool\":500,\"poool\":1");
        assert!(
            serde_json::from_str::<ExperimentConfig>(&bad).is_err(),
            "unknown task field rejected"
        );
    }

    #[test]
    fn curriculum_matches_train_lua() {
        let c = Curriculum {
            start_epoch: 100,
            end_epoch: 200,
        };
        assert_eq!(c.hardness(1), 0.0);
        assert_eq!(c.hardness(150), 0.5);
        assert_eq!(c.hardness(250), 1.0);
    }
}
