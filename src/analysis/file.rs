//! Saved analyses: `saved_runs/<run>/analysis/analysis.json` and its CSV tables.
//!
//! # Format (version 2)
//! One JSON document, written atomically:
//! `{"format_version": 2, "run", "task", "model", "created_unix", "settings", "traffic", "levers",
//! "combat", "listening"}`.
//! - `settings`: episodes, evaluation seed, curriculum hardness, hop, cluster choice, probe
//!   episodes, the analysis seed.
//! - `traffic` (traffic runs): `layout` (one string per grid row, one character per cell:
//!   `#` road, `s` source, `b` block, `.` empty), `main` (the run's own N_max) and `probe`
//!   (the paper's two-car probe, read on the main study's axes and clusters), each a
//!   [`Study`]: PCA of c~ and of h (variance, ratio of the total, mean and axes), the
//!   clustering (k, silhouettes, centroids), per-cluster summaries, silent fractions, per-cell
//!   maps and every sample with short keys (`e` episode, `t` step, `s` slot, `y`/`x` cell,
//!   `b` braked, `ob` another car braked, `l`/`lb` listeners and how many braked, `cn`/`hn`
//!   norms of c~ and h, `cp`/`hp` their first three principal coordinates, `k` cluster).
//! - `levers` (lever runs): a [`LeverStudy`]: the PCA of the concatenated hidden states, the
//!   Spearman correlations of each coordinate with the ID and with the in-game rank, samples.
//! - `listening` (models with targeted attention or a communication gate, on a map): a
//!   [`ListeningMaps`]: per cell, the mean attention an agent there receives (one map per
//!   round) and the gate's open rate, each a mean and its sample count per cell.
//!
//! Version 1 is version 2 without `listening`, and reads as such.
//!
//! The CSV files beside it hold the same tables for other tools: `samples.csv`,
//! `probe_samples.csv`, `clusters.csv`, `cells.csv`, `pca.csv`, `levers.csv`.

use super::cluster::ClusterChoice;
use super::combat::CombatAnalysis;
use super::levers::LeverStudy;
use super::listening::ListeningMaps;
use super::study::Study;
use crate::runs::atomic_write;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub const ANALYSIS_FORMAT_VERSION: u32 = 2;
/// The oldest format this build reads (version 1 lacks only `listening`).
pub const ANALYSIS_OLDEST_FORMAT: u32 = 1;
pub const ANALYSIS_DIR: &str = "analysis";
pub const ANALYSIS_FILE: &str = "analysis.json";

