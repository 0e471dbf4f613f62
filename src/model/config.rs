//! The controller's hyperparameters: one serde struct with defaults, validated once into a
//! checked [`ModelSpec`] (the linfa `Params -> ValidParams` pattern).

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Which controller Phi (paper section 4.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Continuous communication: the mean of the other agents' vectors (Eq. 1-2, or Eq. 3 with a
    /// range).
    CommNet,
    /// The same network with communication zeroed.
    Independent,
    /// A fixed-size T over all slots: per-slot encoders and an arbitrary hidden-to-hidden matrix.
    FullyConnected,
    /// A symbol per hop sampled from Softmax(D h), received as an OR-ed bag of one-hots (Eq. 5).
    Discrete,
}

/// The module f (paper section 2.2 and 4.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModuleKind {
    /// Feed-forward: `hops` passes per environment step, state reset every step.
    Mlp,
    /// Plain RNN: one pass per step, h carried across time.
    Rnn,
    /// LSTM: one pass per step, h and c carried across time.
    Lstm,
}

/// The form of an MLP module's f^i.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum MlpCell {
    /// `h' = sigma(E x + W h + mean(C h + b_C))`: one layer, the encoder term re-added every hop
    /// as the skip connection of Eq. (4), the message matrix C on the sender side (the traffic
    /// and combat code, original-code §4.1-§4.2).
    Linear,
    /// `h' = F([h0; h; c])` with F a `depth`-layer ReLU net (3d -> 3d ... -> d, linear output)
    /// and c the raw mean of the others' h (the lever code, original-code §4.6).
    Deep { depth: usize },
}

/// Activation sigma.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Nonlin {
    Tanh,
    Relu,
}

/// How parameters are initialised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    /// Every parameter from N(0, init_std^2), biases included (the paper; the traffic and combat
    /// code, original-code §4.5).
    Normal,
    /// Torch's defaults, as the lever code ran (original-code §4.6): linear layers uniform in
    /// +-1/sqrt(fan_in), the lookup table N(0, 1).
    TorchDefault,
}

/// How an agent combines what the others send (docs/beyond-comm.md).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum Comm {
    /// CommNet's mean of the others' messages (Eq. 2, or Eq. 3 with a range).
    #[default]
    Mean,
    /// Targeted attention: each agent sends a key (`key` wide) and a value (`value` wide) made
    /// from its state; a receiver forms a query from its own state and reads the
    /// softmax(q . k / sqrt(key))-weighted sum of the values of itself and the agents it hears.
    Tarmac {
        #[serde(default = "default_key")]
        key: usize,
        #[serde(default = "default_value")]
        value: usize,
    },
}

fn default_key() -> usize {
    16
}

fn default_value() -> usize {
    32
}

impl Comm {
    pub fn is_mean(&self) -> bool {
        *self == Comm::Mean
    }
}

/// What a closed communication gate does (docs/beyond-comm.md). The gate is a learned binary
/// action per agent and step, sampled from the agent's state and trained by REINFORCE with the
/// policy; it governs the next exchange.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GateMode {
    /// A closed gate keeps the agent's state out of the others' communication; it still hears
    /// them (the gated mean of the IC3Net paper's equation).
    Speak,
    /// A closed gate makes the agent as absent for communication: it neither sends nor hears
    /// (what the IC3Net code does: its mask multiplies both the sender and the receiver side).
    Silent,
}

/// Everything that shapes the controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    pub kind: ModelKind,
    pub module: ModuleKind,
    /// Hidden size d (50 in the paper's games, 64 in the lever replication script).
    pub hidden: usize,
    /// MLP passes per step (`--nhop`). nhop passes give nhop - 1 real exchanges because the first
    /// pass receives zero communication (original-code §4.2). Default 3 = the paper's K = 2 exchanges.
    pub hops: usize,
    /// Share f^i across hops (`--unshare_hops false` in the code; the paper's f^i suggests not).
    pub share_hops: bool,
    /// Local connectivity, Eq. (3): only agents within this Chebyshev distance communicate.
    pub comm_range: Option<u32>,
    pub nonlin: Nonlin,
    pub mlp_cell: MlpCell,
    pub init: Init,
    /// Standard deviation of the N(0, std^2) initialisation of every parameter (0.2).
    pub init_std: f32,
    /// Initial h (and c) of recurrent modules (`--init_hid 0.1`).
    pub init_hidden: f32,
    /// Vocabulary size of the discrete-communication baseline.
    pub comm_words: usize,
    /// How CommNet's agents combine the others' messages: the mean (the paper) or targeted
    /// attention.
    pub comm: Comm,
    /// Communication rounds per environment step of a recurrent module with attention: each
    /// round reads the others' current state and passes the cell once more. MLP modules count
    /// their rounds in `hops` (hops - 1 exchanges).
    pub comm_rounds: usize,
    /// A learned communication gate per agent and step, or none (everyone always speaks).
    pub gate: Option<GateMode>,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            kind: ModelKind::CommNet,
            module: ModuleKind::Mlp,
            hidden: 50,
            hops: 3,
            share_hops: true,
            comm_range: None,
            nonlin: Nonlin::Tanh,
            mlp_cell: MlpCell::Linear,
            init: Init::Normal,
            init_std: 0.2,
            init_hidden: 0.1,
            comm_words: 10,
            comm: Comm::Mean,
            comm_rounds: 1,
            gate: None,
        }
    }
}

