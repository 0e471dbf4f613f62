//! `nn`: tensors, reverse-mode autodiff, parameters and optimisers. Depends on nothing above it.

pub mod kernel;
mod lstm_cell;
pub mod optim;
pub mod params;
pub mod tape;
pub mod tensor;

pub use optim::{Adam, Optimizer, RmsProp, Sgd, clip_global_norm, global_norm};
pub use params::{ParamId, Params};
pub use tape::{AttentionWeights, CommGraph, Graph, Tape, Var};
pub use tensor::{Mat, gemm};

#[cfg(test)]
mod gradcheck;
