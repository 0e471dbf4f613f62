//! The policy head and the losses: log-softmax, the log-probability of each chosen action, and
//! the scalar sums the trainers minimise; each op's forward next to its backward.

use super::graph::{Graph, val};
use super::op::Op;
use super::sink::{Sink, put};
use super::{Span, Var};
use crate::nn::tensor::Mat;

impl<'a> Graph<'a> {
    /// Log-softmax over each column (one distribution per agent).
    pub fn log_softmax(&mut self, x: Var) -> Var {
        let (r, n) = self.shape(x);
        let ng = self.needs(x);
        let (v, mut out) = self.push(Op::LogSoftmax(x), r, n, ng);
        let (nodes, values, params) = self.vals();
        let xv = val(nodes, values, params, x).as_slice();
        for (o, xc) in out
            .as_mut_slice()
            .chunks_exact_mut(r.max(1))
            .zip(xv.chunks_exact(r.max(1)))
        {
            let m = xc.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let lse = m + xc.iter().map(|&z| (z - m).exp()).sum::<f32>().ln();
            for (o, &z) in o.iter_mut().zip(xc) {
                *o = z - lse;
            }
        }
        self.finish(v, out)
    }

    /// `out[0, j] = x[idx[j], j]`: the log-probability of each agent's chosen action.
    pub fn gather(&mut self, x: Var, idx: &[u32]) -> Var {
        let (r, n) = self.shape(x);
        assert_eq!(idx.len(), n, "gather: one index per column");
        assert!(
            idx.iter().all(|&i| (i as usize) < r),
            "gather: index out of range"
        );
        let span = self.span_u32(idx);
        let ng = self.needs(x);
        let (v, mut out) = self.push(Op::Gather { x, idx: span }, 1, n, ng);
        let (nodes, values, params) = self.vals();
        let xv = val(nodes, values, params, x).as_slice();
        for (j, &i) in self.tape.u32s[span.range()].iter().enumerate() {
            out[(0, j)] = xv[j * r + i as usize];
        }
        self.finish(v, out)
    }

    /// The scalar `sum(x * w)` for a constant weight array `w` (same layout as x). With
    /// w = advantage, this is the REINFORCE term; with w = mask / n, a masked mean.
    pub fn weighted_sum(&mut self, x: Var, w: &[f32]) -> Var {
        let (r, n) = self.shape(x);
        assert_eq!(w.len(), r * n, "weighted_sum: weight length");
        let span = self.span_f32(w);
        let ng = self.needs(x);
        let (v, mut out) = self.push(Op::WeightedSum { x, w: span }, 1, 1, ng);
        let (nodes, values, params) = self.vals();
        let xv = val(nodes, values, params, x).as_slice();
        out[(0, 0)] = xv
            .iter()
            .zip(&self.tape.f32s[span.range()])
            .map(|(&a, &b)| a * b)
            .sum();
        self.finish(v, out)
    }

    /// The scalar `sum(w * (x - target)^2)`: the baseline's regression loss.
    pub fn sq_err(&mut self, x: Var, target: &[f32], w: &[f32]) -> Var {
        let (r, n) = self.shape(x);
        assert_eq!(target.len(), r * n, "sq_err: target length");
        assert_eq!(w.len(), r * n, "sq_err: weight length");
        let ts = self.span_f32(target);
        let ws = self.span_f32(w);
        let ng = self.needs(x);
        let (v, mut out) = self.push(
            Op::SqErr {
                x,
                target: ts,
                w: ws,
            },
            1,
            1,
            ng,
        );
        let (nodes, values, params) = self.vals();
        let xv = val(nodes, values, params, x).as_slice();
        let (t, wt) = (&self.tape.f32s[ts.range()], &self.tape.f32s[ws.range()]);
        out[(0, 0)] = xv
            .iter()
            .zip(t)
            .zip(wt)
            .map(|((&a, &b), &c)| c * (a - b) * (a - b))
            .sum();
        self.finish(v, out)
    }

    /// The scalar sum of all elements.
    pub fn sum(&mut self, x: Var) -> Var {
        let ng = self.needs(x);
        let (v, mut out) = self.push(Op::Sum(x), 1, 1, ng);
        let (nodes, values, params) = self.vals();
        out[(0, 0)] = val(nodes, values, params, x).iter().sum();
        self.finish(v, out)
    }
}

/// `log_softmax`'s backward, per column: dx = g - exp(y) sum(g).
#[inline(always)]
pub(super) fn log_softmax_backward(sink: &mut Sink<'_>, g: &Mat, x: Var) {
    let (r, gs, y) = (sink.node().rows, g.as_slice(), sink.y());
    if let Some((dx, first)) = sink.get(x) {
        for ((o, gc), yc) in dx
            .as_mut_slice()
            .chunks_exact_mut(r.max(1))
            .zip(gs.chunks_exact(r.max(1)))
            .zip(y.as_slice().chunks_exact(r.max(1)))
        {
            let s: f32 = gc.iter().sum();
            for ((o, &gg), &yy) in o.iter_mut().zip(gc).zip(yc) {
                put(o, gg - yy.exp() * s, first);
            }
        }
    }
}

/// `gather`'s backward: each column's g to its picked row.
#[inline(always)]
pub(super) fn gather_backward(sink: &mut Sink<'_>, g: &Mat, x: Var, idx: Span) {
    let (rec, gs) = (sink.rec, g.as_slice());
    let r = rec.nodes[x.index()].rows;
    if let Some(dx) = sink.get_zeroed(x) {
        let dxs = dx.as_mut_slice();
        for (j, &i) in rec.u32_span(idx).iter().enumerate() {
            dxs[j * r + i as usize] += gs[j];
        }
    }
}

/// `weighted_sum`'s backward: dx = g w.
#[inline(always)]
pub(super) fn weighted_sum_backward(sink: &mut Sink<'_>, g: &Mat, x: Var, w: Span) {
    let (rec, gs) = (sink.rec, g.as_slice());
    if let Some((dx, first)) = sink.get(x) {
        let g0 = gs[0];
        for (o, &ww) in dx.as_mut_slice().iter_mut().zip(rec.f32_span(w)) {
            put(o, g0 * ww, first);
        }
    }
}

/// `sq_err`'s backward: dx = 2 g w (x - target).
#[inline(always)]
pub(super) fn sq_err_backward(sink: &mut Sink<'_>, g: &Mat, x: Var, target: Span, w: Span) {
    let (rec, gs) = (sink.rec, g.as_slice());
    if let Some((dx, first)) = sink.get(x) {
        let g0 = gs[0];
        let xv = rec.val(x).as_slice();
        let it = dx
            .as_mut_slice()
            .iter_mut()
            .zip(xv)
            .zip(rec.f32_span(target))
            .zip(rec.f32_span(w));
        for (((o, &a), &t), &ww) in it {
            put(o, g0 * 2.0 * ww * (a - t), first);
        }
    }
}

/// `sum`'s backward: g everywhere.
#[inline(always)]
pub(super) fn sum_backward(sink: &mut Sink<'_>, g: &Mat, x: Var) {
    let gs = g.as_slice();
    if let Some((dx, first)) = sink.get(x) {
        let g0 = gs[0];
        for o in dx.as_mut_slice() {
            put(o, g0, first);
        }
    }
}
