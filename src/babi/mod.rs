//! bAbI question answering (paper section 4.4, Appendix E): the data of a task as the model reads
//! it. A story's sentences become the agents; the question is what they must answer together.
//!
//! This folder depends on nothing else in the crate, like [`crate::envs`]: it parses the
//! standard file format ([`loader`]), builds the vocabulary and the train / validation / test
//! questions ([`data`]) and lays minibatches out for the model ([`batch`]).

pub mod batch;
pub mod data;
pub mod loader;

pub use batch::Batch;
pub use data::{BabiData, BabiDataConfig, EncodedQuestion, NIL, Vocab};
pub use loader::{BabiError, TaskFile, find_task, parse, read_task_file};
