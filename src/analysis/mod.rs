//! `analysis`: recording what agents see, say and do, and the paper's interpretation analysis
//! (Section 4.3.1, Appendices B and D): PCA and clusters of communication vectors and hidden
//! states, the two-car probe, per-cell maps, the lever ID ordering; saved with the run.

pub mod cluster;
pub mod combat;
pub mod file;
pub mod levers;
pub mod listening;
pub mod pca;
pub mod plots;
pub mod record;
pub mod run;
pub mod story;
pub mod study;
pub mod summary;

pub use file::{AnalysisError, AnalysisFile, analysis_path};
pub use run::{AnalyzeOptions, analyze};
