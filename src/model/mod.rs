//! `model`: the controllers Phi of the paper, built on [`crate::nn`].
//!
//! CommNet (Eq. 1-4: broadcast or local communication, skip connections, K hops or temporal
//! recurrence with MLP, RNN or LSTM modules) and the baselines of section 4.1; beside the mean,
//! targeted attention and a learned communication gate (docs/beyond-comm.md).

pub mod babi;
pub mod config;
pub mod controller;

pub use config::{
    Comm, GateMode, MlpCell, ModelConfig, ModelConfigError, ModelKind, ModelSpec, ModuleKind,
    Nonlin, TaskShape,
};
pub use controller::{Carry, Controller, Scratch, StepBatch, StepOutput, WordChoice};

#[cfg(test)]
mod comm_tests;
#[cfg(test)]
mod tests;
