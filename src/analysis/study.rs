//! What traffic-junction agents say: the paper's Section 4.3.1 analysis of recorded episodes.
//!
//! Every alive car at every step gives one [`Sample`]: its hidden state h (the final hop's) and
//! the communication vector c~ = C h it contributes to the others on the chosen hop
//! ([`crate::model::Controller::communication_vector`]), its cell, whether it braked, whether
//! another car of its episode braked at that step, and what the cars that heard it did. From
//! those: PCA of c~ and of h (Fig. 3 left/right), k-means clusters of c~ with where each was
//! emitted and how its listeners acted, the near-silent fractions, and per cell the mean norm of
//! c~ and the braking rate (Appendix D, Fig. 6).
//!
//! A message recorded at step t is heard at step t by the cars listed in their `hears` (for the
//! recurrent modules it was computed from h_{t-1}, arriving one step late as in the original
//! code, original-code §4.2); "what the listeners did next" is their action at that step.

use super::cluster::{ClusterChoice, Clustering, cluster};
use super::pca::{Points, Projection, pca};
use super::record::{AgentFrame, EpisodeRecord};
use serde::{Deserialize, Serialize};

/// A vector counts as near-silent when its norm is below this fraction of the largest norm of
/// its kind in the study (a fixed threshold, so that the paper's "most messages are silent"
/// becomes a share that can be measured; decisions §3).
pub const SILENT_FRACTION: f32 = 0.1;

/// Head-0 action value that means "brake" on the traffic junction.
pub const BRAKE: u32 = 1;

/// One alive car at one step. Short field names keep saved analyses small.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Episode index.
    #[serde(rename = "e")]
    pub episode: u32,
    #[serde(rename = "t")]
    pub t: u16,
    #[serde(rename = "s")]
    pub slot: u16,
    /// 1-indexed grid cell.
    #[serde(rename = "y")]
    pub row: i16,
    #[serde(rename = "x")]
    pub col: i16,
    #[serde(rename = "b")]
    pub braked: bool,
    /// Another car of the episode braked at this step.
    #[serde(rename = "ob")]
    pub other_braked: bool,
    /// Cars that heard this one at this step, and how many of them braked.
    #[serde(rename = "l")]
    pub listeners: u16,
    #[serde(rename = "lb")]
    pub listener_brakes: u16,
    #[serde(rename = "cn")]
    pub comm_norm: f32,
    #[serde(rename = "hn")]
    pub hidden_norm: f32,
    /// First three principal coordinates of c~ and of h.
    #[serde(rename = "cp")]
    pub comm: [f32; 3],
    #[serde(rename = "hp")]
    pub hidden: [f32; 3],
    #[serde(rename = "k")]
    pub cluster: u16,
    /// What the emitter did (combat: an index into [`Labels::acts`]); absent for traffic.
    #[serde(rename = "a", default, skip_serializing_if = "Option::is_none")]
    pub act: Option<u8>,
    /// The emitter's health (combat); absent for traffic.
    #[serde(rename = "h", default, skip_serializing_if = "Option::is_none")]
    pub health: Option<i8>,
}

/// A recorded agent's kind of action and health.
pub type EmitterLabel = fn(&AgentFrame) -> (u8, i8);

/// How a study reads a recorded agent: which action its braking fields count, and, for tasks
/// that label emitters further, what kind of action the emitter took and its health.
#[derive(Clone, Copy)]
pub struct Labels {
    /// The action counted by a sample's `b`, `ob`, `lb` and the braking maps (traffic: brake;
    /// combat: any shot).
    pub marked: fn(u32) -> bool,
    /// An emitter's kind of action (an index into `acts`) and health.
    pub emitter: Option<EmitterLabel>,
    /// Names of the kinds of action `emitter` returns.
    pub acts: &'static [&'static str],
}

fn is_brake(a: u32) -> bool {
    a == BRAKE
}

/// The traffic junction's reading: the braking action, no further labels.
pub const TRAFFIC_LABELS: Labels = Labels {
    marked: is_brake,
    emitter: None,
    acts: &[],
};

/// A grid cell and a count.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellCount {
    pub row: i16,
    pub col: i16,
    pub count: u32,
}

