//! Which slots a recurrent step evaluates when untouched slots share one column (see
//! `train::rollout`'s module docs and docs/decisions.md).
//!
//! A slot that has never held a car in this episode evolves from the initial state with no
//! input, no messages and no loss, so all such slots of all episodes follow one trajectory.
//! Each step therefore holds, per episode, the slots that are alive or have been, plus the first
//! untouched slot as the representative of the rest. Between steps the recurrent state is
//! carried with a column gather: a slot keeps its own previous column, and a slot touched for
//! the first time (a car has just arrived in it) starts from the representative's.

use crate::model::Carry;
use crate::nn::{CommGraph, Graph};

const NONE: u32 = CommGraph::NONE;

/// The column bookkeeping of one shard's rollout, reused across updates.
#[derive(Default)]
pub struct SharedColumns {
    j_slots: usize,
    /// Per slot (e * J + j): whether it has held a car in this episode.
    touched: Vec<bool>,
    /// Per slot, its column in the previous step, or `NONE`.
    col_prev: Vec<u32>,
    /// Per episode, the previous step's representative untouched column, or `NONE`.
    rep_prev: Vec<u32>,
    /// This step, per column: its own previous column (`NONE` if it had none), and the column
    /// its state comes from (the gather map).
    old_of_new: Vec<u32>,
    gather_map: Vec<u32>,
    /// Whether the episode being admitted already has its representative.
    rep_taken: bool,
    new_of_old: Vec<u32>,
    graph_tmp: CommGraph,
}

impl SharedColumns {
    /// Start an episode batch: nothing touched yet.
    pub fn reset(&mut self, n_ep: usize, j_slots: usize) {
        self.j_slots = j_slots;
        self.touched.clear();
        self.touched.resize(n_ep * j_slots, false);
        self.col_prev.clear();
        self.col_prev.resize(n_ep * j_slots, NONE);
        self.rep_prev.clear();
        self.rep_prev.resize(n_ep, NONE);
    }

    /// Start a step's columns.
    pub fn begin_step(&mut self) {
        self.old_of_new.clear();
        self.gather_map.clear();
    }

    /// Start the columns of episode `e` (call before its slots, in slot order).
    pub fn begin_episode(&mut self) {
        self.rep_taken = false;
    }

    /// Whether slot `j` of episode `e` gets a column this step; if so, the next column is its.
    pub fn admit(&mut self, e: usize, j: usize, alive: bool) -> bool {
        let k = e * self.j_slots + j;
        self.touched[k] |= alive;
        if !self.touched[k] {
            if self.rep_taken {
                return false; // represented by this episode's first untouched slot
            }
            self.rep_taken = true;
        }
        let old = self.col_prev[k];
        self.old_of_new.push(old);
        // A slot without a column last step was untouched then: it starts from the
        // representative's state.
        self.gather_map
            .push(if old != NONE { old } else { self.rep_prev[e] });
        true
    }

    /// Once step `t`'s columns are admitted (`col_ep`, `col_slot` per column): renumber the
    /// graph heard this step (last step's, `graph_prev`) and gather the carried state into the
    /// new columns, then remember this layout for the next step. Call after the step's tape
    /// mark, so truncated BPTT cuts at the gather like at any other node of the step.
    pub fn carry_over(
        &mut self,
        t: usize,
        g: &mut Graph,
        carry: &mut Carry,
        graph_prev: &mut CommGraph,
        col_ep: &[u32],
        col_slot: &[u32],
    ) {
        let n_cols = col_ep.len();
        if t == 0 {
            // Nobody has been heard yet: an empty graph over this step's columns.
            graph_prev.clear();
            for _ in 0..n_cols {
                graph_prev.finish_receiver(true);
            }
        } else {
            // Gather even when no column moved: every step then builds the same nodes, so each
            // tape buffer keeps one role (and one size bound) across updates.
            self.new_of_old.clear();
            self.new_of_old.resize(graph_prev.n_receivers(), NONE);
            for (c, &o) in self.old_of_new.iter().enumerate() {
                if o != NONE {
                    self.new_of_old[o as usize] = c as u32;
                }
            }
            graph_prev.relabel(&self.old_of_new, &self.new_of_old, &mut self.graph_tmp);
            std::mem::swap(graph_prev, &mut self.graph_tmp);
            carry.h = carry.h.map(|h| g.gather_cols(h, &self.gather_map));
            carry.c = carry.c.map(|c| g.gather_cols(c, &self.gather_map));
        }
        self.col_prev.fill(NONE);
        self.rep_prev.fill(NONE);
        for (c, (&e, &j)) in col_ep.iter().zip(col_slot).enumerate() {
            let k = e as usize * self.j_slots + j as usize;
            self.col_prev[k] = c as u32;
            if !self.touched[k] {
                self.rep_prev[e as usize] = c as u32;
            }
        }
    }
}