#[derive(thiserror::Error, Debug)]
pub enum AnalysisError {
    #[error("{}: not found (run `commnet analyze RUN` to create it)", path.display())]
    NotFound { path: PathBuf },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: corrupt: {detail}", path.display())]
    Corrupt { path: PathBuf, detail: String },
    #[error(
        "{}: written by a newer format (version {found}); this build reads up to {ANALYSIS_FORMAT_VERSION}",
        path.display()
    )]
    NewerFormat { path: PathBuf, found: u32 },
    #[error("{}: written by format version {found}, which this build no longer reads; re-run `commnet analyze`", path.display())]
    OlderFormat { path: PathBuf, found: u32 },
    #[error("analysis: {0}")]
    Compute(String),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AnalysisSettings {
    pub episodes: usize,
    pub eval_seed: u64,
    pub hardness: f64,
    pub hop: usize,
    pub clusters: ClusterChoice,
    pub probe_episodes: usize,
    pub seed: u64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrafficAnalysis {
    pub layout: Vec<String>,
    pub main: Study,
    pub probe: Option<Study>,
    /// Why there is no probe, when there is none.
    pub probe_note: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AnalysisFile {
    pub format_version: u32,
    pub run: String,
    pub task: String,
    /// A one-line description of the model ("comm_net mlp, hidden 50, 3 hops").
    pub model: String,
    pub created_unix: u64,
    pub settings: AnalysisSettings,
    pub traffic: Option<TrafficAnalysis>,
    pub levers: Option<LeverStudy>,
    /// Combat runs: the study with combat's labels and its tables.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub combat: Option<CombatAnalysis>,
    /// Where agents listen and speak (attention received, gate open rate per cell).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub listening: Option<ListeningMaps>,
}

/// Where a run's analysis lives.
pub fn analysis_path(run_dir: &Path) -> PathBuf {
    run_dir.join(ANALYSIS_DIR).join(ANALYSIS_FILE)
}

impl AnalysisFile {
    /// Read and check a saved analysis; every failure names the file.
    pub fn load(path: &Path) -> Result<AnalysisFile, AnalysisError> {
        let bytes = std::fs::read(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                AnalysisError::NotFound { path: path.into() }
            } else {
                AnalysisError::Io {
                    path: path.into(),
                    source: e,
                }
            }
        })?;
        let corrupt = |detail: String| AnalysisError::Corrupt {
            path: path.into(),
            detail,
        };
        let v: serde_json::Value =
            serde_json::from_slice(&bytes).map_err(|e| corrupt(format!("not JSON: {e}")))?;
        let found = v
            .get("format_version")
            .and_then(|x| x.as_u64())
            .ok_or_else(|| corrupt("no `format_version`".into()))? as u32;
        if found > ANALYSIS_FORMAT_VERSION {
            return Err(AnalysisError::NewerFormat {
                path: path.into(),
                found,
            });
        }
        if found < ANALYSIS_OLDEST_FORMAT {
            return Err(AnalysisError::OlderFormat {
                path: path.into(),
                found,
            });
        }
        let mut f: AnalysisFile = serde_json::from_value(v).map_err(|e| corrupt(e.to_string()))?;
        f.check().map_err(corrupt)?;
        f.format_version = ANALYSIS_FORMAT_VERSION;
        Ok(f)
    }

    /// Internal consistency the views rely on (indices in range).
    fn check(&self) -> Result<(), String> {
        let studies = self
            .traffic
            .iter()
            .flat_map(|t| std::iter::once(&t.main).chain(&t.probe))
            .chain(self.combat.as_ref().map(|c| &c.main));
        for st in studies {
            let cells = st.heat.rows * st.heat.cols;
            if st.heat.visits.len() != cells
                || st.heat.brakes.len() != cells
                || st.heat.mean_norm.len() != cells
            {
                return Err(format!(
                    "{}: cell maps do not match {}x{}",
                    st.label, st.heat.rows, st.heat.cols
                ));
            }
            if st.clusters.len() != st.clustering.k {
                return Err(format!(
                    "{}: {} cluster summaries for k = {}",
                    st.label,
                    st.clusters.len(),
                    st.clustering.k
                ));
            }
            if let Some(s) = st
                .samples
                .iter()
                .find(|s| s.cluster as usize >= st.clustering.k)
            {
                return Err(format!(
                    "{}: sample in cluster {} of {}",
                    st.label, s.cluster, st.clustering.k
                ));
            }
        }
        if let Some(l) = &self.listening {
            let cells = l.rows * l.cols;
            let maps = l.attention.iter().chain(&l.gate_open);
            if maps
                .into_iter()
                .any(|m| m.mean.len() != cells || m.samples.len() != cells)
            {
                return Err(format!("listening maps do not match {}x{}", l.rows, l.cols));
            }
        }
        if self.traffic.is_none() && self.levers.is_none() && self.combat.is_none() {
            return Err("neither a traffic, a lever nor a combat analysis".into());
        }
        Ok(())
    }

    /// Write the JSON document and the CSV tables into `dir` (atomically, file by file).
    pub fn save(&self, dir: &Path) -> Result<PathBuf, AnalysisError> {
        std::fs::create_dir_all(dir).map_err(|e| AnalysisError::Io {
            path: dir.into(),
            source: e,
        })?;
        let path = dir.join(ANALYSIS_FILE);
        let mut bytes =
            serde_json::to_vec(self).map_err(|e| AnalysisError::Compute(e.to_string()))?;
        bytes.push(b'\n');
        let write = |name: &str, text: &str| -> Result<(), AnalysisError> {
            let p = dir.join(name);
            atomic_write(&p, text.as_bytes()).map_err(|e| AnalysisError::Io {
                path: p,
                source: std::io::Error::other(e.to_string()),
            })
        };
        for (name, text) in self.csv_tables() {
            write(&name, &text)?;
        }
        atomic_write(&path, &bytes).map_err(|e| AnalysisError::Io {
            path: path.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
        Ok(path)
    }

    /// `(file name, contents)` of every CSV table.
    pub fn csv_tables(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut pca_csv = String::from("study,space,component,variance,ratio_of_total,method\n");
        if let Some(t) = &self.traffic {
            let mut clusters = String::from(
                "study,cluster,size,mean_norm,silent_fraction,centre_pc1,centre_pc2,emitter_brake_rate,other_brake_rate,listeners,listener_brake_rate,top_cells\n",
            );
            let mut cells = String::from("study,row,col,visits,mean_comm_norm,brakes,brake_rate\n");
            for (st, file) in std::iter::once((&t.main, "samples.csv"))
                .chain(t.probe.as_ref().map(|p| (p, "probe_samples.csv")))
            {
                let mut s = String::from(
                    "episode,t,slot,row,col,braked,other_braked,listeners,listener_brakes,comm_norm,hidden_norm,comm_pc1,comm_pc2,comm_pc3,hidden_pc1,hidden_pc2,hidden_pc3,cluster\n",
                );
                for x in &st.samples {
                    let _ = writeln!(
                        s,
                        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                        x.episode,
                        x.t,
                        x.slot,
                        x.row,
                        x.col,
                        x.braked as u8,
                        x.other_braked as u8,
                        x.listeners,
                        x.listener_brakes,
                        x.comm_norm,
                        x.hidden_norm,
                        x.comm[0],
                        x.comm[1],
                        x.comm[2],
                        x.hidden[0],
                        x.hidden[1],
                        x.hidden[2],
                        x.cluster
                    );
                }
                out.push((file.to_string(), s));
                for c in &st.clusters {
                    let top: Vec<String> = c
                        .cells
                        .iter()
                        .take(5)
                        .map(|cc| format!("({} {})x{}", cc.row, cc.col, cc.count))
                        .collect();
                    let _ = writeln!(
                        clusters,
                        "{},{},{},{},{},{},{},{},{},{},{},{}",
                        st.label,
                        c.id,
                        c.size,
                        c.mean_norm,
                        c.silent_fraction,
                        c.centre[0],
                        c.centre[1],
                        c.emitter_brake_rate,
                        c.other_brake_rate,
                        c.listeners,
                        c.listener_brake_rate,
                        top.join(" ")
                    );
                }
                let h = &st.heat;
                for r in 0..h.rows {
                    for c in 0..h.cols {
                        let i = r * h.cols + c;
                        if h.visits[i] == 0 {
                            continue;
                        }
                        let _ = writeln!(
                            cells,
                            "{},{},{},{},{},{},{}",
                            st.label,
                            r + 1,
                            c + 1,
                            h.visits[i],
                            h.mean_norm[i].unwrap_or(0.0),
                            h.brakes[i],
                            h.brake_rate(i).unwrap_or(0.0)
                        );
                    }
                }
                for (space, p) in [("comm", &st.comm_pca), ("hidden", &st.hidden_pca)] {
                    for (i, (v, r)) in p
                        .explained_variance
                        .iter()
                        .zip(&p.explained_ratio)
                        .enumerate()
                    {
                        let _ = writeln!(
                            pca_csv,
                            "{},{space},{},{v},{r},{:?}",
                            st.label,
                            i + 1,
                            p.method
                        );
                    }
                }
            }
            out.push(("clusters.csv".into(), clusters));
            out.push(("cells.csv".into(), cells));
        }
        if let Some(l) = &self.levers {
            let mut s = String::from("game,slot,id,rank,action,pc1,pc2,pc3\n");
            for x in &l.samples {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{},{},{}",
                    x.game, x.slot, x.id, x.rank, x.action, x.coords[0], x.coords[1], x.coords[2]
                );
            }
            out.push(("levers.csv".into(), s));
            for (i, (v, r)) in l
                .pca
                .explained_variance
                .iter()
                .zip(&l.pca.explained_ratio)
                .enumerate()
            {
                let _ = writeln!(
                    pca_csv,
                    "levers,hidden,{},{v},{r},{:?}",
                    i + 1,
                    l.pca.method
                );
            }
        }
        if let Some(c) = &self.combat {
            let mut s = String::from(
                "episode,t,slot,row,col,act,health,shot,comm_norm,hidden_norm,comm_pc1,comm_pc2,comm_pc3,hidden_pc1,hidden_pc2,hidden_pc3,cluster\n",
            );
            for x in &c.main.samples {
                let act = x.act.and_then(|a| super::combat::ACTS.get(a as usize));
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    x.episode,
                    x.t,
                    x.slot,
                    x.row,
                    x.col,
                    act.copied().unwrap_or(""),
                    x.health.unwrap_or(0),
                    x.braked as u8,
                    x.comm_norm,
                    x.hidden_norm,
                    x.comm[0],
                    x.comm[1],
                    x.comm[2],
                    x.hidden[0],
                    x.hidden[1],
                    x.hidden[2],
                    x.cluster
                );
            }
            out.push(("combat_samples.csv".into(), s));
            let mut t = String::from(
                "table,group,samples,share,mean_comm_norm,mean_hidden_norm,comm_pc1,comm_pc2,hidden_pc1,hidden_pc2,shoot_rate,per_cluster\n",
            );
            for (table, rows) in [("act", &c.by_act), ("health", &c.by_health)] {
                for r in rows {
                    let per: Vec<String> = r.per_cluster.iter().map(|n| n.to_string()).collect();
                    let _ = writeln!(
                        t,
                        "{table},{},{},{},{},{},{},{},{},{},{},{}",
                        r.group,
                        r.samples,
                        r.share,
                        r.mean_comm_norm,
                        r.mean_hidden_norm,
                        r.comm_centre[0],
                        r.comm_centre[1],
                        r.hidden_centre[0],
                        r.hidden_centre[1],
                        r.shoot_rate,
                        per.join(" ")
                    );
                }
            }
            out.push(("combat_groups.csv".into(), t));
            for (space, p) in [("comm", &c.main.comm_pca), ("hidden", &c.main.hidden_pca)] {
                for (i, (v, r)) in p
                    .explained_variance
                    .iter()
                    .zip(&p.explained_ratio)
                    .enumerate()
                {
                    let _ = writeln!(
                        pca_csv,
                        "{},{space},{},{v},{r},{:?}",
                        c.main.label,
                        i + 1,
                        p.method
                    );
                }
            }
        }
        out.push(("pca.csv".into(), pca_csv));
        out
    }
}
