//! The workspace ([`Tape`]) and a forward pass over it ([`Graph`]): recording nodes, their value
//! buffers and the arenas, the per-pass matrix cache, and the leaves (parameters, inputs).

use super::op::{Node, Op};
use super::pool::Spare;
use super::{Span, Var};
use crate::nn::params::{ParamId, Params};
use crate::nn::tensor::{Mat, reshape, transpose_into};

/// The reusable workspace behind a [`Graph`]. One per thread.
#[derive(Default)]
pub struct Tape {
    pub(super) nodes: Vec<Node>,
    /// How many operand slots of later nodes read each node: a node read once, as the base of
    /// a `linear_acc`, receives that node's output gradient unchanged (see `rides`).
    pub(super) uses: Vec<u32>,
    /// The node's value buffer was taken over by a later node ([`Graph::linear_acc_into`]):
    /// reading it again is a bug, caught when the reader is recorded.
    pub(super) consumed: Vec<bool>,
    pub(super) values: Vec<Mat>,
    pub(super) grads: Vec<Mat>,
    pub(super) grad_init: Vec<bool>,
    pub(super) u32s: Vec<u32>,
    pub(super) f32s: Vec<f32>,
    pub(super) vars: Vec<Var>,
    pub(super) param_nodes: Vec<Option<Var>>,
    pub(super) param_grads: Vec<Mat>,
    /// Scratch of ops (not part of the record): a column sum, a leader per column.
    pub(super) tmp_f32: Vec<f32>,
    pub(super) tmp_u32: Vec<u32>,
    /// Deferred parameter gradients (see [`Graph::set_defer_param_grads`]): per node, the sum of
    /// the output gradients its backward passes received, turned into dW = (sum g) x^T (or the
    /// embedding table's scatter) once by [`Graph::flush_param_grads`].
    pub(super) defer: bool,
    pub(super) deferred: Vec<Mat>,
    pub(super) deferred_init: Vec<bool>,
    /// Per node, since the last flush: some backward pass left this node's deferred sum to its
    /// `linear_acc` base, whose own sum receives the very same gradient (the base's only reader
    /// is this node and hands it the buffer whole). In the LSTM's `E x + W h + C c` chain this
    /// keeps one sum of the 4d x N gradient instead of three identical copies.
    pub(super) rides: Vec<bool>,
    pub(super) deferred_nodes: Vec<u32>,
    /// [`Graph::hear_linear`]'s class matrices for this pass, `W - w C` and its transpose, made
    /// once per (W, C, w): the parameters cannot change while a [`Graph`] borrows them.
    pub(super) hear_keys: Vec<(u32, u32, u32)>,
    pub(super) hear_mats: Vec<Mat>,
    /// Its scratch: the clique sums and their product with C.
    pub(super) hear_tmp: [Mat; 5],
    /// Its column lists with the gradient-free columns left out (see `live_columns`).
    pub(super) live_cols: Vec<u32>,
    /// Which columns of an LSTM pre-activation's fresh gradient are exact zeros, as the cell's
    /// backward found (`quiet.0` = that node, or u32::MAX): its `hear_linear` reads this
    /// instead of scanning the gradient.
    pub(super) quiet: (u32, Vec<bool>),
    /// The row sums of a gradient `hear_linear` handed whole to its base (`sums.0` = the base,
    /// or u32::MAX): the base's own bias takes them instead of summing the same 4d x N again.
    pub(super) sums: (u32, Vec<f32>),
    /// The node gradients and side channels of the other passes of a
    /// [`Graph::backward_passes`] sweep, swapped in while their pass runs.
    pub(super) lanes: Vec<Lane>,
    pub(super) lane_tops: Vec<Option<usize>>,
    /// Node-gradient buffers no pass holds: a node's gradient is put here once its backward
    /// ran, and the next gradient to be written takes the most recent one that fits (see
    /// [`Spare`]).
    pub(super) spare: Spare,
}

/// One pass's own state in a multi-pass sweep: what [`Tape`] holds for the running pass.
#[derive(Default)]
pub(super) struct Lane {
    grads: Vec<Mat>,
    grad_init: Vec<bool>,
    quiet: (u32, Vec<bool>),
    sums: (u32, Vec<f32>),
}

