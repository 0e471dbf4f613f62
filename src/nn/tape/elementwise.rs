//! Elementwise ops: sums and products of two nodes, scaling, and the activations; each op's
//! forward next to its backward.

use super::Var;
use super::graph::{Graph, val};
use super::op::Op;
use super::sink::{Sink, add_into, pass_through, put};
use crate::nn::kernel;
use crate::nn::tensor::{Mat, fast_sigmoid, fast_tanh};

impl<'a> Graph<'a> {
    fn binary(&mut self, op: Op, a: Var, b: Var, f: impl Fn(f32, f32) -> f32) -> Var {
        let (r, c) = self.shape(a);
        assert_eq!((r, c), self.shape(b), "elementwise op: shapes differ");
        let ng = self.needs(a) || self.needs(b);
        let (v, mut out) = self.push(op, r, c, ng);
        let (nodes, values, params) = self.vals();
        let (av, bv) = (
            val(nodes, values, params, a).as_slice(),
            val(nodes, values, params, b).as_slice(),
        );
        kernel::zip3(out.as_mut_slice(), av, bv, |_, x, y| f(x, y));
        self.finish(v, out)
    }

    pub fn add(&mut self, a: Var, b: Var) -> Var {
        self.binary(Op::Add(a, b), a, b, |x, y| x + y)
    }

    /// Elementwise product.
    pub fn mul(&mut self, a: Var, b: Var) -> Var {
        self.binary(Op::Mul(a, b), a, b, |x, y| x * y)
    }

    fn unary(&mut self, op: Op, a: Var, f: impl Fn(f32) -> f32) -> Var {
        let (r, c) = self.shape(a);
        let ng = self.needs(a);
        let (v, mut out) = self.push(op, r, c, ng);
        let (nodes, values, params) = self.vals();
        kernel::map(
            out.as_mut_slice(),
            val(nodes, values, params, a).as_slice(),
            f,
        );
        self.finish(v, out)
    }

    pub fn scale(&mut self, a: Var, s: f32) -> Var {
        self.unary(Op::Scale(a, s), a, |x| x * s)
    }

    pub fn tanh(&mut self, a: Var) -> Var {
        self.unary(Op::Tanh(a), a, fast_tanh)
    }

    pub fn relu(&mut self, a: Var) -> Var {
        self.unary(Op::Relu(a), a, |x| x.max(0.0))
    }

    pub fn sigmoid(&mut self, a: Var) -> Var {
        self.unary(Op::Sigmoid(a), a, fast_sigmoid)
    }
}

/// `add`'s backward: copy or add into one input, then hand the buffer to the other (a == b
/// works: the second sees the first's contribution and adds).
#[inline(always)]
pub(super) fn add_backward(sink: &mut Sink<'_>, g: &mut Mat, a: Var, b: Var) {
    let (copy, give) = if a != b && !sink.is_fresh(a) && sink.is_fresh(b) {
        (a, b)
    } else {
        (b, a)
    };
    add_into(sink, copy, g);
    pass_through(sink, give, g);
}

/// `mul`'s backward: da = g b, db = g a.
#[inline(always)]
pub(super) fn mul_backward(sink: &mut Sink<'_>, g: &Mat, a: Var, b: Var) {
    let (gs, rec) = (g.as_slice(), sink.rec);
    // Values are read before either gradient is written, so mul(a, a) is right too.
    if let Some((da, first)) = sink.get(a) {
        for ((o, &gg), &bv) in da
            .as_mut_slice()
            .iter_mut()
            .zip(gs)
            .zip(rec.val(b).as_slice())
        {
            put(o, gg * bv, first);
        }
    }
    if let Some((db, first)) = sink.get(b) {
        for ((o, &gg), &av) in db
            .as_mut_slice()
            .iter_mut()
            .zip(gs)
            .zip(rec.val(a).as_slice())
        {
            put(o, gg * av, first);
        }
    }
}

/// `scale`'s backward: da = s g.
#[inline(always)]
pub(super) fn scale_backward(sink: &mut Sink<'_>, g: &Mat, a: Var, s: f32) {
    let gs = g.as_slice();
    if let Some((da, first)) = sink.get(a) {
        for (o, &gg) in da.as_mut_slice().iter_mut().zip(gs) {
            put(o, gg * s, first);
        }
    }
}

/// The activations' backward, from their output y: tanh' = 1 - y^2, relu' = [y > 0],
/// sigmoid' = y (1 - y).
#[inline(always)]
pub(super) fn activation_backward(sink: &mut Sink<'_>, g: &Mat, a: Var) {
    let (gs, op, ys) = (g.as_slice(), sink.node().op, sink.y().as_slice());
    if let Some((da, first)) = sink.get(a) {
        match op {
            // The hottest elementwise backward: run it 16 lanes wide (kernel::zip3).
            Op::Tanh(_) if first => {
                kernel::zip3(da.as_mut_slice(), gs, ys, |_, gg, yy| gg * (1.0 - yy * yy))
            }
            Op::Tanh(_) => kernel::zip3(da.as_mut_slice(), gs, ys, |o, gg, yy| {
                o + gg * (1.0 - yy * yy)
            }),
            Op::Relu(_) => da
                .as_mut_slice()
                .iter_mut()
                .zip(gs)
                .zip(ys)
                .for_each(|((o, &gg), &yy)| put(o, if yy > 0.0 { gg } else { 0.0 }, first)),
            _ => da
                .as_mut_slice()
                .iter_mut()
                .zip(gs)
                .zip(ys)
                .for_each(|((o, &gg), &yy)| put(o, gg * yy * (1.0 - yy), first)),
        }
    }
}
