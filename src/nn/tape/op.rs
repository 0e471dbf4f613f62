//! The record of a forward pass: one [`Op`] per node, and the backward's dispatch of a node to
//! its op family's backward.

use super::attention::AttendOp;
use super::hear::HearOp;
use super::sink::Sink;
use super::{Span, Var, attention, comm, dense, elementwise, hear, layout, losses, lstm};
use crate::nn::kernel::wide_fn;
use crate::nn::params::ParamId;
use crate::nn::tensor::Mat;

#[derive(Clone, Copy, Debug)]
pub(super) enum Op {
    Param(ParamId),
    Input,
    Linear {
        x: Var,
        w: Var,
        b: Option<Var>,
        /// `base + W x + b` (`Graph::linear_acc`): the residual sum written into the product's
        /// own buffer, which saves an add node and a pass over memory per CommNet hop.
        base: Option<Var>,
    },
    EmbedBag {
        table: Var,
        bias: Option<Var>,
        offsets: Span,
        idx: Span,
    },
    AddBias {
        x: Var,
        b: Var,
    },
    Add(Var, Var),
    Mul(Var, Var),
    Scale(Var, f32),
    Tanh(Var),
    Relu(Var),
    Sigmoid(Var),
    Concat {
        parts: Span,
    },
    Slice {
        x: Var,
        start: usize,
    },
    CommMean {
        h: Var,
        offsets: Span,
        senders: Span,
        weights: Span,
        /// The graph is a partition into cliques (see `comm::clique_partition`): computed as
        /// `w (sum over the clique - self)` instead of a gather over every edge.
        clique: bool,
    },
    /// `base + W x + C (M x) + b_W + b_C` with M a clique partition ([`Graph::hear_linear`]):
    /// column t of a clique with weight w is `(W - w C) x_t + w C S`, S the clique's column sum,
    /// so one product per column where `W x` and `C (M x)` took two.
    ///
    /// [`Graph::hear_linear`]: super::Graph::hear_linear
    HearLinear(HearOp),
    /// Targeted communication ([`Graph::attend`]): each receiver's softmax-weighted read of
    /// its own and its senders' values.
    ///
    /// [`Graph::attend`]: super::Graph::attend
    Attend(AttendOp),
    LstmGates(Var),
    /// tanh(c) of the cell node right after it, written by the forward sweep for the
    /// backward's use (it is read 2-3 times per step under truncated BPTT, original-code §5.3, instead
    /// of being evaluated each time). A store, not a function: it never receives a gradient.
    LstmTanh,
    LstmCell {
        gates: Var,
        c_prev: Var,
        /// The [`Op::LstmTanh`] node holding tanh(c).
        tanh: Var,
    },
    LstmHidden {
        gates: Var,
        c: Var,
    },
    LogSoftmax(Var),
    Gather {
        x: Var,
        idx: Span,
    },
    /// Column `c` of the output is column `idx[c]` of x (columns may repeat or be dropped).
    GatherCols {
        x: Var,
        idx: Span,
        /// The map is `0..n` over all of x's n columns (the carried state when no column
        /// moved): the backward hands g over whole.
        identity: bool,
    },
    WeightedSum {
        x: Var,
        w: Span,
    },
    SqErr {
        x: Var,
        target: Span,
        w: Span,
    },
    Sum(Var),
    Reshape(Var),
}

impl Op {
    /// Call `f` on every node this op reads (parameters included), once per operand slot.
    pub(super) fn for_each_input(&self, vars: &[Var], mut f: impl FnMut(Var)) {
        match *self {
            Op::Param(_) | Op::Input | Op::LstmTanh => {}
            Op::Linear { x, w, b, base } => {
                f(x);
                f(w);
                b.into_iter().chain(base).for_each(f);
            }
            Op::EmbedBag { table, bias, .. } => {
                f(table);
                bias.into_iter().for_each(f);
            }
            Op::HearLinear(HearOp {
                x,
                w,
                c,
                bw,
                bc,
                base,
                ..
            }) => {
                [x, w, c, base].into_iter().for_each(&mut f);
                bw.into_iter().chain(bc).for_each(f);
            }
            Op::AddBias { x, b } => {
                f(x);
                f(b);
            }
            Op::Attend(AttendOp { q, k, v, .. }) => [q, k, v].into_iter().for_each(f),
            Op::Add(a, b) | Op::Mul(a, b) => {
                f(a);
                f(b);
            }
            Op::LstmCell {
                gates: a,
                c_prev: b,
                tanh,
            } => {
                f(a);
                f(b);
                f(tanh);
            }
            Op::LstmHidden { gates: a, c: b } => {
                f(a);
                f(b);
            }
            Op::Concat { parts } => vars[parts.range()].iter().copied().for_each(f),
            Op::Scale(x, _)
            | Op::Tanh(x)
            | Op::Relu(x)
            | Op::Sigmoid(x)
            | Op::Slice { x, .. }
            | Op::CommMean { h: x, .. }
            | Op::LstmGates(x)
            | Op::LogSoftmax(x)
            | Op::Gather { x, .. }
            | Op::GatherCols { x, .. }
            | Op::WeightedSum { x, .. }
            | Op::SqErr { x, .. }
            | Op::Sum(x)
            | Op::Reshape(x) => f(x),
        }
    }

