//! The backward sweep: seeding, the visit of each node (with the deferred weight gradients of
//! truncated BPTT and the multi-pass lanes), and the flush of the deferred sums.

use super::Var;
use super::graph::{Graph, Lane};
use super::lstm::lstm_partner;
use super::op::{Node, Op, backward_op_fast};
use super::sink::{Record, Sink};
use crate::nn::kernel;
use crate::nn::tensor::{Mat, reshape};

impl<'a> Graph<'a> {
    /// Backpropagate from the scalar `loss` through the whole tape, accumulating into the
    /// parameter gradients.
    pub fn backward(&mut self, loss: Var) {
        self.backward_from(&[loss], 0);
    }

    /// Defer the weight gradients of parameter layers (linear W, embedding tables) while on:
    /// each backward pass adds a node's output gradient into a per-node sum instead of forming
    /// dW = g x^T, and [`Graph::flush_param_grads`] forms (sum g) x^T once. Exact by linearity,
    /// and the point of it for truncated BPTT (original-code §5.3): there every step is covered by 2-3
    /// overlapping windows, so the weight products drop from 100 to 40 per 40-step episode.
    pub fn set_defer_param_grads(&mut self, on: bool) {
        let t = &mut *self.tape;
        t.defer = on;
        for &i in &t.deferred_nodes {
            t.deferred_init[i as usize] = false;
            t.rides[i as usize] = false;
        }
        t.deferred_nodes.clear();
    }

    /// Turn the deferred sums into parameter gradients (added to the accumulated ones) and
    /// clear them.
    pub fn flush_param_grads(&mut self) {
        let t = &mut *self.tape;
        t.sums.0 = u32::MAX;
        let nodes = std::mem::take(&mut t.deferred_nodes);
        for &i in &nodes {
            let i = i as usize;
            let node = t.nodes[i];
            let Some(p) = defer_target(&t.nodes, node) else {
                continue;
            };
            // This node's gradient sum is its own (passes where it kept one) plus, down the
            // chain of bases it rode on, theirs.
            let mut j = i;
            loop {
                if t.deferred_init[j] {
                    match node.op {
                        Op::Linear { x, .. } => t.flush_linear(self.params, x, p, j),
                        Op::HearLinear(op) => t.flush_hear_linear(self.params, op, p, i, j),
                        Op::EmbedBag {
                            offsets, idx, bias, ..
                        } => t.flush_embed_bag(node.rows, bias, [offsets, idx], p, j),
                        _ => {}
                    }
                }
                match t.nodes[j].op.acc_base() {
                    Some(b) if t.rides[j] => j = b.index(),
                    _ => break,
                }
            }
        }
        for &i in &nodes {
            t.deferred_init[i as usize] = false;
            t.rides[i as usize] = false;
        }
        t.deferred_nodes = nodes;
        t.deferred_nodes.clear();
    }

    /// Backpropagate from `seeds` (each seeded with gradient 1 everywhere), visiting only nodes
    /// with index >= `lowest`: gradients stop at that mark. Truncated BPTT (original-code §5.3) needs one
    /// such pass per chunk, with the chunk's losses and the window's first node; the trainer runs
    /// them all at once with [`Self::backward_passes`].
    pub fn backward_from(&mut self, seeds: &[Var], lowest: usize) {
        let Some(top) = self.seed_pass(seeds) else {
            return;
        };
        for i in (lowest..=top).rev() {
            self.visit(i, lowest);
        }
    }

    /// Several backward passes at once, each from its seeds (`seeds[range]`) down to its own
    /// lowest node, with its own node gradients ("lanes"): the same result as calling
    /// [`Self::backward_from`] once per pass in the given order, but the sweep goes down the
    /// tape once and, at each node, runs that node's backward for every pass that covers it
    /// before moving on. Why: truncated BPTT (original-code §5.3) crosses each step 2-3 times, and a
    /// step's activations (the LSTM's gates, 4d x N) are several megabytes, so pass after pass
    /// they came back from memory; here the second and third passes read them while they are
    /// still in cache. Exact: each node sees the passes in the given order, and a node's
    /// backward reads only its own lane's gradients and the deferred sums it shares with the
    /// passes before it, which it would have seen in that state anyway.
    pub fn backward_passes(&mut self, seeds: &[Var], passes: &[(std::ops::Range<usize>, usize)]) {
        let t = &mut *self.tape;
        if t.lanes.len() < passes.len() {
            t.lanes.resize_with(passes.len(), Lane::default);
        }
        let mut tops = std::mem::take(&mut t.lane_tops);
        tops.clear();
        for (k, (range, _)) in passes.iter().enumerate() {
            self.tape.swap_lane(k);
            tops.push(self.seed_pass(&seeds[range.clone()]));
            self.tape.swap_lane(k);
        }
        let hi = tops.iter().flatten().copied().max();
        let lo = passes.iter().map(|p| p.1).min();
        if let (Some(hi), Some(lo)) = (hi, lo) {
            for i in (lo..=hi).rev() {
                for (k, (_, lowest)) in passes.iter().enumerate() {
                    match tops[k] {
                        Some(top) if *lowest <= i && i <= top => {
                            self.tape.swap_lane(k);
                            self.visit(i, *lowest);
                            self.tape.swap_lane(k);
                        }
                        _ => {}
                    }
                }
            }
        }
        self.tape.lane_tops = tops;
    }

