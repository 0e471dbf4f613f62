//! Dense layers: `W x + b` (alone or accumulated onto a base), the embedding bag `E x + b` over
//! the active words, and a bias added to every column; each op's forward next to its backward,
//! and the deferred weight gradients' flush.

use super::graph::{Graph, Tape, val};
use super::op::Op;
use super::sink::{Sink, pass_through, row_sums_add, row_sums_into};
use super::{Span, Var};
use crate::nn::kernel;
use crate::nn::params::Params;
use crate::nn::tensor::{Mat, gemm, gemm_tn, kernel_transposes};

impl<'a> Graph<'a> {
    /// `W x + b`: W is out x in, x is in x N, b is out x 1.
    pub fn linear(&mut self, x: Var, w: Var, b: Option<Var>) -> Var {
        self.linear_with(x, w, b, None, false)
    }

    /// `base + W x + b`, the same as `add(base, linear(x, w, b))` in one node: the product is
    /// accumulated onto a copy of `base` (the CommNet hop's `E x + W h + b`, Eq. 1-2).
    pub fn linear_acc(&mut self, x: Var, w: Var, b: Option<Var>, base: Var) -> Var {
        self.linear_with(x, w, b, Some(base), false)
    }

    /// [`Self::linear_acc`] for a `base` that nothing else reads, now or later: the product is
    /// accumulated in base's own buffer instead of a copy of it (the recurrent step's
    /// `E x + W h + C m` chain, where each copy is a pass over a 4d x N buffer). The backward
    /// pass is the same, since neither a linear layer nor an embedding bag reads its own
    /// value (any other base is copied as by `linear_acc`). Recording a later reader of
    /// `base` panics.
    pub fn linear_acc_into(&mut self, x: Var, w: Var, b: Option<Var>, base: Var) -> Var {
        self.linear_with(x, w, b, Some(base), true)
    }

    fn linear_with(
        &mut self,
        x: Var,
        w: Var,
        b: Option<Var>,
        base: Option<Var>,
        consume: bool,
    ) -> Var {
        let (out_dim, in_dim) = self.shape(w);
        let (xr, n) = self.shape(x);
        assert_eq!(
            in_dim, xr,
            "linear: W is {out_dim}x{in_dim} but x has {xr} rows"
        );
        if let Some(base) = base {
            assert_eq!(self.shape(base), (out_dim, n), "linear_acc: base shape");
        }
        let ng = self.needs(x)
            || self.needs(w)
            || b.is_some_and(|b| self.needs(b))
            || base.is_some_and(|c| self.needs(c));
        // W^T for the backward's input gradient, made once per pass (`gemm_tn`).
        if self.needs(x)
            && matches!(self.tape.nodes[w.index()].op, Op::Param(_))
            && kernel_transposes(in_dim, out_dim)
        {
            self.transposed(w);
        }
        let (v, mut out) = self.push(Op::Linear { x, w, b, base }, out_dim, n, ng);
        if let Some(base) = base {
            let t = &mut *self.tape;
            // Only ops whose backward does not read their own value may give it away.
            let giveable = matches!(
                t.nodes[base.index()].op,
                Op::Linear { .. } | Op::EmbedBag { .. }
            );
            if consume && giveable {
                // The base's buffer becomes ours; it keeps our recycled one (same shape).
                std::mem::swap(&mut out, &mut t.values[base.index()]);
                t.consumed[base.index()] = true;
            } else {
                let (nodes, values, params) = (&t.nodes, &t.values, self.params);
                out.as_mut_slice()
                    .copy_from_slice(val(nodes, values, params, base).as_slice());
            }
        }
        let (nodes, values, params) = self.vals();
        gemm(
            &mut out,
            1.0,
            val(nodes, values, params, w),
            false,
            val(nodes, values, params, x),
            false,
            if base.is_some() { 1.0 } else { 0.0 },
        );
        if let Some(b) = b {
            kernel::add_cols(out.as_mut_slice(), val(nodes, values, params, b).as_slice());
        }
        self.finish(v, out)
    }

    /// Embedding bag: column j of the output is the sum of the table's columns named by
    /// `idx[offsets[j]..offsets[j + 1]]`, plus `bias`. This is exactly `E x + b` for the binary
    /// observation vector x (original-code §2), at the cost of the active words only.
    /// `table` is d x V: each word's embedding is a contiguous column.
    pub fn embed_bag(
        &mut self,
        table: Var,
        bias: Option<Var>,
        offsets: &[u32],
        idx: &[u32],
    ) -> Var {
        let (d, vocab) = self.shape(table);
        let n = offsets.len().saturating_sub(1);
        debug_assert!(
            idx.iter().all(|&k| (k as usize) < vocab),
            "embed_bag: index out of range"
        );
        let offsets = self.span_u32(offsets);
        let idx_s = self.span_u32(idx);
        let ng = self.needs(table) || bias.is_some_and(|b| self.needs(b));
        let (v, mut out) = self.push(
            Op::EmbedBag {
                table,
                bias,
                offsets,
                idx: idx_s,
            },
            d,
            n,
            ng,
        );
        let (nodes, values, params) = self.vals();
        let t = val(nodes, values, params, table).as_slice();
        let bias_v = bias.map(|b| val(nodes, values, params, b).as_slice());
        let offs = &self.tape.u32s[offsets.range()];
        let ids = &self.tape.u32s[idx_s.range()];
        kernel::embed_gather(d, offs, ids, t, bias_v, out.as_mut_slice());
        self.finish(v, out)
    }