/// One cluster of communication vectors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClusterSummary {
    pub id: usize,
    pub size: usize,
    pub mean_norm: f32,
    /// Share of the cluster's vectors that are near-silent.
    pub silent_fraction: f32,
    /// Mean position on the first two comm PCA axes.
    pub centre: [f32; 2],
    /// Cells where the cluster was emitted, most frequent first.
    pub cells: Vec<CellCount>,
    /// How often the emitter itself braked.
    pub emitter_brake_rate: f32,
    /// How often another car of the episode braked at the same step.
    pub other_brake_rate: f32,
    /// Cells of the other cars that braked while this cluster was emitted, most frequent first.
    pub other_brake_cells: Vec<CellCount>,
    /// Listener-steps and the share of them that braked.
    pub listeners: u32,
    pub listener_brake_rate: f32,
}

/// Near-silent fractions of c~ and of h.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Silence {
    pub threshold: f32,
    pub comm_max_norm: f32,
    pub hidden_max_norm: f32,
    pub comm_silent_fraction: f32,
    pub hidden_silent_fraction: f32,
    /// Norm of the mean c~: a part every sender adds alike, which, like a bias, tells the
    /// listeners nothing about who sent it.
    pub comm_mean_norm: f32,
    /// The same fractions measured on the deviation from the mean vector (|x - mean| below 10%
    /// of the largest deviation): silence of the informative part.
    pub comm_centered_silent_fraction: f32,
    pub hidden_centered_silent_fraction: f32,
    /// 10th, 50th and 90th percentiles of |c~| and |h|, as fractions of their largest norm: the
    /// shape of the distribution the 10% threshold cuts.
    pub comm_norm_percentiles: [f32; 3],
    pub hidden_norm_percentiles: [f32; 3],
}

/// Per-cell maps, row-major over `rows x cols` (cell (y, x) at `(y-1) * cols + (x-1)`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeatMaps {
    pub rows: usize,
    pub cols: usize,
    /// Car-steps spent in the cell.
    pub visits: Vec<u32>,
    /// Mean norm of the c~ emitted there (None where no car was).
    pub mean_norm: Vec<Option<f32>>,
    /// Brakes in the cell.
    pub brakes: Vec<u32>,
}

impl HeatMaps {
    pub fn index(&self, row: i16, col: i16) -> Option<usize> {
        let (r, c) = (row as i64 - 1, col as i64 - 1);
        (r >= 0 && c >= 0 && (r as usize) < self.rows && (c as usize) < self.cols)
            .then(|| r as usize * self.cols + c as usize)
    }

    /// Braking rate of a cell (brakes / visits).
    pub fn brake_rate(&self, i: usize) -> Option<f32> {
        (self.visits[i] > 0).then(|| self.brakes[i] as f32 / self.visits[i] as f32)
    }
}

/// The analysis of one set of episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Study {
    pub label: String,
    pub n_max: usize,
    pub episodes: usize,
    /// Which message (hop) c~ is taken from.
    pub hop: usize,
    pub comm_pca: Projection,
    pub hidden_pca: Projection,
    pub clustering: Clustering,
    pub clusters: Vec<ClusterSummary>,
    pub silence: Silence,
    pub heat: HeatMaps,
    /// Share of all samples that braked.
    pub brake_rate: f32,
    /// Share of listener-steps that braked (the baseline for a cluster's listener rate).
    pub listener_brake_rate: f32,
    pub samples: Vec<Sample>,
}

/// How a study fits its projections and clusters.
pub enum Fit<'a> {
    /// Fit PCA and k-means on these samples.
    New { clusters: ClusterChoice, seed: u64 },
    /// Reuse another study's axes and centroids (the two-car probe is read on the main axes).
    Reuse(&'a Study),
}

/// Raw vectors gathered from episodes before fitting.
struct Gathered {
    comm: Points,
    hidden: Points,
    samples: Vec<Sample>,
    /// Cells of the other cars that braked, per sample.
    other_brake_cells: Vec<Vec<(i16, i16)>>,
}

/// Maps (hop, hidden state) to the outgoing communication vector, if the model has one.
type CommVectorFn<'a> = dyn Fn(usize, &[f32]) -> Option<Vec<f32>> + 'a;

