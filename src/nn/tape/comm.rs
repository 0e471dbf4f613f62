//! Communication: the graph (who hears whom, with what weight), the communication op of
//! Eq. (2)-(3) with its clique fast path, forward next to backward, and the clique
//! partition test that [`Graph::hear_linear`] shares.

use super::graph::{Graph, val};
use super::op::Op;
use super::sink::Sink;
use super::{Span, Var};
use crate::nn::kernel::wide_fn;
use crate::nn::tensor::Mat;

/// A communication graph's CSR arrays as the ops read them: (offsets, senders, weights).
pub(super) type Csr<'a> = (&'a [u32], &'a [u32], &'a [f32]);

/// A communication graph in CSR form: receiver `r` hears senders
/// `senders[offsets[r]..offsets[r + 1]]` with the matching `weights`.
///
/// The communication mean of Eq. (2) is the weights 1/(J-1) over the other alive agents of the
/// same episode; local connectivity, Eq. (3), is 1/|N(j)| over the agents in range; the
/// fully-connected baseline's `sum` mode is weight 1. Building the graph is the model's business;
/// the op only applies it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CommGraph {
    pub(super) offsets: Vec<u32>,
    pub(super) senders: Vec<u32>,
    pub(super) weights: Vec<f32>,
    /// Set by [`CommGraph::broadcast`], cleared by every other builder: the graph is a clique
    /// partition by construction, so [`Graph::comm`] can skip checking it (the check costs as
    /// much as the mean itself at 2,880 agents). Debug builds check anyway.
    pub(super) cliques: bool,
}

impl CommGraph {
    /// Empty the graph for `n` receivers, keeping allocations.
    pub fn clear(&mut self) {
        self.cliques = false;
        self.offsets.clear();
        self.offsets.push(0);
        self.senders.clear();
        self.weights.clear();
    }

    /// Receiver r's senders are `senders()[offsets()[r]..offsets()[r + 1]]`.
    pub fn offsets(&self) -> &[u32] {
        &self.offsets
    }