    /// `x + b 1^T`: add a column vector to every column.
    pub fn add_bias(&mut self, x: Var, b: Var) -> Var {
        let (r, n) = self.shape(x);
        assert_eq!(self.shape(b), (r, 1), "add_bias: bias shape");
        let ng = self.needs(x) || self.needs(b);
        let (v, mut out) = self.push(Op::AddBias { x, b }, r, n, ng);
        let (nodes, values, params) = self.vals();
        let bv = val(nodes, values, params, b).as_slice();
        let xv = val(nodes, values, params, x).as_slice();
        kernel::add_cols_from(out.as_mut_slice(), xv, bv);
        self.finish(v, out)
    }
}

/// A linear layer's backward: [`linear_grads`], and `g` itself handed on to the base.
#[inline(always)]
pub(super) fn linear_backward(
    sink: &mut Sink<'_>,
    g: &mut Mat,
    x: Var,
    w: Var,
    b: Option<Var>,
    base: Option<Var>,
) {
    let rec = sink.rec;
    linear_grads(sink, g, rec.val(x), rec.val(w), x, w, b);
    if let Some(base) = base {
        pass_through(sink, base, g);
    }
}

/// dW = g x^T, dx = W^T g, db = row sums of g (a linear layer's backward, whatever its base).
#[inline(always)]
fn linear_grads(sink: &mut Sink<'_>, g: &Mat, xv: &Mat, wv: &Mat, x: Var, w: Var, b: Option<Var>) {
    if !sink.defer_w
        && let Some((dw, first)) = sink.get(w)
    {
        gemm(dw, 1.0, g, false, xv, true, if first { 0.0 } else { 1.0 });
    }
    let wt = sink.transpose_of(w);
    if let Some((dx, first)) = sink.get(x) {
        let beta = if first { 0.0 } else { 1.0 };
        match wt {
            Some(wt) => gemm_tn(dx, 1.0, wv, wt, g, beta),
            None => gemm(dx, 1.0, wv, true, g, false, beta),
        }
    }
    if let Some(b) = b
        && let Some((db, first)) = sink.get(b)
    {
        row_sums_into(g, db, first);
    }
}

/// The embedding bag's backward: the table's columns take the scatter of g (unless deferred),
/// the bias its row sums (or the ones `hear_linear` already formed for this node, `sums`).
#[inline(always)]
pub(super) fn embed_bag_backward(
    sink: &mut Sink<'_>,
    g: &Mat,
    table: Var,
    bias: Option<Var>,
    offsets: Span,
    idx: Span,
) {
    let d = sink.node().rows;
    let gs = g.as_slice();
    let rec = sink.rec;
    if !sink.defer_w
        && let Some(dt) = sink.get_zeroed(table)
    {
        let (offs, ids) = (rec.u32_span(offsets), rec.u32_span(idx));
        kernel::embed_scatter(d, offs, ids, gs, dt.as_mut_slice());
    }
    let told = sink.sums.0 as usize == sink.self_index;
    let sums = std::mem::take(&mut sink.sums.1);
    // A parameter bias of a deferred table is formed at the flush.
    let defer_b = sink.defer_w && bias.is_some_and(|b| sink.is_param(b));
    if let Some(b) = bias.filter(|_| !defer_b)
        && let Some((db, first)) = sink.get(b)
    {
        if told {
            let db = db.as_mut_slice();
            if first {
                db.copy_from_slice(&sums);
            } else {
                db.iter_mut().zip(&sums).for_each(|(o, &x)| *o += x);
            }
        } else {
            row_sums_into(g, db, first);
        }
    }
    sink.sums.1 = sums;
}

/// `add_bias`'s backward: db = row sums of g, and g itself handed on to x.
#[inline(always)]
pub(super) fn add_bias_backward(sink: &mut Sink<'_>, g: &mut Mat, x: Var, b: Var) {
    if let Some((db, first)) = sink.get(b) {
        row_sums_into(g, db, first);
    }
    pass_through(sink, x, g);
}

impl Tape {
    /// A linear layer's deferred dW: (sum g) x^T, from node `j`'s deferred sum.
    pub(super) fn flush_linear(&mut self, params: &Params, x: Var, p: usize, j: usize) {
        let acc = &self.deferred[j];
        let xv = val(&self.nodes, &self.values, params, x);
        gemm(&mut self.param_grads[p], 1.0, acc, false, xv, true, 1.0);
    }

    /// An embedding bag's deferred table gradient (the scatter of node `j`'s deferred sum) and
    /// its parameter bias's (the sum's row sums, or the ones a `hear_linear` riding on it
    /// left in `sums`).
    pub(super) fn flush_embed_bag(
        &mut self,
        d: usize,
        bias: Option<Var>,
        spans: [Span; 2],
        p: usize,
        j: usize,
    ) {
        let [offsets, idx] = spans;
        let acc = &self.deferred[j];
        if let Some(b) = bias
            && let Op::Param(pb) = self.nodes[b.index()].op
            && self.nodes[b.index()].needs_grad
        {
            let db = self.param_grads[pb.0].as_mut_slice();
            if self.sums.0 as usize == j {
                db.iter_mut().zip(&self.sums.1).for_each(|(o, &v)| *o += v);
            } else {
                row_sums_add(d, acc.as_slice(), db);
            }
        }
        let (offs, ids) = (&self.u32s[offsets.range()], &self.u32s[idx.range()]);
        kernel::embed_scatter(
            d,
            offs,
            ids,
            acc.as_slice(),
            self.param_grads[p].as_mut_slice(),
        );
    }
}