    /// The base a layer accumulates its product onto (`linear_acc`, `hear_linear`), if any.
    pub(super) fn acc_base(&self) -> Option<Var> {
        match *self {
            Op::Linear { base, .. } => base,
            Op::HearLinear(h) => Some(h.base),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Node {
    pub(super) op: Op,
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) needs_grad: bool,
}

wide_fn! {
    /// [`backward_op`] with a wide (AVX2) build, so its elementwise loops (activation
    /// derivatives, the embedding-bag scatter, the communication mean) run 8 lanes wide;
    /// same operations in the same order, so bit-identical results. Every family's backward is
    /// `#[inline(always)]` for this.
    pub(super) fn backward_op_fast(g: &mut Mat, sink: &mut Sink<'_>, tmp: &mut Vec<f32>) {
        backward_op(g, sink, tmp)
    }
}

/// The backward of node `sink.self_index` for its output gradient `g` (`tmp` is scratch).
/// Pass-through ops hand the incoming buffer itself to one input (`Sink::give`) instead of
/// copying it, so `g` may hold garbage afterwards.
#[inline(always)]
fn backward_op(g: &mut Mat, sink: &mut Sink<'_>, tmp: &mut Vec<f32>) {
    let s = sink;
    match s.node().op {
        Op::Param(_) | Op::Input => {}
        Op::Linear { x, w, b, base } => dense::linear_backward(s, g, x, w, b, base),
        Op::EmbedBag {
            table,
            bias,
            offsets,
            idx,
        } => dense::embed_bag_backward(s, g, table, bias, offsets, idx),
        Op::AddBias { x, b } => dense::add_bias_backward(s, g, x, b),
        Op::Add(a, b) => elementwise::add_backward(s, g, a, b),
        Op::Mul(a, b) => elementwise::mul_backward(s, g, a, b),
        Op::Scale(a, k) => elementwise::scale_backward(s, g, a, k),
        Op::Tanh(a) | Op::Relu(a) | Op::Sigmoid(a) => elementwise::activation_backward(s, g, a),
        Op::Concat { parts } => layout::concat_backward(s, g, parts),
        Op::Slice { x, start } => layout::slice_backward(s, g, x, start),
        Op::Reshape(x) => layout::reshape_backward(s, g, x),
        Op::GatherCols { x, idx, identity } => layout::gather_cols_backward(s, g, x, idx, identity),
        Op::CommMean {
            h,
            offsets,
            senders,
            weights,
            clique,
        } => comm::comm_backward(s, g, h, [offsets, senders, weights], clique, tmp),
        Op::HearLinear(op) => hear::hear_linear_backward(s, g, op, tmp),
        Op::Attend(op) => attention::attend_backward(s, g, op, tmp),
        Op::LstmGates(_) | Op::LstmTanh => {
            // Never reached: the cell's backward writes the pre-activation gradient directly
            // (see `Graph::lstm`), so the gate and tanh nodes get none.
            unreachable!("lstm gate or tanh node received a gradient");
        }
        Op::LstmCell {
            gates,
            c_prev,
            tanh,
        } => lstm::cell_backward(s, g, gates, c_prev, tanh, tmp),
        Op::LstmHidden { .. } => {
            // Never reached: `backward_from` leaves dh to the cell node just before it.
            unreachable!("lstm hidden node visited on its own");
        }
        Op::LogSoftmax(x) => losses::log_softmax_backward(s, g, x),
        Op::Gather { x, idx } => losses::gather_backward(s, g, x, idx),
        Op::WeightedSum { x, w } => losses::weighted_sum_backward(s, g, x, w),
        Op::SqErr { x, target, w } => losses::sq_err_backward(s, g, x, target, w),
        Op::Sum(x) => losses::sum_backward(s, g, x),
    }
}
