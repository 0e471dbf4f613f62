//! Targeted communication: each receiver's softmax attention over its own and its senders'
//! keys, reading the weighted sum of their values ([`Graph::attend`]), forward next to
//! backward.
//!
//! Receiver r, with query q_r and the set S(r) = {r} + the senders of r in the graph, reads
//! `c_r = sum_{s in S(r)} a_rs v_s` with `a_r = softmax_s(q_r . k_s / sqrt(d_k))` (targeted
//! multi-agent communication: the receiver attends to itself too, so the softmax is never
//! empty). Who may be heard (alive agents of the same episode, within range, with an open
//! gate) is the graph's business, as for [`Graph::comm`]; the graph's weights are not read.

use super::comm::CommGraph;
use super::graph::{Graph, val};
use super::op::Op;
use super::sink::Sink;
use super::{Span, Var};
use crate::nn::tensor::Mat;

/// A recorded [`Graph::attend`].
#[derive(Clone, Copy, Debug)]
pub(super) struct AttendOp {
    pub(super) q: Var,
    pub(super) k: Var,
    pub(super) v: Var,
    /// Receiver r attends over `list[offsets[r]..offsets[r + 1]]`, itself first.
    pub(super) offsets: Span,
    pub(super) list: Span,
    /// The attention weights `a_rs`, one per entry of `list`.
    pub(super) probs: Span,
    /// 1 / sqrt(d_k).
    pub(super) scale: f32,
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl<'a> Graph<'a> {
    /// Attention communication: column r of the output (d_v x N) is the softmax(q_r . k_s /
    /// sqrt(d_k))-weighted sum of the values v_s over r itself and its senders in `graph`.
    /// `q` and `k` are d_k x N, `v` is d_v x N; they must be three distinct nodes.
    pub fn attend(&mut self, q: Var, k: Var, v: Var, graph: &CommGraph) -> Var {
        let (dk, n) = self.shape(q);
        let (dv, nv) = self.shape(v);
        assert_eq!(self.shape(k), (dk, n), "attend: q and k shapes differ");
        assert_eq!(nv, n, "attend: v has {nv} columns for {n} queries");
        assert!(
            q != k && k != v && q != v,
            "attend: q, k, v must be distinct"
        );
        assert_eq!(
            graph.n_receivers(),
            n,
            "attend: graph has {} receivers for {n} columns",
            graph.n_receivers()
        );
        let scale = 1.0 / (dk.max(1) as f32).sqrt();
        // The lists with each receiver first, then the softmax weights of every entry.
        let (go, gs) = (graph.offsets(), graph.senders());
        let mut list = std::mem::take(&mut self.tape.tmp_u32);
        list.clear();
        let offsets_start = self.tape.u32s.len() as u32;
        for r in 0..n {
            self.tape.u32s.push(list.len() as u32);
            list.push(r as u32);
            list.extend_from_slice(&gs[go[r] as usize..go[r + 1] as usize]);
        }
        self.tape.u32s.push(list.len() as u32);
        let offsets = Span {
            start: offsets_start,
            len: (n + 1) as u32,
        };
        let list_span = self.span_u32(&list);
        self.tape.tmp_u32 = list;
        let probs_start = self.tape.f32s.len();
        {
            let (nodes, values, params) = (&self.tape.nodes, &self.tape.values, self.params);
            let (qv, kv) = (
                val(nodes, values, params, q).as_slice(),
                val(nodes, values, params, k).as_slice(),
            );
            let (offs, lst) = (
                &self.tape.u32s[offsets.range()],
                &self.tape.u32s[list_span.range()],
            );
            let f32s = &mut self.tape.f32s;
            for r in 0..n {
                let qr = &qv[r * dk..(r + 1) * dk];
                let (a, b) = (offs[r] as usize, offs[r + 1] as usize);
                let start = f32s.len();
                f32s.extend(
                    lst[a..b]
                        .iter()
                        .map(|&s| scale * dot(qr, &kv[s as usize * dk..(s as usize + 1) * dk])),
                );
                softmax_in_place(&mut f32s[start..]);
            }
        }
        let probs = Span {
            start: probs_start as u32,
            len: (self.tape.f32s.len() - probs_start) as u32,
        };
        let ng = self.needs(q) || self.needs(k) || self.needs(v);
        let op = AttendOp {
            q,
            k,
            v,
            offsets,
            list: list_span,
            probs,
            scale,
        };
        let (node, mut out) = self.push(Op::Attend(op), dv, n, ng);
        let (nodes, values, params) = self.vals();
        let vv = val(nodes, values, params, v).as_slice();
        let (offs, lst, pr) = (
            &self.tape.u32s[offsets.range()],
            &self.tape.u32s[list_span.range()],
            &self.tape.f32s[probs.range()],
        );
        for (r, col) in out.as_mut_slice().chunks_exact_mut(dv.max(1)).enumerate() {
            col.fill(0.0);
            for e in offs[r] as usize..offs[r + 1] as usize {
                let s = lst[e] as usize;
                let a = pr[e];
                for (o, &x) in col.iter_mut().zip(&vv[s * dv..(s + 1) * dv]) {
                    *o += a * x;
                }
            }
        }
        self.finish(node, out)
    }
}

/// The attention weights a recorded [`Graph::attend`] formed: receiver r's softmax over
/// itself and its senders, what a viewer shows as "whom it listens to".
#[derive(Clone, Copy, Debug)]
pub struct AttentionWeights<'t> {
    offsets: &'t [u32],
    list: &'t [u32],
    probs: &'t [f32],
}

