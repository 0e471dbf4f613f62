//! The communication gate in a rollout (`model.gate`, docs/beyond-comm.md): each alive agent
//! draws, with its episode's stream, whether its gate is open from the controller's gate
//! head; the choice governs the next step's exchange, whose graph drops the senders with a
//! closed gate (and, in the silent mode, their listening too). The drawn actions are scored by
//! REINFORCE with the policy's baseline (Eq. 6) in `loss`.
//!
//! Before an agent has chosen (the first step of an episode) its gate is closed, as the IC3Net
//! code starts every episode with the communication actions at zero.

use super::{ShardStats, StepColumns, sample_log_probs};
use crate::model::{Controller, GateMode, StepOutput};
use crate::nn::{CommGraph, Graph};
use rand::rngs::SmallRng;

/// Statistics of models without a gate are saved as before: without the gate's counts.
pub(super) fn is_zero(x: &u64) -> bool {
    *x == 0
}

/// One rollout's gate: the open flag of every slot, the drawn actions and this step's gated
/// graph. Inert (and empty) for models without a gate.
#[derive(Default)]
pub(super) struct Gates {
    mode: Option<GateMode>,
    j_slots: usize,
    /// Per slot (e * J + j): the gate its agent chose at the previous step.
    open: Vec<bool>,
    /// Per column, over all steps: the drawn action (1 = open), 0 for dead columns.
    actions: Vec<u32>,
    graph: CommGraph,
}

impl Gates {
    /// Start a batch of episodes: every gate closed.
    pub(super) fn reset(&mut self, model: &Controller, n_ep: usize, j_slots: usize) {
        self.mode = model.spec.cfg.gate;
        self.j_slots = j_slots;
        self.open.clear();
        self.open.resize(n_ep * j_slots, false);
        self.actions.clear();
    }

    /// The actions drawn for columns `a..b` (over all steps).
    pub(super) fn actions(&self, a: usize, b: usize) -> &[u32] {
        &self.actions[a..b]
    }

    /// The actions drawn for columns `a..b`, `None` for a model without a gate.
    pub(super) fn drawn(&self, a: usize, b: usize) -> Option<&[u32]> {
        self.mode.map(|_| &self.actions[a..b])
    }

    fn is_open(&self, ep: u32, slot: u32) -> bool {
        self.open[ep as usize * self.j_slots + slot as usize]
    }

    /// Build this step's gated copy of `heard` (over this step's columns `col_ep`,
    /// `col_slot`): a sender whose gate is closed is dropped, weights kept (the mean's
    /// 1/(J - 1) still counts the alive agents, as the IC3Net code's average does).
    pub(super) fn gate_graph(&mut self, heard: &CommGraph, col_ep: &[u32], col_slot: &[u32]) {
        let Some(mode) = self.mode else {
            return;
        };
        let mut out = std::mem::take(&mut self.graph);
        out.clear();
        let (offs, snd, wts) = (heard.offsets(), heard.senders(), heard.weights());
        for r in 0..heard.n_receivers() {
            let hears = mode == GateMode::Speak || self.is_open(col_ep[r], col_slot[r]);
            for e in offs[r] as usize..offs[r + 1] as usize {
                let s = snd[e] as usize;
                if hears && self.is_open(col_ep[s], col_slot[s]) {
                    out.push_sender(s, wts[e]);
                }
            }
            out.finish_receiver(false);
        }
        self.graph = out;
    }

    /// The graph the controller hears this step: the gated one for a model with a gate.
    pub(super) fn heard<'a>(&'a self, heard: &'a CommGraph) -> &'a CommGraph {
        if self.mode.is_some() {
            &self.graph
        } else {
            heard
        }
    }

    /// Step 2 for the gate: each alive column draws its gate (the most probable one when
    /// `greedy`) with its episode's stream, after its actions; the slot's flag takes it for the
    /// next step and the open rate is counted.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn sample(
        &mut self,
        g: &Graph<'_>,
        out: &StepOutput,
        cols: &StepColumns,
        col_ep: &[u32],
        rngs: &mut [SmallRng],
        greedy: bool,
        stats: &mut ShardStats,
    ) {
        let Some(lp) = out.gate else {
            return;
        };
        let m = g.value(lp);
        for (c, (&e, &j)) in col_ep.iter().zip(&cols.slots).enumerate() {
            let k = e as usize * self.j_slots + j as usize;
            let a = if !cols.alive[c] {
                0
            } else if greedy {
                super::argmax(&m.as_slice()[2 * c..2 * c + 2])
            } else {
                sample_log_probs(&mut rngs[e as usize], &m.as_slice()[2 * c..2 * c + 2])
            };
            if cols.alive[c] {
                stats.gate_steps += 1;
                stats.gate_open += a as u64;
            }
            self.open[k] = a == 1;
            self.actions.push(a as u32);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn senders(g: &CommGraph, r: usize) -> Vec<(u32, f32)> {
        let (a, b) = (g.offsets()[r] as usize, g.offsets()[r + 1] as usize);
        g.senders()[a..b]
            .iter()
            .copied()
            .zip(g.weights()[a..b].iter().copied())
            .collect()
    }

    /// Agent 1's gate is closed: nobody hears it; in the silent mode it hears nobody either.
    /// The mean's weights stay those of the alive agents (1/2 of three).
    #[test]
    fn a_closed_gate_drops_the_sender_and_in_the_silent_mode_the_listener() {
        let mut heard = CommGraph::default();
        heard.broadcast(std::slice::from_ref(&(0..3)), &[true; 3]);
        let (col_ep, col_slot) = ([0u32; 3], [0u32, 1, 2]);
        for (mode, hears_1) in [
            (GateMode::Speak, vec![(0, 0.5), (2, 0.5)]),
            (GateMode::Silent, vec![]),
        ] {
            let mut gates = Gates {
                mode: Some(mode),
                j_slots: 3,
                open: vec![true, false, true],
                ..Gates::default()
            };
            gates.gate_graph(&heard, &col_ep, &col_slot);
            let g = gates.heard(&heard);
            assert_eq!(senders(g, 0), vec![(2, 0.5)], "{mode:?}");
            assert_eq!(senders(g, 1), hears_1, "{mode:?}");
            assert_eq!(senders(g, 2), vec![(0, 0.5)], "{mode:?}");
        }
        // Without a gate the graph is the one heard.
        let gates = Gates::default();
        assert!(std::ptr::eq(gates.heard(&heard), &heard));
    }
}