impl Tape {
    pub fn new() -> Self {
        Self::default()
    }

    /// The `hear_linear` cache entry of `key` for this pass: `Ok(i)` if it is there, else
    /// `Err(i)` for a new entry whose two matrices (at `2 i`, `2 i + 1`) the caller fills.
    pub(super) fn hear_slot(&mut self, key: (u32, u32, u32)) -> Result<usize, usize> {
        if let Some(i) = self.hear_keys.iter().position(|&k| k == key) {
            return Ok(i);
        }
        let i = self.hear_keys.len();
        self.hear_keys.push(key);
        if self.hear_mats.len() < 2 * (i + 1) {
            self.hear_mats.resize_with(2 * (i + 1), || Mat::zeros(0, 0));
        }
        Err(i)
    }

    /// Exchange the running pass's state with lane `k`'s (a swap of vector headers).
    pub(super) fn swap_lane(&mut self, k: usize) {
        let l = &mut self.lanes[k];
        std::mem::swap(&mut self.grads, &mut l.grads);
        std::mem::swap(&mut self.grad_init, &mut l.grad_init);
        std::mem::swap(&mut self.quiet, &mut l.quiet);
        std::mem::swap(&mut self.sums, &mut l.sums);
    }

    /// Start a new forward pass over `params`. Parameter gradients are kept (they accumulate over
    /// passes until [`Tape::zero_param_grads`]), node values from the previous pass are dropped
    /// logically but their buffers are reused.
    pub fn graph<'a>(&'a mut self, params: &'a Params) -> Graph<'a> {
        self.nodes.clear();
        self.uses.clear();
        self.consumed.clear();
        self.u32s.clear();
        self.f32s.clear();
        self.vars.clear();
        self.param_nodes.clear();
        self.param_nodes.resize(params.len(), None);
        self.hear_keys.clear();
        if self.param_grads.len() != params.len()
            || self
                .param_grads
                .iter()
                .zip(params.values())
                .any(|(g, p)| g.shape() != p.shape())
        {
            self.param_grads = params.zeros_like();
        }
        Graph { tape: self, params }
    }

    /// Zero the accumulated parameter gradients.
    pub fn zero_param_grads(&mut self) {
        for g in &mut self.param_grads {
            g.fill(0.0);
        }
    }

    /// Gradients accumulated for each parameter (same order as [`Params`]).
    pub fn param_grads(&self) -> &[Mat] {
        &self.param_grads
    }

    /// Value of a non-parameter node of the last pass.
    pub fn value(&self, v: Var) -> &Mat {
        assert!(!self.consumed[v.index()], "value of a consumed node");
        &self.values[v.index()]
    }

    /// Number of nodes recorded by the last pass.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }
}

/// A forward pass in progress: the tape plus the parameters it reads.
pub struct Graph<'a> {
    pub(super) tape: &'a mut Tape,
    pub(super) params: &'a Params,
}

/// The value of node `v`: its buffer, or its parameter's value.
pub(super) fn val<'v>(nodes: &[Node], values: &'v [Mat], params: &'v Params, v: Var) -> &'v Mat {
    match nodes[v.index()].op {
        Op::Param(p) => params.get(p),
        _ => &values[v.index()],
    }
}

impl<'a> Graph<'a> {
    /// The parameter set this pass reads.
    pub fn params(&self) -> &Params {
        self.params
    }

    /// The value of any node, parameters included.
    pub fn value(&self, v: Var) -> &Mat {
        assert!(!self.tape.consumed[v.index()], "value of a consumed node");
        val(&self.tape.nodes, &self.tape.values, self.params, v)
    }

    /// Number of nodes so far: a mark for truncated backward passes.
    pub fn mark(&self) -> usize {
        self.tape.nodes.len()
    }

    pub(super) fn shape(&self, v: Var) -> (usize, usize) {
        let n = &self.tape.nodes[v.index()];
        (n.rows, n.cols)
    }

    pub(super) fn needs(&self, v: Var) -> bool {
        self.tape.nodes[v.index()].needs_grad
    }