fn norm(v: &[f32]) -> f32 {
    v.iter().map(|x| x * x).sum::<f32>().sqrt()
}

fn gather(
    records: &[EpisodeRecord],
    hop: usize,
    comm_vector: &CommVectorFn<'_>,
    labels: Labels,
) -> Result<Gathered, String> {
    let mut g = Gathered {
        comm: Points::new(0),
        hidden: Points::new(0),
        samples: Vec::new(),
        other_brake_cells: Vec::new(),
    };
    let mut dims: Option<(usize, usize)> = None;
    for (ei, rec) in records.iter().enumerate() {
        for f in &rec.frames {
            let braking: Vec<(usize, (i32, i32))> = f
                .agents
                .iter()
                .filter(|a| a.alive && a.action.first().is_some_and(|&x| (labels.marked)(x)))
                .filter_map(|a| a.pos.map(|p| (a.slot, p)))
                .collect();
            for a in f.agents.iter().filter(|a| a.alive) {
                let (Some(pos), Some(msg)) = (a.pos, a.messages.get(hop)) else {
                    continue;
                };
                let Some(c) = comm_vector(hop, msg) else {
                    continue;
                };
                match dims {
                    None => {
                        dims = Some((c.len(), a.hidden.len()));
                        g.comm = Points::new(c.len());
                        g.hidden = Points::new(a.hidden.len());
                    }
                    Some((dc, dh)) if dc != c.len() || dh != a.hidden.len() => {
                        return Err("vectors change dimension between steps".into());
                    }
                    _ => {}
                }
                g.comm.push(&c);
                g.hidden.push(&a.hidden);
                let marked = |b: &AgentFrame| b.action.first().is_some_and(|&x| (labels.marked)(x));
                let (act, health) = labels.emitter.map(|e| e(a)).unzip();
                let listeners: Vec<&AgentFrame> = f
                    .agents
                    .iter()
                    .filter(|b| b.alive && b.slot != a.slot && b.hears.contains(&a.slot))
                    .collect();
                let others: Vec<(i16, i16)> = braking
                    .iter()
                    .filter(|(s, _)| *s != a.slot)
                    .map(|(_, p)| (p.0 as i16, p.1 as i16))
                    .collect();
                g.samples.push(Sample {
                    episode: ei as u32,
                    t: f.t as u16,
                    slot: a.slot as u16,
                    row: pos.0 as i16,
                    col: pos.1 as i16,
                    braked: marked(a),
                    other_braked: !others.is_empty(),
                    listeners: listeners.len() as u16,
                    listener_brakes: listeners.iter().filter(|b| marked(b)).count() as u16,
                    comm_norm: norm(&c),
                    hidden_norm: norm(&a.hidden),
                    comm: [0.0; 3],
                    hidden: [0.0; 3],
                    cluster: 0,
                    act,
                    health,
                });
                g.other_brake_cells.push(others);
            }
        }
    }
    Ok(g)
}

fn top_cells(map: &std::collections::BTreeMap<(i16, i16), u32>, n: usize) -> Vec<CellCount> {
    let mut v: Vec<CellCount> = map
        .iter()
        .map(|(&(row, col), &count)| CellCount { row, col, count })
        .collect();
    v.sort_by(|a, b| {
        b.count
            .cmp(&a.count)
            .then((a.row, a.col).cmp(&(b.row, b.col)))
    });
    v.truncate(n);
    v
}

/// 10th, 50th, 90th percentiles of `v` divided by `max` (nearest rank).
fn percentiles(v: impl Iterator<Item = f32>, max: f32) -> [f32; 3] {
    let mut v: Vec<f32> = v.collect();
    if v.is_empty() || max <= 0.0 {
        return [0.0; 3];
    }
    v.sort_by(f32::total_cmp);
    let at = |q: f32| v[((q * (v.len() - 1) as f32).round() as usize).min(v.len() - 1)] / max;
    [at(0.1), at(0.5), at(0.9)].map(round4)
}

fn round4(x: f32) -> f32 {
    (x * 1e4).round() / 1e4
}