    /// Start a backward pass: clear the node gradients' flags and the ops' side channels, and
    /// seed each of `seeds` with gradient 1. Returns the highest seed.
    fn seed_pass(&mut self, seeds: &[Var]) -> Option<usize> {
        let t = &mut *self.tape;
        let n = t.values.len();
        t.grads.resize_with(n, || Mat::zeros(0, 0));
        t.grad_init.resize(n, false);
        t.grad_init.iter_mut().for_each(|b| *b = false);
        t.quiet.0 = u32::MAX;
        t.sums.0 = u32::MAX;
        let top = seeds.iter().map(|s| s.index()).max()?;
        for &s in seeds {
            let n = t.nodes[s.index()];
            if !t.grad_init[s.index()] {
                t.spare.refill(&mut t.grads[s.index()], n.rows * n.cols);
            }
            reshape(&mut t.grads[s.index()], n.rows, n.cols, false);
            if t.grad_init[s.index()] {
                t.grads[s.index()].add_scalar_mut(1.0);
            } else {
                t.grads[s.index()].fill(1.0);
                t.grad_init[s.index()] = true;
            }
        }
        Some(top)
    }

    /// Node `i`'s backward in the current pass, whose gradients stop at node `lowest`.
    fn visit(&mut self, i: usize, lowest: usize) {
        let t = &mut *self.tape;
        let node = t.nodes[i];
        // An LSTM hidden state's gradient waits for its cell, one node down, which takes
        // the whole step's backward in one sweep (and runs when either got a gradient).
        let h_waits = lstm_partner(&t.nodes, i + 1) == Some(i) && t.grad_init[i + 1];
        if !(t.grad_init[i] || h_waits) || !node.needs_grad {
            return;
        }
        if let Op::Param(_) | Op::Input = node.op {
            return;
        }
        if lstm_partner(&t.nodes, i).is_some() {
            return;
        }
        let mut g = std::mem::take(&mut t.grads[i]);
        let defer_w = t.defer && defer_target(&t.nodes, node).is_some();
        let mut take_g = false;
        if defer_w {
            if t.deferred.len() <= i {
                t.deferred.resize_with(i + 1, || Mat::zeros(0, 0));
                t.deferred_init.resize(i + 1, false);
                t.rides.resize(i + 1, false);
            }
            // A base read by this node alone, visited by this pass and not yet written,
            // is handed `g` whole (`pass_through`), so its deferred sum gains exactly what
            // ours would: ride on it.
            let rides = node.op.acc_base().is_some_and(|b| {
                let bi = b.index();
                bi >= lowest
                    && t.uses[bi] == 1
                    && !t.grad_init[bi]
                    && defer_target(&t.nodes, t.nodes[bi]).is_some()
            });
            let acc = &mut t.deferred[i];
            if rides {
                if !t.rides[i] && !t.deferred_init[i] {
                    t.deferred_nodes.push(i as u32);
                }
                t.rides[i] = true;
            } else if t.deferred_init[i] {
                kernel::zip3(
                    acc.as_mut_slice(),
                    g.as_slice(),
                    g.as_slice(),
                    |o, gg, _| o + gg,
                );
            } else {
                // An embedding bag's backward leaves g intact (it only reads it), so its
                // first sum takes the buffer itself afterwards instead of a copy.
                if !matches!(node.op, Op::EmbedBag { .. }) {
                    reshape(acc, node.rows, node.cols, false);
                    acc.as_mut_slice().copy_from_slice(g.as_slice());
                }
                if !t.rides[i] {
                    t.deferred_nodes.push(i as u32);
                }
                t.deferred_init[i] = true;
                take_g = matches!(node.op, Op::EmbedBag { .. });
            }
        }
        let rec = Record {
            nodes: &t.nodes,
            values: &t.values,
            params: self.params,
            u32s: &t.u32s,
            f32s: &t.f32s,
            vars: &t.vars,
        };
        let mut sink = Sink {
            rec,
            grads: &mut t.grads,
            init: &mut t.grad_init,
            pgrads: &mut t.param_grads,
            defer_w,
            self_index: i,
            hear_mats: &t.hear_mats,
            hear_keys: &t.hear_keys,
            hear_tmp: &mut t.hear_tmp,
            live_cols: &mut t.live_cols,
            quiet: &mut t.quiet,
            sums: &mut t.sums,
            uses: &t.uses,
            spare: &mut t.spare,
            lowest,
        };
        backward_op_fast(&mut g, &mut sink, &mut t.tmp_f32);
        // Node i's gradient has been read for the last time in this pass (every reader of a
        // node comes after it on the tape), and so has its LSTM hidden partner's: both buffers
        // go back to the pool while they are warm. (A deferred sum that took the gradient
        // whole hands back its old buffer instead, untouched since the last flush: cold.)
        if take_g {
            std::mem::swap(&mut t.deferred[i], &mut g);
            t.spare.put_cold(g);
        } else {
            t.spare.release(&mut t.grads[i], g);
        }
        if lstm_partner(&t.nodes, i + 1) == Some(i) {
            let h = std::mem::take(&mut t.grads[i + 1]);
            t.spare.release(&mut t.grads[i + 1], h);
        }
    }
}

/// The parameter whose gradient a node's backward would form from its output gradient and
/// could defer: a linear layer's W or an embedding bag's table, when it is a parameter that
/// takes a gradient.
fn defer_target(nodes: &[Node], node: Node) -> Option<usize> {
    let w = match node.op {
        Op::Linear { w, .. } => w,
        Op::EmbedBag { table, .. } => table,
        // Both weights deferred or neither: the flush forms dW and dC from one sum.
        Op::HearLinear(op) => match nodes[op.c.index()] {
            Node {
                op: Op::Param(_),
                needs_grad: true,
                ..
            } => op.w,
            _ => return None,
        },
        _ => return None,
    };
    match nodes[w.index()] {
        Node {
            op: Op::Param(p),
            needs_grad: true,
            ..
        } => Some(p.0),
        _ => None,
    }
}
