//! CommNet Workbench: the CommNet model family (Sukhbaatar, Szlam & Fergus, NIPS 2016), its
//! tasks and trainers, and a terminal workbench to watch and dissect them.
//!
//! Dependencies run one way: [`nn`] <- [`model`] <- [`train`]; [`envs`] depends on nothing above.

pub mod analysis;
pub mod babi;
pub mod envs;
pub mod model;
pub mod nn;
pub mod repro;
pub mod runs;
pub mod session;
pub mod train;
pub mod tui;
