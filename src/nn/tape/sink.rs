//! What one node's backward reads (the forward record) and where it writes its inputs'
//! gradients (the [`Sink`]), with the small helpers every family's backward shares.

use super::graph::val;
use super::op::{Node, Op};
use super::pool::Spare;
use super::{Span, Var};
use crate::nn::kernel::wide_fn;
use crate::nn::params::Params;
use crate::nn::tensor::{Mat, reshape};

/// The forward pass as a backward reads it: node values (parameters included, through
/// [`Record::val`]) and the arenas behind the ops' spans.
#[derive(Clone, Copy)]
pub(super) struct Record<'r> {
    pub(super) nodes: &'r [Node],
    pub(super) values: &'r [Mat],
    pub(super) params: &'r Params,
    pub(super) u32s: &'r [u32],
    pub(super) f32s: &'r [f32],
    pub(super) vars: &'r [Var],
}

impl<'r> Record<'r> {
    /// The value of any node, parameters included.
    pub(super) fn val(&self, v: Var) -> &'r Mat {
        val(self.nodes, self.values, self.params, v)
    }

    pub(super) fn u32_span(&self, s: Span) -> &'r [u32] {
        &self.u32s[s.range()]
    }

    pub(super) fn f32_span(&self, s: Span) -> &'r [f32] {
        &self.f32s[s.range()]
    }
}

/// The backward context of one node: the record it reads, and where it writes the gradient of
/// an input: its node buffer or its parameter's accumulator. `Some((grad, first))`: `first`
/// means the buffer holds garbage and must be written, not added to.
pub(super) struct Sink<'s> {
    pub(super) rec: Record<'s>,
    pub(super) grads: &'s mut [Mat],
    pub(super) init: &'s mut [bool],
    pub(super) pgrads: &'s mut [Mat],
    /// The parameter-weight part of this node's gradient was deferred: skip dW (or the table).
    pub(super) defer_w: bool,
    /// Index of the node being differentiated (the LSTM cell reads its h neighbour's gradient).
    pub(super) self_index: usize,
    /// `hear_linear`'s class matrices and the parameters' transposes, with their keys.
    pub(super) hear_mats: &'s [Mat],
    pub(super) hear_keys: &'s [(u32, u32, u32)],
    pub(super) hear_tmp: &'s mut [Mat; 5],
    pub(super) live_cols: &'s mut Vec<u32>,
    pub(super) quiet: &'s mut (u32, Vec<bool>),
    pub(super) sums: &'s mut (u32, Vec<f32>),
    /// Operand slots reading each node (`Tape::uses`).
    pub(super) uses: &'s [u32],
    pub(super) spare: &'s mut Spare,
    /// The pass's lowest node: gradients of nodes below it would never be read (truncated
    /// BPTT's window ends there, original-code §5.3), so they are not formed. Parameters still take
    /// theirs.
    pub(super) lowest: usize,
}

impl<'s> Sink<'s> {
    /// The node being differentiated.
    pub(super) fn node(&self) -> Node {
        self.rec.nodes[self.self_index]
    }