impl AttentionWeights<'_> {
    /// Receivers (columns of the step).
    pub fn n_receivers(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Receiver r's `(column, a_rs)` pairs, itself first.
    pub fn of(&self, r: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        let (a, b) = (self.offsets[r] as usize, self.offsets[r + 1] as usize);
        self.list[a..b]
            .iter()
            .zip(&self.probs[a..b])
            .map(|(&s, &p)| (s as usize, p))
    }
}

impl Graph<'_> {
    /// The weights of node `v` when it is an [`Graph::attend`] (`None` for any other node).
    pub fn attention_weights(&self, v: Var) -> Option<AttentionWeights<'_>> {
        match self.tape.nodes[v.index()].op {
            Op::Attend(op) => Some(AttentionWeights {
                offsets: &self.tape.u32s[op.offsets.range()],
                list: &self.tape.u32s[op.list.range()],
                probs: &self.tape.f32s[op.probs.range()],
            }),
            _ => None,
        }
    }
}

/// Softmax of a short row of scores, in place (max-shifted).
fn softmax_in_place(x: &mut [f32]) {
    let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for z in x.iter_mut() {
        *z = (*z - m).exp();
        sum += *z;
    }
    for z in x.iter_mut() {
        *z /= sum;
    }
}

/// `attend`'s backward, per receiver r with output gradient g_r: dv_s += a_rs g_r; with
/// u_s = g_r . v_s, the score gradient is `a_rs (u_s - sum_t a_rt u_t)`, which scaled by
/// 1/sqrt(d_k) gives dq_r += sum_s ds_rs k_s and dk_s += ds_rs q_r.
#[inline(always)]
pub(super) fn attend_backward(sink: &mut Sink<'_>, g: &Mat, op: AttendOp, tmp: &mut Vec<f32>) {
    let rec = sink.rec;
    let (offs, lst, pr) = (
        rec.u32_span(op.offsets),
        rec.u32_span(op.list),
        rec.f32_span(op.probs),
    );
    let (qv, kv, vv) = (
        rec.val(op.q).as_slice(),
        rec.val(op.k).as_slice(),
        rec.val(op.v).as_slice(),
    );
    let (dk, dv) = (rec.val(op.q).nrows(), rec.val(op.v).nrows());
    let n = offs.len() - 1;
    let gs = g.as_slice();
    // Score gradients of every entry first (they read only forward values), then each
    // operand's gradient in turn, so one gradient buffer is borrowed at a time.
    tmp.clear();
    tmp.resize(pr.len(), 0.0);
    for r in 0..n {
        let gr = &gs[r * dv..(r + 1) * dv];
        let (a, b) = (offs[r] as usize, offs[r + 1] as usize);
        let mut mean = 0.0;
        for e in a..b {
            let s = lst[e] as usize;
            tmp[e] = dot(gr, &vv[s * dv..(s + 1) * dv]);
            mean += pr[e] * tmp[e];
        }
        for e in a..b {
            tmp[e] = op.scale * pr[e] * (tmp[e] - mean);
        }
    }
    if let Some(dvm) = sink.get_zeroed(op.v) {
        let d = dvm.as_mut_slice();
        for r in 0..n {
            let gr = &gs[r * dv..(r + 1) * dv];
            for e in offs[r] as usize..offs[r + 1] as usize {
                let s = lst[e] as usize;
                for (o, &x) in d[s * dv..(s + 1) * dv].iter_mut().zip(gr) {
                    *o += pr[e] * x;
                }
            }
        }
    }
    if let Some(dq) = sink.get_zeroed(op.q) {
        let d = dq.as_mut_slice();
        for r in 0..n {
            let o = &mut d[r * dk..(r + 1) * dk];
            for e in offs[r] as usize..offs[r + 1] as usize {
                let s = lst[e] as usize;
                for (o, &x) in o.iter_mut().zip(&kv[s * dk..(s + 1) * dk]) {
                    *o += tmp[e] * x;
                }
            }
        }
    }
    if let Some(dkm) = sink.get_zeroed(op.k) {
        let d = dkm.as_mut_slice();
        for r in 0..n {
            let qr = &qv[r * dk..(r + 1) * dk];
            for e in offs[r] as usize..offs[r + 1] as usize {
                let s = lst[e] as usize;
                for (o, &x) in d[s * dk..(s + 1) * dk].iter_mut().zip(qr) {
                    *o += tmp[e] * x;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::Tape;
    use super::*;
    use crate::nn::gradcheck::{check, rand_params};
    use crate::nn::params::{ParamId, Params};

    /// The op against a direct evaluation of the formula on a graph with a dead agent and a
    /// local neighbourhood: weights sum to one over {r} + senders, nobody else contributes.
    #[test]
    fn attend_matches_the_formula() {
        let (dk, dv, n) = (3, 2, 5);
        let mut graph = CommGraph::default();
        graph.clear();
        // 0 hears 1, 2; 1 hears 0; 2 is dead (hears nobody, heard by 0 only by this graph);
        // 3 hears 4; 4 hears 3 and 0.
        for senders in [&[1usize, 2][..], &[0], &[], &[4], &[3, 0]] {
            for &s in senders {
                graph.push_sender(s, 0.0);
            }
            graph.finish_receiver(true);
        }
        let mut params = Params::new();
        let qm = Mat::from_fn(dk, n, |i, j| ((i * 3 + j * 5) % 7) as f32 * 0.3 - 0.9);
        let km = Mat::from_fn(dk, n, |i, j| ((i * 2 + j * 3) % 5) as f32 * 0.4 - 0.8);
        let vm = Mat::from_fn(dv, n, |i, j| ((i * 7 + j) % 4) as f32 * 0.5 - 0.6);
        params.add("q", qm.clone());
        params.add("k", km.clone());
        params.add("v", vm.clone());
        let mut tape = Tape::new();
        let mut g = tape.graph(&params);
        let (q, k, v) = (
            g.param(ParamId(0)),
            g.param(ParamId(1)),
            g.param(ParamId(2)),
        );
        let out = g.attend(q, k, v, &graph);
        let got = g.value(out).clone();
        for r in 0..n {
            let mut set = vec![r];
            let (a, b) = (graph.offsets()[r] as usize, graph.offsets()[r + 1] as usize);
            set.extend(graph.senders()[a..b].iter().map(|&s| s as usize));
            let scores: Vec<f32> = set
                .iter()
                .map(|&s| qm.column(r).dot(&km.column(s)) / (dk as f32).sqrt())
                .collect();
            let z: f32 = scores.iter().map(|s| s.exp()).sum();
            for i in 0..dv {
                let want: f32 = set
                    .iter()
                    .zip(&scores)
                    .map(|(&s, sc)| sc.exp() / z * vm[(i, s)])
                    .sum();
                assert!((got[(i, r)] - want).abs() < 1e-5, "receiver {r} row {i}");
            }
        }
        // The dead-to-the-graph receiver 2 reads its own value only.
        assert!((got.column(2) - vm.column(2)).abs().max() < 1e-6);
    }

    /// The gradient of q, k and v against finite differences, through a softmax over
    /// neighbourhoods of different sizes (a receiver alone, a clique, a one-way edge).
    #[test]
    fn grad_attend() {
        let mut graph = CommGraph::default();
        graph.clear();
        for senders in [&[1usize, 3][..], &[0, 3], &[], &[0, 1], &[2]] {
            for &s in senders {
                graph.push_sender(s, 0.0);
            }
            graph.finish_receiver(true);
        }
        let p = rand_params(&[("q", 4, 5), ("k", 4, 5), ("v", 3, 5)], 7);
        check("attend", p, |g| {
            let (q, k, v) = (
                g.param(ParamId(0)),
                g.param(ParamId(1)),
                g.param(ParamId(2)),
            );
            g.attend(q, k, v, &graph)
        });
        // Through layers, as the controller uses it: q, k, v projections of one state, and
        // the read fed back through a nonlinearity.
        let p = rand_params(
            &[
                ("h", 3, 5),
                ("wq", 2, 3),
                ("wk", 2, 3),
                ("wv", 4, 3),
                ("bq", 2, 1),
            ],
            8,
        );
        check("attend-projected", p, |g| {
            let h = g.param(ParamId(0));
            let h = g.tanh(h);
            let (wq, wk, wv, bq) = (
                g.param(ParamId(1)),
                g.param(ParamId(2)),
                g.param(ParamId(3)),
                g.param(ParamId(4)),
            );
            let q = g.linear(h, wq, Some(bq));
            let k = g.linear(h, wk, None);
            let v = g.linear(h, wv, None);
            let c = g.attend(q, k, v, &graph);
            g.tanh(c)
        });
    }
}