    pub fn senders(&self) -> &[u32] {
        &self.senders
    }

    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    /// Number of receivers.
    pub fn n_receivers(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Close the current receiver's list, giving each of its senders `weight` (or, with
    /// `mean`, 1 / count, and nothing when no sender was pushed).
    pub fn finish_receiver(&mut self, mean: bool) {
        self.cliques = false;
        let start = *self.offsets.last().unwrap_or(&0) as usize;
        let n = self.senders.len() - start;
        if mean && n > 0 {
            let w = 1.0 / n as f32;
            for x in &mut self.weights[start..] {
                *x = w;
            }
        }
        self.offsets.push(self.senders.len() as u32);
    }

    /// Add sender `s` with `weight` to the receiver being built.
    pub fn push_sender(&mut self, s: usize, weight: f32) {
        self.cliques = false;
        self.senders.push(s as u32);
        self.weights.push(weight);
    }

    /// Broadcast mean over the other *alive* agents of each episode (Eq. 2 with the active mask
    /// of original-code §4.2): `groups[g]` is the column range of episode g; dead agents send and receive
    /// nothing.
    pub fn broadcast(&mut self, groups: &[std::ops::Range<usize>], alive: &[bool]) {
        self.clear();
        let mut buf = [0u32; 64];
        for g in groups {
            // The group's alive members, listed once (on the stack: no allocation); each of
            // them hears the others with weight 1 / (n - 1), as `finish_receiver(true)` gives.
            let mut n = 0;
            for s in g.clone().filter(|&s| alive[s]) {
                if n == buf.len() {
                    break;
                }
                buf[n] = s as u32;
                n += 1;
            }
            if n == buf.len() {
                self.broadcast_group_slowly(g.clone(), alive);
                continue;
            }
            let members = &buf[..n];
            let w = 1.0 / (n.max(2) - 1) as f32;
            for r in g.clone() {
                if alive[r] {
                    for &s in members {
                        if s as usize != r {
                            self.senders.push(s);
                            self.weights.push(w);
                        }
                    }
                }
                self.offsets.push(self.senders.len() as u32);
            }
        }
        self.cliques = true;
    }

    /// One group of [`CommGraph::broadcast`] edge by edge (groups of 64 alive agents or more).
    fn broadcast_group_slowly(&mut self, g: std::ops::Range<usize>, alive: &[bool]) {
        for r in g.clone() {
            if alive[r] {
                for s in g.clone() {
                    if s != r && alive[s] {
                        self.push_sender(s, 0.0);
                    }
                }
            }
            self.finish_receiver(true);
        }
    }

    /// This graph over a new column numbering, into `out`: new receiver `c` takes old receiver
    /// `old_of_new[c]`'s senders, renumbered by `new_of_old`, or none when `old_of_new[c]` is
    /// [`CommGraph::NONE`]. Every sender must have a new number. A renumbering keeps a clique
    /// partition one, so the broadcast flag carries over.
    pub fn relabel(&self, old_of_new: &[u32], new_of_old: &[u32], out: &mut CommGraph) {
        out.clear();
        for &o in old_of_new {
            if o != Self::NONE {
                let o = o as usize;
                let (a, b) = (self.offsets[o] as usize, self.offsets[o + 1] as usize);
                for (&s, &w) in self.senders[a..b].iter().zip(&self.weights[a..b]) {
                    let ns = new_of_old[s as usize];
                    assert!(ns != Self::NONE, "relabel: sender {s} has no new column");
                    out.senders.push(ns);
                    out.weights.push(w);
                }
            }
            out.offsets.push(out.senders.len() as u32);
        }
        out.cliques = self.cliques;
    }

    /// "No column" in [`CommGraph::relabel`]'s maps.
    pub const NONE: u32 = u32::MAX;

    /// Whether [`CommGraph::broadcast`] built this graph (a clique partition).
    pub fn is_broadcast(&self) -> bool {
        self.cliques
    }
}

/// Whether the CSR graph is a partition of its columns into cliques: every receiver r with
/// senders lists them strictly ascending, without r, all with one weight w, and every member of
/// `T = {r} + senders(r)` has the same set T and weight w; receivers without senders belong to no
/// clique. The broadcast mean over the alive agents of each episode is such a graph. Costs one
/// look at every edge (integers only); `leader` is scratch.
fn clique_partition(offs: &[u32], snd: &[u32], wts: &[f32], leader: &mut Vec<u32>) -> bool {
    let n = offs.len().saturating_sub(1);
    leader.clear();
    leader.resize(n, u32::MAX);
    for r in 0..n {
        let (a, b) = (offs[r] as usize, offs[r + 1] as usize);
        if a == b {
            continue;
        }
        let (l, w) = (&snd[a..b], &wts[a..b]);
        if w.iter().any(|&x| x != w[0]) || l.windows(2).any(|p| p[0] >= p[1]) {
            return false;
        }
        if l.iter().any(|&s| s as usize == r || s as usize >= n) {
            return false;
        }
        let lead = (l[0] as usize).min(r);
        if lead < r {
            // T_r must equal T_lead, with the same weight.
            if leader[lead] as usize != lead {
                return false;
            }
            let (la, lb) = (offs[lead] as usize, offs[lead + 1] as usize);
            if lb - la != b - a || wts[la] != w[0] {
                return false;
            }
            // Both sets sorted: T_lead = [lead, L_lead..] and T_r = L_r with r inserted at p;
            // lead = L_r[0], so compare the rest slice by slice.
            let tl = &snd[la..lb];
            let p = l.partition_point(|&s| (s as usize) < r);
            if l[1..p] != tl[..p - 1] || tl[p - 1] as usize != r || l[p..] != tl[p..] {
                return false;
            }
        }
        leader[r] = lead as u32;
    }
    (0..n).all(|r| {
        snd[offs[r] as usize..offs[r + 1] as usize]
            .iter()
            .all(|&s| leader[s as usize] == leader[r])
    })
}

/// A recorded communication graph's CSR arrays (offsets, senders, weights) out of the tape's
/// arenas.
pub(super) fn csr<'a>(u32s: &'a [u32], f32s: &'a [f32], spans: [Span; 3]) -> Csr<'a> {
    let [o, s, w] = spans;
    (&u32s[o.range()], &u32s[s.range()], &f32s[w.range()])
}

/// `out = M x` (or `out += M x` unless `first`) for the d x n columns of `x`, where M is a clique
/// partition (see [`clique_partition`]): column t of a clique T with weight w gets
/// `w (sum_{u in T} x_u - x_t)`, and columns in no clique get 0. M is symmetric, so the same
/// function is the op's forward and backward.
#[inline(always)]
fn clique_apply(
    d: usize,
    graph: Csr<'_>,
    x: &[f32],
    out: &mut [f32],
    first: bool,
    sum: &mut Vec<f32>,
) {
    let (offs, snd, wts) = graph;
    let n = offs.len().saturating_sub(1);
    sum.clear();
    sum.resize(d, 0.0);
    for r in 0..n {
        let (a, b) = (offs[r] as usize, offs[r + 1] as usize);
        if a == b {
            if first {
                out[r * d..(r + 1) * d].fill(0.0);
            }
            continue;
        }
        if (snd[a] as usize) < r {
            continue; // not the leader: written with its clique
        }
        let w = wts[a];
        let members = std::iter::once(r).chain(snd[a..b].iter().map(|&s| s as usize));
        sum.copy_from_slice(&x[r * d..(r + 1) * d]);
        for t in members.clone().skip(1) {
            for (s, &v) in sum.iter_mut().zip(&x[t * d..(t + 1) * d]) {
                *s += v;
            }
        }
        for t in members {
            let (o, xt) = (&mut out[t * d..(t + 1) * d], &x[t * d..(t + 1) * d]);
            if first {
                for ((o, &s), &v) in o.iter_mut().zip(sum.iter()).zip(xt) {
                    *o = w * (s - v);
                }
            } else {
                for ((o, &s), &v) in o.iter_mut().zip(sum.iter()).zip(xt) {
                    *o += w * (s - v);
                }
            }
        }
    }
}

wide_fn! {
    /// [`clique_apply`] with wide builds (see `op::backward_op_fast`), for the forward.
    fn clique_apply_fast(
        d: usize,
        graph: Csr<'_>,
        x: &[f32],
        out: &mut [f32],
        first: bool,
        sum: &mut Vec<f32>,
    ) {
        clique_apply(d, graph, x, out, first, sum)
    }
}

/// Whether `graph` is a clique partition: by construction when [`CommGraph::broadcast`] built
/// it (checked anyway in debug builds), else by [`clique_partition`] (`leader` is scratch).
pub(super) fn is_clique_partition(graph: &CommGraph, leader: &mut Vec<u32>) -> bool {
    if graph.is_broadcast() && !cfg!(debug_assertions) {
        true
    } else {
        clique_partition(&graph.offsets, &graph.senders, &graph.weights, leader)
    }
}

impl<'a> Graph<'a> {
    /// Communication: column r of the output is `sum_s w_rs h_s` over the senders of r in
    /// `graph` (Eq. 2, or Eq. 3 for local connectivity).
    ///
    /// When the graph is a partition into cliques with one weight per clique (the broadcast mean
    /// of Eq. 2 over the alive agents of each episode), column r is computed as
    /// `w (S - h_r)` with S the clique's column sum: 3 flops per element instead of 2 (J - 1).
    pub fn comm(&mut self, h: Var, graph: &CommGraph) -> Var {
        let (d, n) = self.shape(h);
        assert_eq!(
            graph.n_receivers(),
            n,
            "comm: graph has {} receivers for {n} columns",
            graph.n_receivers()
        );
        let mut leader = std::mem::take(&mut self.tape.tmp_u32);
        let clique = is_clique_partition(graph, &mut leader);
        self.tape.tmp_u32 = leader;
        debug_assert!(
            clique || !graph.is_broadcast(),
            "a broadcast graph is a clique partition"
        );
        let offsets = self.span_u32(&graph.offsets);
        let senders = self.span_u32(&graph.senders);
        let weights = self.span_f32(&graph.weights);
        let ng = self.needs(h);
        let (v, mut out) = self.push(
            Op::CommMean {
                h,
                offsets,
                senders,
                weights,
                clique,
            },
            d,
            n,
            ng,
        );
        let mut sum = std::mem::take(&mut self.tape.tmp_f32);
        let (nodes, values, params) = self.vals();
        let hv = val(nodes, values, params, h).as_slice();
        let (offs, snd, wts) = csr(
            &self.tape.u32s,
            &self.tape.f32s,
            [offsets, senders, weights],
        );
        if clique {
            clique_apply_fast(d, (offs, snd, wts), hv, out.as_mut_slice(), true, &mut sum);
        } else {
            for (r, col) in out.as_mut_slice().chunks_exact_mut(d.max(1)).enumerate() {
                col.fill(0.0);
                for e in offs[r] as usize..offs[r + 1] as usize {
                    let s = snd[e] as usize;
                    let w = wts[e];
                    for (o, &x) in col.iter_mut().zip(&hv[s * d..(s + 1) * d]) {
                        *o += w * x;
                    }
                }
            }
        }
        self.tape.tmp_f32 = sum;
        self.finish(v, out)
    }
}

/// `comm`'s backward: dh = M^T g, which on a clique partition is M g again (M is symmetric:
/// dh = w (G - g_s)), else a scatter over the edges. `tmp` is scratch.
#[inline(always)]
pub(super) fn comm_backward(
    sink: &mut Sink<'_>,
    g: &Mat,
    h: Var,
    graph: [Span; 3],
    clique: bool,
    tmp: &mut Vec<f32>,
) {
    let (d, rec, gs) = (sink.node().rows, sink.rec, g.as_slice());
    let (offs, snd, wts) = csr(rec.u32s, rec.f32s, graph);
    if clique {
        if let Some((dh, first)) = sink.get(h) {
            clique_apply(d, (offs, snd, wts), gs, dh.as_mut_slice(), first, tmp);
        }
    } else if let Some(dh) = sink.get_zeroed(h) {
        let dhs = dh.as_mut_slice();
        for (r, gc) in gs.chunks_exact(d.max(1)).enumerate() {
            for e in offs[r] as usize..offs[r + 1] as usize {
                let s = snd[e] as usize;
                let w = wts[e];
                for (o, &gg) in dhs[s * d..(s + 1) * d].iter_mut().zip(gc) {
                    *o += w * gg;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::Tape;
    use super::*;
    use crate::nn::params::{ParamId, Params};

    /// The comm op against a dense reference, forward and backward, on graphs that take the
    /// clique path (broadcast with dead agents) and graphs that must not.
    #[test]
    fn comm_clique_path_matches_dense_reference() {
        let d = 3;
        let alive = [true, true, false, true, true, true, true, false, true, true];
        let groups = [0..4, 4..7, 7..8, 8..10];
        let mut bcast = CommGraph::default();
        bcast.broadcast(&groups, &alive);
        let mut local = CommGraph::default();
        local.clear();
        for r in 0..10usize {
            for s in 0..10usize {
                if s != r && s.abs_diff(r) <= 2 {
                    local.push_sender(s, 0.0);
                }
            }
            local.finish_receiver(true);
        }
        // A broken clique: agent 1 hears only 0 while 0 hears 1 and 3.
        let mut broken = bcast.clone();
        broken.weights.iter_mut().for_each(|w| *w = 0.5);
        let (a, b) = (broken.offsets[1] as usize, broken.offsets[2] as usize);
        broken.senders.drain(a + 1..b);
        broken.weights.drain(a + 1..b);
        for o in &mut broken.offsets[2..] {
            *o -= (b - a - 1) as u32;
        }
        broken.cliques = false; // edited by hand: no longer the broadcast builder's output
        let mut leader = Vec::new();
        for (graph, want_clique) in [(&bcast, true), (&local, false), (&broken, false)] {
            let is = clique_partition(&graph.offsets, &graph.senders, &graph.weights, &mut leader);
            assert_eq!(is, want_clique);
            let n = graph.n_receivers();
            let mut dense = Mat::zeros(n, n);
            for r in 0..n {
                for e in graph.offsets[r] as usize..graph.offsets[r + 1] as usize {
                    dense[(r, graph.senders[e] as usize)] += graph.weights[e];
                }
            }
            let mut params = Params::new();
            let hv = Mat::from_fn(d, n, |i, j| ((i * 5 + j * 3) % 7) as f32 * 0.3 - 0.8);
            params.add("h", hv.clone());
            let wv = Mat::from_fn(d, n, |i, j| ((i * 2 + j * 7) % 5) as f32 * 0.2 - 0.4);
            let mut tape = Tape::new();
            let mut g = tape.graph(&params);
            let h = g.param(ParamId(0));
            let c = g.comm(h, graph);
            let want = &hv * dense.transpose();
            assert!((g.value(c) - &want).abs().max() < 1e-6);
            let loss = g.weighted_sum(c, wv.as_slice());
            g.backward(loss);
            let want_grad = &wv * &dense;
            assert!((&tape.param_grads()[0] - &want_grad).abs().max() < 1e-6);
        }
    }
}