    /// The node's own value.
    pub(super) fn y(&self) -> &'s Mat {
        &self.rec.values[self.self_index]
    }

    /// The pass's cached transpose of `w` ([`Graph::transposed`]), if one was made.
    ///
    /// [`Graph::transposed`]: super::Graph::transposed
    pub(super) fn transpose_of(&self, w: Var) -> Option<&'s Mat> {
        let key = (w.0, w.0, u32::MAX);
        let i = self.hear_keys.iter().position(|&k| k == key)?;
        Some(&self.hear_mats[2 * i + 1])
    }

    /// Whether `v` takes a gradient in this pass (see [`Sink::get`]).
    pub(super) fn wants(&self, v: Var) -> bool {
        let n = &self.rec.nodes[v.index()];
        n.needs_grad && (matches!(n.op, Op::Param(_)) || v.index() >= self.lowest)
    }

    pub(super) fn get(&mut self, v: Var) -> Option<(&mut Mat, bool)> {
        let n = &self.rec.nodes[v.index()];
        if !n.needs_grad {
            return None;
        }
        if let Op::Param(p) = n.op {
            return Some((&mut self.pgrads[p.0], false));
        }
        let i = v.index();
        if i < self.lowest {
            return None;
        }
        let first = !self.init[i];
        if first {
            self.spare.refill(&mut self.grads[i], n.rows * n.cols);
            reshape(&mut self.grads[i], n.rows, n.cols, false);
            self.init[i] = true;
            // Unit tests poison a buffer handed out to be written: an element an op forgets
            // to write then shows up as NaN in the gradients.
            #[cfg(test)]
            self.grads[i].fill(f32::NAN);
        }
        Some((&mut self.grads[i], first))
    }

    /// Hand the whole buffer `g` over as the gradient of `v` when that is all `v` would get so
    /// far (first touch, same number of elements, not a parameter): the buffers are swapped, so
    /// nothing is copied. Returns false (and leaves `g` alone) otherwise; `g` then still holds
    /// the incoming gradient and the caller adds it in the ordinary way. After a true return,
    /// `g` holds garbage.
    fn give(&mut self, v: Var, g: &mut Mat) -> bool {
        let n = &self.rec.nodes[v.index()];
        let i = v.index();
        if !n.needs_grad || matches!(n.op, Op::Param(_)) || self.init[i] || i < self.lowest {
            return false;
        }
        if n.rows * n.cols != g.len() {
            return false;
        }
        std::mem::swap(&mut self.grads[i], g);
        reshape(&mut self.grads[i], n.rows, n.cols, false);
        self.init[i] = true;
        true
    }

    /// `get`, with the buffer moved out, so that a second input's buffer can be borrowed while
    /// it is written; hand it back with [`Sink::restore`].
    pub(super) fn take(&mut self, v: Var) -> Option<(Mat, bool)> {
        self.get(v).map(|(m, first)| (std::mem::take(m), first))
    }

    pub(super) fn restore(&mut self, v: Var, m: Mat) {
        match self.rec.nodes[v.index()].op {
            Op::Param(p) => self.pgrads[p.0] = m,
            _ => self.grads[v.index()] = m,
        }
    }

    /// Whether `v` is a parameter (its gradient is an accumulator, never a node buffer).
    pub(super) fn is_param(&self, v: Var) -> bool {
        matches!(self.rec.nodes[v.index()].op, Op::Param(_))
    }

    /// Whether `v` takes a gradient that nothing has written yet (a node, not a parameter).
    pub(super) fn is_fresh(&self, v: Var) -> bool {
        let n = &self.rec.nodes[v.index()];
        n.needs_grad
            && !matches!(n.op, Op::Param(_))
            && !self.init[v.index()]
            && v.index() >= self.lowest
    }

    /// Like `get`, but zero-filled on first touch: for ops that write only part of the gradient.
    pub(super) fn get_zeroed(&mut self, v: Var) -> Option<&mut Mat> {
        self.get(v).map(|(g, first)| {
            if first {
                // A slice fill is a memset; nalgebra's `fill` walks an iterator.
                g.as_mut_slice().fill(0.0);
            }
            g
        })
    }
}

#[inline(always)]
pub(super) fn put(dst: &mut f32, v: f32, first: bool) {
    if first { *dst = v } else { *dst += v }
}

/// Add the gradient `g` (same number of elements) to input `x`: hand the buffer over when it
/// is x's first contribution, else copy or add. `g` may hold garbage afterwards, so call this
/// last for a buffer, but it is left intact when it was not handed over.
pub(super) fn pass_through(sink: &mut Sink<'_>, x: Var, g: &mut Mat) {
    if !sink.give(x, g) {
        add_into(sink, x, g);
    }
}

/// Add the gradient `g` to input `x` by copying (first contribution) or adding.
pub(super) fn add_into(sink: &mut Sink<'_>, x: Var, g: &Mat) {
    if let Some((dx, first)) = sink.get(x) {
        if first {
            dx.as_mut_slice().copy_from_slice(g.as_slice());
        } else {
            for (o, &gg) in dx.as_mut_slice().iter_mut().zip(g.as_slice()) {
                *o += gg;
            }
        }
    }
}

pub(super) fn row_sums_into(g: &Mat, db: &mut Mat, first: bool) {
    let rows = g.nrows();
    if first {
        db.fill(0.0);
    }
    row_sums_add(rows, g.as_slice(), db.as_mut_slice());
}

wide_fn! {
    /// `db += ` the row sums of the column-major `g` with `rows` rows (a bias gradient).
    pub(super) fn row_sums_add(rows: usize, g: &[f32], db: &mut [f32]) {
        for col in g.chunks_exact(rows.max(1)) {
            for (d, &x) in db.iter_mut().zip(col) {
                *d += x;
            }
        }
    }
}
