//! Reproduction: the paper's tables regenerated from run records.
//!
//! A table ([`tables`]) is a list of cells, each a preset trained for a number of seeds. The
//! runs live in a records folder (`docs/results/runs/` by default) in the layout of every saved
//! run; [`runner`] brings each to its end through the training session and records its final
//! evaluation there; [`records`] finds a cell's runs by their configuration; [`report`] turns
//! them into the table's Markdown, the same bytes for the same records. [`plan`] writes the runs
//! of a table as a sweep plan, one run per line, for job arrays on other machines, and
//! [`export`] hands a run's history to other tools (CSV, JSON Lines, marl-eval, TensorBoard).

pub mod babi;
pub mod export;
pub mod plan;
pub mod records;
pub mod report;
pub mod runner;
pub mod stats;
pub mod tables;

use crate::runs::RunError;
use crate::session::SessionError;
use crate::train::config::ConfigError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ReproError {
    #[error("unknown table `{table}`; available: {available}")]
    UnknownTable { table: String, available: String },
    #[error("{table} has no cell `{cell}`; its cells: {available}")]
    UnknownCell {
        table: String,
        cell: String,
        available: String,
    },
    #[error(
        "{preset} seed {seed} needs the bAbI data to be trained or evaluated: give --babi-dir DIR \
         or set COMMNET_BABI_DIR (the folder of the bAbI v1.2 tarball, docs/babi.md)"
    )]
    NoBabiData { preset: String, seed: u64 },
    #[error("plan line {line}: {detail}")]
    Plan { line: usize, detail: String },
    #[error("run {run}: {detail}")]
    Record { run: String, detail: String },
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Session(#[from] SessionError),
}
