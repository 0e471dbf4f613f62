//! Where agents listen and speak (docs/beyond-comm.md): per map cell, the mean attention an
//! agent standing there receives from the others (targeted attention), and the rate at which
//! agents standing there open their communication gate.
//!
//! Both are read off the recorded episodes ([`AgentFrame::attention`], [`AgentFrame::gate`]),
//! which hold what the rollout itself computed; nothing is recomputed here.
//!
//! - **Attention received**, round r: over every alive receiver i and every other agent j in
//!   its softmax at round r, the weight a_ij, credited to j's cell; the cell's value is the mean
//!   of those weights. A receiver's weight on itself is left out (it is always in its own
//!   softmax, docs/beyond-comm.md). With n agents heard a uniform listener gives 1 / (n + 1).
//! - **Gate open rate**: over every alive agent-step in the cell, the share that drew an open
//!   gate (what `gate_open` in `metrics.jsonl` counts over the whole map).

use super::record::{AgentFrame, EpisodeRecord};
use serde::{Deserialize, Serialize};

/// One mean per cell of a `rows x cols` map (row-major), with how many values made it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellMeans {
    /// The mean per cell; `None` where no value fell.
    pub mean: Vec<Option<f32>>,
    pub samples: Vec<u32>,
}

impl CellMeans {
    fn new(cells: usize) -> CellMeans {
        CellMeans {
            mean: vec![None; cells],
            samples: vec![0; cells],
        }
    }
}

/// The listening maps of a set of episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ListeningMaps {
    pub rows: usize,
    pub cols: usize,
    /// Mean attention received per cell, one map per round (empty without attention).
    pub attention: Vec<CellMeans>,
    /// Gate open rate per cell (absent without a gate).
    pub gate_open: Option<CellMeans>,
}

/// Index of a recorded position (1-based row and column, as the study's heat maps read it)
/// in a `rows x cols` map.
pub fn cell_index(rows: usize, cols: usize, pos: (i32, i32)) -> Option<usize> {
    let (r, c) = (pos.0 as i64 - 1, pos.1 as i64 - 1);
    (r >= 0 && c >= 0 && (r as usize) < rows && (c as usize) < cols)
        .then(|| r as usize * cols + c as usize)
}

/// Running sums per cell.
struct Sums {
    sum: Vec<f64>,
    n: Vec<u32>,
}

impl Sums {
    fn new(cells: usize) -> Sums {
        Sums {
            sum: vec![0.0; cells],
            n: vec![0; cells],
        }
    }

    fn add(&mut self, i: usize, x: f64) {
        self.sum[i] += x;
        self.n[i] += 1;
    }

    fn means(&self) -> CellMeans {
        let mut out = CellMeans::new(self.sum.len());
        for (i, (&s, &n)) in self.sum.iter().zip(&self.n).enumerate() {
            if n > 0 {
                out.mean[i] = Some((s / n as f64) as f32);
                out.samples[i] = n;
            }
        }
        out
    }
}

/// The maps of `recs` on a `(rows, cols)` map; `None` when the model neither attends nor has
/// a gate (nothing to map).
pub fn listening_maps(
    recs: &[EpisodeRecord],
    (rows, cols): (usize, usize),
) -> Option<ListeningMaps> {
    let agents = || recs.iter().flat_map(|r| &r.frames).flat_map(|f| &f.agents);
    let rounds = agents().map(|a| a.attention.len()).max().unwrap_or(0);
    let gated = agents().any(|a| a.gate.is_some());
    if rounds == 0 && !gated {
        return None;
    }
    let cells = rows * cols;
    let mut att: Vec<Sums> = (0..rounds).map(|_| Sums::new(cells)).collect();
    let mut gate = Sums::new(cells);
    for f in recs.iter().flat_map(|r| &r.frames) {
        let at = |slot: usize| -> Option<usize> {
            let a: &AgentFrame = f.agents.iter().find(|a| a.slot == slot && a.alive)?;
            cell_index(rows, cols, a.pos?)
        };
        for a in f.agents.iter().filter(|a| a.alive) {
            if let (Some(open), Some(i)) = (a.gate, a.pos.and_then(|p| cell_index(rows, cols, p))) {
                gate.add(i, open as u8 as f64);
            }
            for (round, weights) in a.attention.iter().enumerate() {
                for &(s, w) in weights.iter().filter(|(s, _)| *s != a.slot) {
                    if let Some(i) = at(s) {
                        att[round].add(i, w as f64);
                    }
                }
            }
        }
    }
    Some(ListeningMaps {
        rows,
        cols,
        attention: att.iter().map(Sums::means).collect(),
        gate_open: gated.then(|| gate.means()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::record::Frame;

    fn agent(slot: usize, pos: (i32, i32), att: Vec<(usize, f32)>, gate: bool) -> AgentFrame {
        AgentFrame {
            slot,
            alive: true,
            pos: Some(pos),
            label: String::new(),
            probs: vec![],
            action: vec![0],
            baseline: 0.0,
            hidden: vec![],
            messages: vec![],
            comm_norm: 0.0,
            hears: vec![],
            columns: vec![],
            attention: vec![att],
            gate: Some(gate),
        }
    }

    /// Two steps of two agents on a 2 x 3 map: the weights others give an agent land in its
    /// cell, self-weights nowhere; the gate rate is the share of open draws in the cell.
    #[test]
    fn weights_land_in_the_cell_of_the_agent_attended_to() {
        let frame = |t, w0: f32, w1: f32, g0, g1| Frame {
            t,
            grid: vec![],
            styles: vec![],
            colors: vec![],
            rewards: vec![],
            agents: vec![
                agent(0, (1, 1), vec![(0, 1.0 - w0), (1, w0)], g0),
                agent(1, (2, 3), vec![(1, 1.0 - w1), (0, w1)], g1),
            ],
            trace: None,
        };
        let rec = EpisodeRecord {
            eval_seed: 0,
            index: 0,
            success: true,
            total_reward: 0.0,
            frames: vec![
                frame(0, 0.2, 0.6, true, false),
                frame(1, 0.4, 0.8, true, true),
            ],
        };
        let m = listening_maps(&[rec], (2, 3)).expect("maps");
        assert_eq!(m.attention.len(), 1);
        let a = &m.attention[0];
        // Agent 0 sits in (1, 1) = cell 0 and receives agent 1's weights 0.6 and 0.8.
        assert!((a.mean[0].unwrap() - 0.7).abs() < 1e-6);
        assert_eq!(a.samples[0], 2);
        // Agent 1 sits in (2, 3) = cell 5 and receives 0.2 and 0.4.
        assert!((a.mean[5].unwrap() - 0.3).abs() < 1e-6);
        assert_eq!(a.mean.iter().flatten().count(), 2);
        let g = m.gate_open.expect("gate map");
        assert_eq!(g.mean[0], Some(1.0));
        assert_eq!(g.mean[5], Some(0.5));
        assert_eq!(g.samples[5], 2);
    }

    #[test]
    fn a_model_that_neither_attends_nor_gates_has_no_maps() {
        let mut a = agent(0, (1, 1), vec![], false);
        a.attention.clear();
        a.gate = None;
        let rec = EpisodeRecord {
            eval_seed: 0,
            index: 0,
            success: true,
            total_reward: 0.0,
            frames: vec![Frame {
                t: 0,
                grid: vec![],
                styles: vec![],
                colors: vec![],
                rewards: vec![],
                agents: vec![a],
                trace: None,
            }],
        };
        assert_eq!(listening_maps(&[rec], (1, 1)), None);
    }
}