/// Analyse `records` (traffic episodes on a `rows x cols` grid), taking c~ from message `hop`
/// through `comm_vector(hop, recorded message)`.
pub fn build_study(
    label: &str,
    n_max: usize,
    records: &[EpisodeRecord],
    dims: (usize, usize),
    hop: usize,
    comm_vector: &CommVectorFn<'_>,
    fit: Fit<'_>,
) -> Result<Study, String> {
    build_study_with(
        TRAFFIC_LABELS,
        label,
        n_max,
        records,
        dims,
        hop,
        comm_vector,
        fit,
    )
}

/// [`build_study`] for any task: `labels` says which action the braking fields count and how
/// emitters are labelled (combat: [`crate::analysis::combat::COMBAT_LABELS`]).
#[allow(clippy::too_many_arguments)]
pub fn build_study_with(
    labels: Labels,
    label: &str,
    n_max: usize,
    records: &[EpisodeRecord],
    (rows, cols): (usize, usize),
    hop: usize,
    comm_vector: &CommVectorFn<'_>,
    fit: Fit<'_>,
) -> Result<Study, String> {
    let mut g = gather(records, hop, comm_vector, labels)?;
    if g.samples.is_empty() {
        return Err(format!(
            "{label}: no communication vectors in {} episode(s) (the model sends none on hop {hop}, or no car appeared)",
            records.len()
        ));
    }
    let (comm_pca, hidden_pca, clustering) = match fit {
        Fit::New { clusters, seed } => {
            let cp = pca(&g.comm, 3);
            let hp = pca(&g.hidden, 3);
            let cl = cluster(&g.comm, clusters, seed)?;
            (cp, hp, cl)
        }
        Fit::Reuse(main) => {
            if main.comm_pca.dims != g.comm.d || main.hidden_pca.dims != g.hidden.d {
                return Err(format!(
                    "{label}: vectors differ in size from the main study's"
                ));
            }
            let mut cl = main.clustering.clone();
            cl.labels = (0..g.comm.n)
                .map(|i| {
                    let row: Vec<f32> = g.comm.row(i).iter().map(|&x| x as f32).collect();
                    cl.assign(&row)
                })
                .collect();
            (main.comm_pca.clone(), main.hidden_pca.clone(), cl)
        }
    };
    let comm_max = g.samples.iter().map(|s| s.comm_norm).fold(0.0f32, f32::max);
    let hidden_max = g
        .samples
        .iter()
        .map(|s| s.hidden_norm)
        .fold(0.0f32, f32::max);
    let n = g.samples.len();
    for (i, s) in g.samples.iter_mut().enumerate() {
        let c: Vec<f32> = g.comm.row(i).iter().map(|&x| x as f32).collect();
        let h: Vec<f32> = g.hidden.row(i).iter().map(|&x| x as f32).collect();
        s.comm = comm_pca.project(&c).map(round4);
        s.hidden = hidden_pca.project(&h).map(round4);
        s.cluster = clustering.labels[i] as u16;
        s.comm_norm = round4(s.comm_norm);
        s.hidden_norm = round4(s.hidden_norm);
    }
    let silent = |v: f32, max: f32| v < SILENT_FRACTION * max;
    let centered_silent = |p: &Points, mean: &[f32]| -> f32 {
        let dev: Vec<f32> = (0..p.n)
            .map(|i| {
                p.row(i)
                    .iter()
                    .zip(mean)
                    .map(|(x, m)| (*x as f32 - m).powi(2))
                    .sum::<f32>()
                    .sqrt()
            })
            .collect();
        let max = dev.iter().copied().fold(0.0f32, f32::max);
        dev.iter().filter(|&&d| silent(d, max)).count() as f32 / p.n.max(1) as f32
    };
    let silence = Silence {
        threshold: SILENT_FRACTION,
        comm_max_norm: comm_max,
        hidden_max_norm: hidden_max,
        comm_silent_fraction: g
            .samples
            .iter()
            .filter(|s| silent(s.comm_norm, comm_max))
            .count() as f32
            / n as f32,
        hidden_silent_fraction: g
            .samples
            .iter()
            .filter(|s| silent(s.hidden_norm, hidden_max))
            .count() as f32
            / n as f32,
        comm_mean_norm: norm(&comm_pca.mean),
        comm_norm_percentiles: percentiles(g.samples.iter().map(|s| s.comm_norm), comm_max),
        hidden_norm_percentiles: percentiles(g.samples.iter().map(|s| s.hidden_norm), hidden_max),
        comm_centered_silent_fraction: centered_silent(&g.comm, &comm_pca.mean),
        hidden_centered_silent_fraction: centered_silent(&g.hidden, &hidden_pca.mean),
    };
    let mut clusters = Vec::new();
    for id in 0..clustering.k {
        let idx: Vec<usize> = (0..n)
            .filter(|&i| g.samples[i].cluster as usize == id)
            .collect();
        let size = idx.len();
        let mut cells = std::collections::BTreeMap::new();
        let mut other_cells = std::collections::BTreeMap::new();
        let (mut norm_sum, mut silent_n, mut eb, mut ob, mut lis, mut lb) =
            (0.0f64, 0usize, 0usize, 0usize, 0u32, 0u32);
        let (mut cx, mut cy) = (0.0f64, 0.0f64);
        for &i in &idx {
            let s = &g.samples[i];
            *cells.entry((s.row, s.col)).or_insert(0u32) += 1;
            for &c in &g.other_brake_cells[i] {
                *other_cells.entry(c).or_insert(0u32) += 1;
            }
            norm_sum += s.comm_norm as f64;
            silent_n += silent(s.comm_norm, comm_max) as usize;
            eb += s.braked as usize;
            ob += s.other_braked as usize;
            lis += s.listeners as u32;
            lb += s.listener_brakes as u32;
            cx += s.comm[0] as f64;
            cy += s.comm[1] as f64;
        }
        let per = |x: usize| {
            if size > 0 {
                x as f32 / size as f32
            } else {
                0.0
            }
        };
        clusters.push(ClusterSummary {
            id,
            size,
            mean_norm: if size > 0 {
                (norm_sum / size as f64) as f32
            } else {
                0.0
            },
            silent_fraction: per(silent_n),
            centre: if size > 0 {
                [(cx / size as f64) as f32, (cy / size as f64) as f32]
            } else {
                [0.0; 2]
            },
            cells: top_cells(&cells, 16),
            emitter_brake_rate: per(eb),
            other_brake_rate: per(ob),
            other_brake_cells: top_cells(&other_cells, 16),
            listeners: lis,
            listener_brake_rate: if lis > 0 { lb as f32 / lis as f32 } else { 0.0 },
        });
    }
    let mut heat = HeatMaps {
        rows,
        cols,
        visits: vec![0; rows * cols],
        mean_norm: vec![None; rows * cols],
        brakes: vec![0; rows * cols],
    };
    let mut sums = vec![0.0f64; rows * cols];
    for s in &g.samples {
        if let Some(i) = heat.index(s.row, s.col) {
            heat.visits[i] += 1;
            heat.brakes[i] += s.braked as u32;
            sums[i] += s.comm_norm as f64;
        }
    }
    for ((mean, &visits), sum) in heat.mean_norm.iter_mut().zip(&heat.visits).zip(&sums) {
        if visits > 0 {
            *mean = Some(round4((sum / visits as f64) as f32));
        }
    }
    let total_l: u32 = g.samples.iter().map(|s| s.listeners as u32).sum();
    let total_lb: u32 = g.samples.iter().map(|s| s.listener_brakes as u32).sum();
    Ok(Study {
        label: label.into(),
        n_max,
        episodes: records.len(),
        hop,
        comm_pca,
        hidden_pca,
        clustering,
        clusters,
        silence,
        heat,
        brake_rate: g.samples.iter().filter(|s| s.braked).count() as f32 / n as f32,
        listener_brake_rate: if total_l > 0 {
            total_lb as f32 / total_l as f32
        } else {
            0.0
        },
        samples: g.samples,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::record::{AgentFrame, Frame};

    fn agent(
        slot: usize,
        pos: (i32, i32),
        brake: bool,
        msg: Vec<f32>,
        hears: Vec<usize>,
    ) -> AgentFrame {
        AgentFrame {
            slot,
            alive: true,
            pos: Some(pos),
            label: String::new(),
            probs: vec![vec![0.5, 0.5]],
            action: vec![brake as u32],
            baseline: 0.0,
            hidden: vec![msg[0] + 1.0, msg[1] - 1.0, 0.5],
            messages: vec![msg],
            comm_norm: 0.0,
            hears,
            columns: Vec::new(),
            attention: Vec::new(),
            gate: None,
        }
    }

    fn frame(t: usize, agents: Vec<AgentFrame>) -> Frame {
        Frame {
            t,
            grid: vec![],
            styles: vec![],
            colors: vec![],
            rewards: vec![],
            agents,
            trace: None,
        }
    }

    /// Two cars over two steps; car 0 "talks" (norm 5) when it is at (2, 3) and car 1 brakes.
    fn episodes() -> Vec<EpisodeRecord> {
        let f0 = frame(
            0,
            vec![
                agent(0, (2, 3), false, vec![3.0, 4.0], vec![1]),
                agent(1, (4, 4), true, vec![0.0, 0.1], vec![0]),
            ],
        );
        let f1 = frame(
            1,
            vec![
                agent(0, (2, 4), false, vec![0.1, 0.0], vec![1]),
                agent(1, (4, 4), false, vec![0.0, 0.0], vec![0]),
            ],
        );
        vec![EpisodeRecord {
            eval_seed: 0,
            index: 0,
            success: true,
            total_reward: 0.0,
            frames: vec![f0, f1, frame(2, vec![])],
        }]
    }

    #[test]
    fn samples_clusters_and_maps_by_hand() {
        let recs = episodes();
        let minus_one = |_: usize, m: &[f32]| Some(m.to_vec());
        let st = build_study(
            "t",
            2,
            &recs,
            (5, 5),
            0,
            &minus_one,
            Fit::New {
                clusters: ClusterChoice::Fixed { k: 2 },
                seed: 0,
            },
        )
        .unwrap();
        assert_eq!(st.samples.len(), 4);
        let loud = &st.samples[0];
        assert_eq!((loud.row, loud.col, loud.comm_norm), (2, 3, 5.0));
        assert!(loud.other_braked && !loud.braked);
        assert_eq!((loud.listeners, loud.listener_brakes), (1, 1));
        // Three of four messages are below 10% of the largest norm (5): 0.1, 0.1, 0.
        assert!((st.silence.comm_silent_fraction - 0.75).abs() < 1e-6);
        assert_eq!(st.silence.hidden_silent_fraction, 0.0);
        // Norms 5, 0.1, 0.1, 0 over the largest (5): nearest-rank 10/50/90th percentiles.
        assert_eq!(st.silence.comm_norm_percentiles, [0.0, 0.02, 1.0]);
        // The loud message has a cluster to itself, emitted at (2, 3), heard by a braking car
        // whose cell is recorded.
        let c = &st.clusters[loud.cluster as usize];
        assert_eq!(c.size, 1);
        assert_eq!(
            c.cells,
            vec![CellCount {
                row: 2,
                col: 3,
                count: 1
            }]
        );
        assert_eq!(
            c.other_brake_cells,
            vec![CellCount {
                row: 4,
                col: 4,
                count: 1
            }]
        );
        assert_eq!(c.listener_brake_rate, 1.0);
        let quiet = &st.clusters[1 - loud.cluster as usize];
        assert_eq!((quiet.size, quiet.listener_brake_rate), (3, 0.0));
        // Heat maps: (4, 4) visited twice, braked once; mean norm of (2, 3) is 5.
        let i = st.heat.index(4, 4).unwrap();
        assert_eq!((st.heat.visits[i], st.heat.brakes[i]), (2, 1));
        assert_eq!(st.heat.brake_rate(i), Some(0.5));
        assert_eq!(st.heat.mean_norm[st.heat.index(2, 3).unwrap()], Some(5.0));
        assert_eq!(st.heat.mean_norm[0], None);
        assert_eq!(st.brake_rate, 0.25);
        // The probe path reuses axes and centroids.
        let again = build_study("p", 2, &recs, (5, 5), 0, &minus_one, Fit::Reuse(&st)).unwrap();
        assert_eq!(again.samples, st.samples);
        // No messages on hop 1: a clear error.
        let err = build_study("t", 2, &recs, (5, 5), 1, &minus_one, Fit::Reuse(&st)).unwrap_err();
        assert!(err.contains("no communication vectors"), "{err}");
    }
}