    /// Record a node and hand back its (reshaped, not zeroed) output buffer, taken out of the
    /// tape so the op can read its inputs while writing it. Call [`Self::finish`] afterwards.
    pub(super) fn push(
        &mut self,
        op: Op,
        rows: usize,
        cols: usize,
        needs_grad: bool,
    ) -> (Var, Mat) {
        let t = &mut *self.tape;
        let i = t.nodes.len();
        t.nodes.push(Node {
            op,
            rows,
            cols,
            needs_grad,
        });
        t.uses.push(0);
        t.consumed.push(false);
        let (uses, consumed) = (&mut t.uses, &t.consumed);
        op.for_each_input(&t.vars, |x| {
            assert!(
                !consumed[x.index()],
                "node {} read after linear_acc_into took its buffer",
                x.index()
            );
            uses[x.index()] += 1;
        });
        if t.values.len() <= i {
            t.values.push(Mat::zeros(0, 0));
            t.grads.push(Mat::zeros(0, 0));
            t.grad_init.push(false);
        }
        let mut out = std::mem::take(&mut t.values[i]);
        reshape(&mut out, rows, cols, false);
        (Var(i as u32), out)
    }

    pub(super) fn finish(&mut self, v: Var, out: Mat) -> Var {
        self.tape.values[v.index()] = out;
        v
    }

    pub(super) fn vals(&self) -> (&[Node], &[Mat], &Params) {
        (&self.tape.nodes, &self.tape.values, self.params)
    }

    pub(super) fn span_u32(&mut self, data: &[u32]) -> Span {
        let start = self.tape.u32s.len() as u32;
        self.tape.u32s.extend_from_slice(data);
        Span {
            start,
            len: data.len() as u32,
        }
    }

    pub(super) fn span_f32(&mut self, data: &[f32]) -> Span {
        let start = self.tape.f32s.len() as u32;
        self.tape.f32s.extend_from_slice(data);
        Span {
            start,
            len: data.len() as u32,
        }
    }

    /// The cached transpose of `c` for this pass (at `2 i + 1`; nothing at `2 i`): index i.
    /// The backward's `C^T (w sum g)` reads it every step of every pass, where `gemm` would
    /// transpose C anew each time.
    pub(super) fn transposed(&mut self, c: Var) -> usize {
        let t = &mut *self.tape;
        let i = match t.hear_slot((c.0, c.0, u32::MAX)) {
            Ok(i) => return i,
            Err(i) => i,
        };
        let cv = val(&t.nodes, &t.values, self.params, c);
        transpose_into(&mut t.hear_mats[2 * i + 1], cv);
        i
    }

    // ----------------------------------------------------------------------------------------
    // Leaves

    /// A parameter as a node (recorded once per pass, then reused).
    pub fn param(&mut self, p: ParamId) -> Var {
        if let Some(v) = self.tape.param_nodes[p.0] {
            return v;
        }
        let (r, c) = self.params.get(p).shape();
        let (v, out) = self.push(Op::Param(p), r, c, true);
        let v = self.finish(v, out);
        self.tape.param_nodes[p.0] = Some(v);
        v
    }

    /// A constant input written in place by `fill` into a reused `rows x cols` buffer
    /// (whose previous contents are unspecified: `fill` must write every element).
    pub fn input_with(&mut self, rows: usize, cols: usize, fill: impl FnOnce(&mut Mat)) -> Var {
        let (v, mut out) = self.push(Op::Input, rows, cols, false);
        fill(&mut out);
        self.finish(v, out)
    }

    /// A constant input copied from `m`.
    pub fn input(&mut self, m: &Mat) -> Var {
        self.input_with(m.nrows(), m.ncols(), |o| o.copy_from(m))
    }

    /// A constant zero input.
    pub fn zeros(&mut self, rows: usize, cols: usize) -> Var {
        self.input_with(rows, cols, |o| o.fill(0.0))
    }

    /// A constant filled with `value` (the recurrent models start h and c at 0.1, original-code §4.1).
    pub fn constant(&mut self, rows: usize, cols: usize, value: f32) -> Var {
        self.input_with(rows, cols, |o| o.fill(value))
    }
}