/// What the controller must know about its task: input vocabulary, heads, slot count.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskShape {
    pub input_dim: usize,
    pub action_heads: Vec<usize>,
    pub n_slots: usize,
}

#[derive(Debug, Error, PartialEq)]
pub enum ModelConfigError {
    #[error("model.hidden must be at least 1")]
    Hidden,
    #[error("model.hops must be at least 1")]
    Hops,
    #[error(
        "model.hops must be 1 for the {0:?} module: a recurrent module makes one pass per time step"
    )]
    RecurrentHops(ModuleKind),
    #[error("model.mlp_cell = deep needs depth >= 1")]
    Depth,
    #[error("model.mlp_cell = deep is only for the mlp module")]
    DeepNotMlp,
    #[error("model.comm_words must be at least 2 for discrete communication")]
    Words,
    #[error("model.init_std must be finite and >= 0")]
    InitStd,
    #[error("the task needs at least one action head and one input")]
    Task,
    #[error("model.comm_range only applies to CommNet")]
    Range,
    #[error("model.comm and model.gate only apply to CommNet (kind = comm_net)")]
    CommKind,
    #[error("model.comm = tarmac needs the linear cell and key, value >= 1")]
    Tarmac,
    #[error(
        "model.comm_rounds must be 1, or more for a recurrent module with model.comm = tarmac (MLP modules count rounds in hops)"
    )]
    Rounds,
}

/// A model configuration checked against its task.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSpec {
    pub cfg: ModelConfig,
    pub task: TaskShape,
}

impl ModelConfig {
    pub fn validate(&self, task: &TaskShape) -> Result<ModelSpec, ModelConfigError> {
        if self.hidden == 0 {
            return Err(ModelConfigError::Hidden);
        }
        if self.hops == 0 {
            return Err(ModelConfigError::Hops);
        }
        if self.module != ModuleKind::Mlp && self.hops != 1 {
            return Err(ModelConfigError::RecurrentHops(self.module));
        }
        if let MlpCell::Deep { depth } = self.mlp_cell {
            if depth == 0 {
                return Err(ModelConfigError::Depth);
            }
            if self.module != ModuleKind::Mlp {
                return Err(ModelConfigError::DeepNotMlp);
            }
        }
        if self.kind == ModelKind::Discrete && self.comm_words < 2 {
            return Err(ModelConfigError::Words);
        }
        if !self.init_std.is_finite() || self.init_std < 0.0 {
            return Err(ModelConfigError::InitStd);
        }
        if self.comm_range.is_some() && self.kind != ModelKind::CommNet {
            return Err(ModelConfigError::Range);
        }
        if (!self.comm.is_mean() || self.gate.is_some()) && self.kind != ModelKind::CommNet {
            return Err(ModelConfigError::CommKind);
        }
        if let Comm::Tarmac { key, value } = self.comm
            && (key == 0 || value == 0 || self.mlp_cell != MlpCell::Linear)
        {
            return Err(ModelConfigError::Tarmac);
        }
        if self.comm_rounds == 0
            || (self.comm_rounds > 1 && (self.comm.is_mean() || self.module == ModuleKind::Mlp))
        {
            return Err(ModelConfigError::Rounds);
        }
        if task.action_heads.is_empty()
            || task.action_heads.contains(&0)
            || task.input_dim == 0
            || task.n_slots == 0
        {
            return Err(ModelConfigError::Task);
        }
        Ok(ModelSpec {
            cfg: self.clone(),
            task: task.clone(),
        })
    }
}
