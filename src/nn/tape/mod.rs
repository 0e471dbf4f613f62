//! A reverse-mode autodiff tape of coarse, fused ops.
//!
//! Model code is written once as a forward pass on a [`Graph`]; every op runs eagerly and records
//! itself, and [`Graph::backward`] walks the record in reverse. The ops are deliberately coarse
//! (a whole linear layer, an embedding bag, the masked communication mean, the LSTM's
//! communication product [`Graph::hear_linear`], an LSTM cell) so that a CommNet step is a few
//! dozen nodes, not thousands.
//!
//! Speed rules (rust-stack-notes 2): a [`Tape`] is a workspace reused from step to step: node
//! values, gradients and the small index arenas keep their allocations, so after the first
//! forward nothing is allocated; every product goes through [`gemm`]; gradients are written with
//! `beta = 0` on their first contribution instead of zeroing buffers; `tanh` is the rational one.
//!
//! Layout: one column per agent (see [`super::tensor`]).

mod pool;

use super::kernel::{self, wide_fn};
use super::lstm_cell;
use super::params::{ParamId, Params};
use super::tensor::{
    Mat, fast_sigmoid, fast_tanh, gemm, gemm_cols, gemm_inner_cols, gemm_tn, kernel_transposes,
    reshape,
};
use pool::Spare;

/// A node of the tape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Var(u32);

impl Var {
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// A range in one of the tape's arenas.
#[derive(Clone, Copy, Debug)]
struct Span {
    start: u32,
    len: u32,
}

impl Span {
    fn range(self) -> std::ops::Range<usize> {
        self.start as usize..(self.start + self.len) as usize
    }
}

#[derive(Clone, Copy, Debug)]
enum Op {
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
        /// The graph is a partition into cliques (see [`clique_partition`]): computed as
        /// `w (sum over the clique - self)` instead of a gather over every edge.
        clique: bool,
    },
    /// `base + W x + C (M x) + b_W + b_C` with M a clique partition ([`Graph::hear_linear`]):
    /// column t of a clique with weight w is `(W - w C) x_t + w C S`, S the clique's column sum,
    /// so one product per column where `W x` and `C (M x)` took two.
    HearLinear {
        x: Var,
        w: Var,
        c: Var,
        bw: Option<Var>,
        bc: Option<Var>,
        base: Var,
        /// M in CSR form (the clique sums).
        offsets: Span,
        senders: Span,
        weights: Span,
        /// `[K, bounds (K + 1), cache index (K), columns grouped by class (N)]`: class k's
        /// columns are `cols[bounds[k]..bounds[k + 1]]` and take the cached `W - w_k C`.
        classes: Span,
    },
    LstmGates(Var),
    /// tanh(c) of the cell node right after it, written by the forward sweep for the
    /// backward's use (it is read 2-3 times per step under truncated BPTT, notes 4.3, and
    /// was re-evaluated each time). A store, not a function: it never receives a gradient.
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
    fn for_each_input(&self, vars: &[Var], mut f: impl FnMut(Var)) {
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
            Op::HearLinear {
                x,
                w,
                c,
                bw,
                bc,
                base,
                ..
            } => {
                [x, w, c, base].into_iter().for_each(&mut f);
                bw.into_iter().chain(bc).for_each(f);
            }
            Op::AddBias { x, b } => {
                f(x);
                f(b);
            }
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
}

#[derive(Clone, Copy, Debug)]
struct Node {
    op: Op,
    rows: usize,
    cols: usize,
    needs_grad: bool,
}

/// A communication graph in CSR form: receiver `r` hears senders
/// `senders[offsets[r]..offsets[r + 1]]` with the matching `weights`.
///
/// The communication mean of Eq. (2) is the weights 1/(J-1) over the other alive agents of the
/// same episode; local connectivity, Eq. (3), is 1/|N(j)| over the agents in range; the
/// fully-connected baseline's `sum` mode is weight 1. Building the graph is the model's business;
/// the op only applies it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CommGraph {
    offsets: Vec<u32>,
    senders: Vec<u32>,
    weights: Vec<f32>,
    /// Set by [`CommGraph::broadcast`], cleared by every other builder: the graph is a clique
    /// partition by construction, so [`Graph::comm`] can skip checking it (the check costs as
    /// much as the mean itself at 2,880 agents). Debug builds check anyway.
    cliques: bool,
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
    /// of notes 3.2): `groups[g]` is the column range of episode g; dead agents send and receive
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

/// The reusable workspace behind a [`Graph`]. One per thread.
#[derive(Default)]
pub struct Tape {
    nodes: Vec<Node>,
    /// How many operand slots of later nodes read each node: a node read once, as the base of
    /// a `linear_acc`, receives that node's output gradient unchanged (see `rides`).
    uses: Vec<u32>,
    /// The node's value buffer was taken over by a later node ([`Graph::linear_acc_into`]):
    /// reading it again is a bug, caught when the reader is recorded.
    consumed: Vec<bool>,
    values: Vec<Mat>,
    grads: Vec<Mat>,
    grad_init: Vec<bool>,
    u32s: Vec<u32>,
    f32s: Vec<f32>,
    vars: Vec<Var>,
    param_nodes: Vec<Option<Var>>,
    param_grads: Vec<Mat>,
    /// Scratch of ops (not part of the record): a column sum, a leader per column.
    tmp_f32: Vec<f32>,
    tmp_u32: Vec<u32>,
    /// Deferred parameter gradients (see [`Graph::set_defer_param_grads`]): per node, the sum of
    /// the output gradients its backward passes received, turned into dW = (sum g) x^T (or the
    /// embedding table's scatter) once by [`Graph::flush_param_grads`].
    defer: bool,
    deferred: Vec<Mat>,
    deferred_init: Vec<bool>,
    /// Per node, since the last flush: some backward pass left this node's deferred sum to its
    /// `linear_acc` base, whose own sum receives the very same gradient (the base's only reader
    /// is this node and hands it the buffer whole). In the LSTM's `E x + W h + C c` chain this
    /// keeps one sum of the 4d x N gradient instead of three identical copies.
    rides: Vec<bool>,
    deferred_nodes: Vec<u32>,
    /// [`Graph::hear_linear`]'s class matrices for this pass, `W - w C` and its transpose, made
    /// once per (W, C, w): the parameters cannot change while a [`Graph`] borrows them.
    hear_keys: Vec<(u32, u32, u32)>,
    hear_mats: Vec<Mat>,
    /// Its scratch: the clique sums and their product with C.
    hear_tmp: [Mat; 5],
    /// Its column lists with the gradient-free columns left out (see `live_columns`).
    live_cols: Vec<u32>,
    /// Which columns of an LSTM pre-activation's fresh gradient are exact zeros, as the cell's
    /// backward found (`quiet.0` = that node, or u32::MAX): its `hear_linear` reads this
    /// instead of scanning the gradient.
    quiet: (u32, Vec<bool>),
    /// The row sums of a gradient `hear_linear` handed whole to its base (`sums.0` = the base,
    /// or u32::MAX): the base's own bias takes them instead of summing the same 4d x N again.
    sums: (u32, Vec<f32>),
    /// The node gradients and side channels of the other passes of a
    /// [`Graph::backward_passes`] sweep, swapped in while their pass runs.
    lanes: Vec<Lane>,
    lane_tops: Vec<Option<usize>>,
    /// Node-gradient buffers no pass holds: a node's gradient is put here once its backward
    /// ran, and the next gradient to be written takes the most recent one that fits (see
    /// [`Spare`]).
    spare: Spare,
}

/// One pass's own state in a multi-pass sweep: what [`Tape`] holds for the running pass.
#[derive(Default)]
struct Lane {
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
    fn hear_slot(&mut self, key: (u32, u32, u32)) -> Result<usize, usize> {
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
    fn swap_lane(&mut self, k: usize) {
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
    tape: &'a mut Tape,
    params: &'a Params,
}

fn val<'v>(nodes: &[Node], values: &'v [Mat], params: &'v Params, v: Var) -> &'v Mat {
    match nodes[v.index()].op {
        Op::Param(p) => params.get(p),
        _ => &values[v.index()],
    }
}

/// Where backward writes the gradient of an input: its node buffer or its parameter's
/// accumulator. `Some((grad, first))`: `first` means the buffer holds garbage and must be
/// written, not added to.
struct Sink<'s> {
    nodes: &'s [Node],
    grads: &'s mut [Mat],
    init: &'s mut [bool],
    pgrads: &'s mut [Mat],
    /// The parameter-weight part of this node's gradient was deferred: skip dW (or the table).
    defer_w: bool,
    /// Index of the node being differentiated (the LSTM cell reads its h neighbour's gradient).
    self_index: usize,
    /// `hear_linear`'s class matrices and the parameters' transposes, with their keys.
    hear_mats: &'s [Mat],
    hear_keys: &'s [(u32, u32, u32)],
    hear_tmp: &'s mut [Mat; 5],
    live_cols: &'s mut Vec<u32>,
    quiet: &'s mut (u32, Vec<bool>),
    sums: &'s mut (u32, Vec<f32>),
    /// Operand slots reading each node (`Tape::uses`).
    uses: &'s [u32],
    spare: &'s mut Spare,
    /// The pass's lowest node: gradients of nodes below it would never be read (truncated
    /// BPTT's window ends there, notes 4.3), so they are not formed. Parameters still take
    /// theirs.
    lowest: usize,
}

impl<'s> Sink<'s> {
    /// The pass's cached transpose of `w` ([`Graph::transposed`]), if one was made.
    fn transpose_of(&self, w: Var) -> Option<&'s Mat> {
        let key = (w.0, w.0, u32::MAX);
        let i = self.hear_keys.iter().position(|&k| k == key)?;
        Some(&self.hear_mats[2 * i + 1])
    }

    /// Whether `v` takes a gradient in this pass (see [`Sink::get`]).
    fn wants(&self, v: Var) -> bool {
        let n = &self.nodes[v.index()];
        n.needs_grad && (matches!(n.op, Op::Param(_)) || v.index() >= self.lowest)
    }

    fn get(&mut self, v: Var) -> Option<(&mut Mat, bool)> {
        let n = &self.nodes[v.index()];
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
        let n = &self.nodes[v.index()];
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
    fn take(&mut self, v: Var) -> Option<(Mat, bool)> {
        self.get(v).map(|(m, first)| (std::mem::take(m), first))
    }

    fn restore(&mut self, v: Var, m: Mat) {
        match self.nodes[v.index()].op {
            Op::Param(p) => self.pgrads[p.0] = m,
            _ => self.grads[v.index()] = m,
        }
    }

    /// Whether `v` is a parameter (its gradient is an accumulator, never a node buffer).
    fn is_param(&self, v: Var) -> bool {
        matches!(self.nodes[v.index()].op, Op::Param(_))
    }

    /// Whether `v` takes a gradient that nothing has written yet (a node, not a parameter).
    fn is_fresh(&self, v: Var) -> bool {
        let n = &self.nodes[v.index()];
        n.needs_grad
            && !matches!(n.op, Op::Param(_))
            && !self.init[v.index()]
            && v.index() >= self.lowest
    }

    /// Like `get`, but zero-filled on first touch: for ops that write only part of the gradient.
    fn get_zeroed(&mut self, v: Var) -> Option<&mut Mat> {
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
fn put(dst: &mut f32, v: f32, first: bool) {
    if first { *dst = v } else { *dst += v }
}

/// Add the gradient `g` (same number of elements) to input `x`: hand the buffer over when it
/// is x's first contribution, else copy or add. `g` may hold garbage afterwards, so call this
/// last for a buffer, but it is left intact when it was not handed over.
fn pass_through(sink: &mut Sink<'_>, x: Var, g: &mut Mat) {
    if !sink.give(x, g) {
        add_into(sink, x, g);
    }
}

/// Add the gradient `g` to input `x` by copying (first contribution) or adding.
fn add_into(sink: &mut Sink<'_>, x: Var, g: &Mat) {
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

fn row_sums_into(g: &Mat, db: &mut Mat, first: bool) {
    let rows = g.nrows();
    if first {
        db.fill(0.0);
    }
    row_sums_add(rows, g.as_slice(), db.as_mut_slice());
}

wide_fn! {
    /// `db += ` the row sums of the column-major `g` with `rows` rows (a bias gradient).
    fn row_sums_add(rows: usize, g: &[f32], db: &mut [f32]) {
        for col in g.chunks_exact(rows.max(1)) {
            for (d, &x) in db.iter_mut().zip(col) {
                *d += x;
            }
        }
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

/// `out = M x` (or `out += M x` unless `first`) for the d x n columns of `x`, where M is a clique
/// partition (see [`clique_partition`]): column t of a clique T with weight w gets
/// `w (sum_{u in T} x_u - x_t)`, and columns in no clique get 0. M is symmetric, so the same
/// function is the op's forward and backward.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn clique_apply(
    d: usize,
    offs: &[u32],
    snd: &[u32],
    wts: &[f32],
    x: &[f32],
    out: &mut [f32],
    first: bool,
    sum: &mut Vec<f32>,
) {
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

/// The column sums of each clique of a clique partition (see [`clique_partition`]), into `out`
/// (d x cliques, in the order of their leaders), each scaled by the clique's weight when
/// `wts` is given: `hear_linear`'s S, and `w sum g` in its backward.
fn clique_sums(d: usize, offs: &[u32], snd: &[u32], wts: Option<&[f32]>, x: &[f32], out: &mut Mat) {
    let n = offs.len().saturating_sub(1);
    let count = (0..n).filter(|&r| is_leader(offs, snd, r)).count();
    reshape(out, d, count, false);
    clique_sums_into(d, offs, snd, wts, x, out.as_mut_slice());
}

wide_fn! {
    /// [`clique_sums`]' loop, 16 lanes wide on AVX-512, 8 on AVX2.
    fn clique_sums_into(
        d: usize,
        offs: &[u32],
        snd: &[u32],
        wts: Option<&[f32]>,
        x: &[f32],
        out: &mut [f32],
    ) {
        let n = offs.len().saturating_sub(1);
        let leads = (0..n).filter(|&r| is_leader(offs, snd, r));
        for (e, r) in leads.enumerate() {
            let a = offs[r] as usize;
            let o = &mut out[e * d..(e + 1) * d];
            o.copy_from_slice(&x[r * d..(r + 1) * d]);
            for &s in &snd[a..offs[r + 1] as usize] {
                for (o, &v) in o.iter_mut().zip(&x[s as usize * d..(s as usize + 1) * d]) {
                    *o += v;
                }
            }
            if let Some(w) = wts {
                let w = w[a];
                o.iter_mut().for_each(|v| *v *= w);
            }
        }
    }
}

/// Whether receiver r leads its clique: it has senders and comes before all of them.
#[inline]
fn is_leader(offs: &[u32], snd: &[u32], r: usize) -> bool {
    let a = offs[r] as usize;
    a < offs[r + 1] as usize && snd[a] as usize > r
}

wide_fn! {
    /// `out[:, t] += s_e p[:, e]` for every member t of clique e, with s_e the clique's weight
    /// when `weighted` and 1 otherwise: the clique term of `hear_linear` (weighted) and of its
    /// backward. With `bias`, the same pass adds it to every member and to each column of
    /// `lone` (those in no clique), so that every column gets it once.
    fn clique_spread(
        d: usize,
        graph: (&[u32], &[u32], &[f32]),
        p: &[f32],
        weighted: bool,
        bias: Option<&[f32]>,
        lone: &[u32],
        out: &mut [f32],
    ) {
        let (offs, snd, wts) = graph;
        let n = offs.len().saturating_sub(1);
        let leads = (0..n).filter(|&r| is_leader(offs, snd, r));
        for (e, r) in leads.enumerate() {
            let a = offs[r] as usize;
            let w = if weighted { wts[a] } else { 1.0 };
            let pe = &p[e * d..(e + 1) * d];
            let others = snd[a..offs[r + 1] as usize].iter().map(|&s| s as usize);
            for t in std::iter::once(r).chain(others) {
                let o = &mut out[t * d..(t + 1) * d];
                match bias {
                    Some(b) => {
                        for ((o, &v), &bb) in o.iter_mut().zip(pe).zip(b) {
                            *o += bb + w * v;
                        }
                    }
                    None => o.iter_mut().zip(pe).for_each(|(o, &v)| *o += w * v),
                }
            }
        }
        if let Some(b) = bias {
            for &t in lone {
                let t = t as usize;
                for (o, &bb) in out[t * d..(t + 1) * d].iter_mut().zip(b) {
                    *o += bb;
                }
            }
        }
    }
}

/// The weight gradients of a `hear_linear` node for output gradient `g` and input `x`,
/// transposed, into `tmp[3]` (dW^T = x g^T) and `tmp[4]` (dC^T = (M x) g^T); `tmp[0..3]` are
/// scratch. Why by class: with class k's columns X_k, G_k and weight w_k, dW^T = sum_k X_k G_k^T
/// and, as M x = w (S - x) on a clique, dC^T = sum_e S_e (w_e sum_{t in e} g_t)^T -
/// sum_k w_k X_k G_k^T. So one product per column serves both, where `g x^T` and `g (M x)^T`
/// took two: the last of the step's product pairs that the clique algebra halves.
fn hear_weight_grads(
    g: &Mat,
    x: &Mat,
    lay: &[u32],
    (offs, snd, wts): (&[u32], &[u32], &[f32]),
    tmp: &mut [Mat; 5],
    live: &mut Vec<u32>,
) {
    let (d_out, d_in) = (g.nrows(), x.nrows());
    let (k, bounds, _, cols) = class_layout(lay);
    let [sums, ssum, part, dwt, dct] = tmp;
    reshape(dwt, d_in, d_out, false);
    reshape(dct, d_in, d_out, false);
    reshape(part, d_in, d_out, false);
    dwt.as_mut_slice().fill(0.0);
    // The clique term first: dC^T = S (w sum g)^T.
    clique_sums(d_out, offs, snd, Some(wts), g.as_slice(), sums);
    clique_sums(d_in, offs, snd, None, x.as_slice(), ssum);
    gemm(dct, 1.0, ssum, false, sums, true, 0.0);
    for class in 0..k {
        let cc = &cols[bounds[class] as usize..bounds[class + 1] as usize];
        let wk = class_weight_of(cc, offs, wts);
        if wk == 0.0 {
            live_columns(g, cc, live);
            gemm_inner_cols(dwt, 1.0, x, g, live, 1.0);
        } else {
            gemm_inner_cols(part, 1.0, x, g, cc, 0.0);
            kernel::zip3(
                dwt.as_mut_slice(),
                part.as_slice(),
                part.as_slice(),
                |o, p, _| o + p,
            );
            kernel::zip3(
                dct.as_mut_slice(),
                part.as_slice(),
                part.as_slice(),
                |o, p, _| o - wk * p,
            );
        }
    }
}

/// The columns of `cc` where `g` is not all zero, into `live`. Used on the class of weight 0
/// (dead slots and lone agents): under truncated BPTT a parked slot whose car has gone gets no
/// gradient until a later step of the pass re-uses it, often never (notes 3.2 point 5, 4.3),
/// and its products would only add exact zeros.
fn live_columns(g: &Mat, cc: &[u32], live: &mut Vec<u32>) {
    let r = g.nrows().max(1);
    let gs = g.as_slice();
    live.clear();
    for &j in cc {
        if !lstm_cell::is_zero(&gs[j as usize * r..][..r]) {
            live.push(j);
        }
    }
}

/// The weight of the class whose columns are `cc` (all share it): their clique's, or 0.
fn class_weight_of(cc: &[u32], offs: &[u32], wts: &[f32]) -> f32 {
    cc.first().map_or(0.0, |&r| {
        let a = offs[r as usize] as usize;
        if a == offs[r as usize + 1] as usize {
            0.0
        } else {
            wts[a]
        }
    })
}

/// A recorded communication graph's CSR arrays (offsets, senders, weights) out of the tape's
/// arenas.
fn csr<'a>(
    u32s: &'a [u32],
    f32s: &'a [f32],
    spans: [Span; 3],
) -> (&'a [u32], &'a [u32], &'a [f32]) {
    let [o, s, w] = spans;
    (&u32s[o.range()], &u32s[s.range()], &f32s[w.range()])
}

/// `hear_linear`'s class layout: (K, bounds, cache indices, grouped columns).
fn class_layout(lay: &[u32]) -> (usize, &[u32], &[u32], &[u32]) {
    let k = lay[0] as usize;
    (k, &lay[1..k + 2], &lay[k + 2..2 * k + 3], &lay[2 * k + 3..])
}

/// `dst += src^T` (or `dst = src^T` when `first`).
fn add_transposed(dst: &mut Mat, src: &Mat, first: bool) {
    let (r, q) = dst.shape();
    assert_eq!(src.shape(), (q, r), "add_transposed: shapes");
    let (d, s) = (dst.as_mut_slice(), src.as_slice());
    for j in 0..q {
        for i in 0..r {
            let v = s[j + i * q];
            if first {
                d[i + j * r] = v;
            } else {
                d[i + j * r] += v;
            }
        }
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

    fn shape(&self, v: Var) -> (usize, usize) {
        let n = &self.tape.nodes[v.index()];
        (n.rows, n.cols)
    }

    fn needs(&self, v: Var) -> bool {
        self.tape.nodes[v.index()].needs_grad
    }

    /// Record a node and hand back its (reshaped, not zeroed) output buffer, taken out of the
    /// tape so the op can read its inputs while writing it. Call [`Self::finish`] afterwards.
    fn push(&mut self, op: Op, rows: usize, cols: usize, needs_grad: bool) -> (Var, Mat) {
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

    fn finish(&mut self, v: Var, out: Mat) -> Var {
        self.tape.values[v.index()] = out;
        v
    }

    fn vals(&self) -> (&[Node], &[Mat], &Params) {
        (&self.tape.nodes, &self.tape.values, self.params)
    }

    fn span_u32(&mut self, data: &[u32]) -> Span {
        let start = self.tape.u32s.len() as u32;
        self.tape.u32s.extend_from_slice(data);
        Span {
            start,
            len: data.len() as u32,
        }
    }

    fn span_f32(&mut self, data: &[f32]) -> Span {
        let start = self.tape.f32s.len() as u32;
        self.tape.f32s.extend_from_slice(data);
        Span {
            start,
            len: data.len() as u32,
        }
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

    /// A constant filled with `value` (the recurrent models start h and c at 0.1, notes 3.1).
    pub fn constant(&mut self, rows: usize, cols: usize, value: f32) -> Var {
        self.input_with(rows, cols, |o| o.fill(value))
    }

    // ----------------------------------------------------------------------------------------
    // Layers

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
    /// `E x + W h + C m` chain, where the copies were 3 % of an LSTM update). The backward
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
    /// observation vector x (notes section 1), at the cost of the active words only.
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

    /// Stack the feature rows of `parts` (all with the same number of columns).
    pub fn concat(&mut self, parts: &[Var]) -> Var {
        let n = self.shape(parts[0]).1;
        let rows: usize = parts.iter().map(|&p| self.shape(p).0).sum();
        assert!(
            parts.iter().all(|&p| self.shape(p).1 == n),
            "concat: column counts differ"
        );
        let ng = parts.iter().any(|&p| self.needs(p));
        let start = self.tape.vars.len() as u32;
        self.tape.vars.extend_from_slice(parts);
        let span = Span {
            start,
            len: parts.len() as u32,
        };
        let (v, mut out) = self.push(Op::Concat { parts: span }, rows, n, ng);
        let (nodes, values, params) = self.vals();
        let mut r0 = 0;
        for &p in &self.tape.vars[span.range()] {
            let pv = val(nodes, values, params, p);
            let pr = pv.nrows();
            for j in 0..n {
                out.as_mut_slice()[j * rows + r0..j * rows + r0 + pr]
                    .copy_from_slice(&pv.as_slice()[j * pr..(j + 1) * pr]);
            }
            r0 += pr;
        }
        self.finish(v, out)
    }

    /// Rows `start..start + len` of `x`.
    pub fn slice_rows(&mut self, x: Var, start: usize, len: usize) -> Var {
        let (r, n) = self.shape(x);
        assert!(start + len <= r, "slice_rows: {start}+{len} > {r}");
        let ng = self.needs(x);
        let (v, mut out) = self.push(Op::Slice { x, start }, len, n, ng);
        let (nodes, values, params) = self.vals();
        let xv = val(nodes, values, params, x).as_slice();
        for j in 0..n {
            out.as_mut_slice()[j * len..(j + 1) * len]
                .copy_from_slice(&xv[j * r + start..j * r + start + len]);
        }
        self.finish(v, out)
    }

    /// The same data seen as a `rows x cols` matrix (column-major order is kept). With one column
    /// per agent and an episode's agents adjacent, a d x (B J) matrix reshaped to (d J) x B puts
    /// each episode's whole state in one column: that is how the fully-connected baseline's
    /// fixed-size T is applied.
    pub fn reshape(&mut self, x: Var, rows: usize, cols: usize) -> Var {
        let (r, c) = self.shape(x);
        assert_eq!(r * c, rows * cols, "reshape: sizes differ");
        let ng = self.needs(x);
        let (v, mut out) = self.push(Op::Reshape(x), rows, cols, ng);
        let (nodes, values, params) = self.vals();
        out.as_mut_slice()
            .copy_from_slice(val(nodes, values, params, x).as_slice());
        self.finish(v, out)
    }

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
        let clique = if graph.is_broadcast() && !cfg!(debug_assertions) {
            true
        } else {
            let mut leader = std::mem::take(&mut self.tape.tmp_u32);
            let c = clique_partition(&graph.offsets, &graph.senders, &graph.weights, &mut leader);
            self.tape.tmp_u32 = leader;
            debug_assert!(
                c || !graph.is_broadcast(),
                "a broadcast graph is a clique partition"
            );
            c
        };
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
            clique_apply_fast(d, offs, snd, wts, hv, out.as_mut_slice(), true, &mut sum);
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

    /// `base + W x + C comm(x) + b_W + b_C`, the recurrent CommNet-LSTM step's pre-activation
    /// `E x + W h + C mean_{j != i} h_j` (notes 3.2: the LSTM's C acts after the mean), where
    /// nothing else reads `base`, now or later (as for [`Self::linear_acc_into`]).
    ///
    /// Why one op: on the broadcast graph of Eq. (2) the mean is `w (S - h_t)` over a clique
    /// with weight w = 1/(n - 1) and column sum S, so a column's pre-activation is
    /// `(W - w C) h_t + w C S`: one product per column with the matrix of its class (a clique
    /// weight, or 0 for the dead and the alone), plus one per clique, where `W h` and `C mean(h)`
    /// took two per column. The backward pass is the transpose, `dh_t = (W - w C)^T g_t +
    /// C^T (w sum_{u in clique} g_u)`, so every truncated-BPTT pass (notes 4.3) saves a product
    /// per column too, and so do the weight gradients (see `hear_weight_grads`). The results
    /// equal the two-product form's up to float rounding. Graphs that are not clique partitions
    /// (local range, Eq. 3) are computed in the two-product form.
    #[allow(clippy::too_many_arguments)]
    pub fn hear_linear(
        &mut self,
        x: Var,
        w: Var,
        c: Var,
        bw: Option<Var>,
        bc: Option<Var>,
        base: Var,
        graph: &CommGraph,
    ) -> Var {
        let clique = if graph.is_broadcast() && !cfg!(debug_assertions) {
            true
        } else {
            let mut leader = std::mem::take(&mut self.tape.tmp_u32);
            let c = clique_partition(&graph.offsets, &graph.senders, &graph.weights, &mut leader);
            self.tape.tmp_u32 = leader;
            c
        };
        if !clique {
            let pre = self.linear_acc_into(x, w, bw, base);
            let heard = self.comm(x, graph);
            return self.linear_acc_into(heard, c, bc, pre);
        }
        let (d_out, d_in) = self.shape(w);
        let (xr, n) = self.shape(x);
        assert_eq!(
            xr, d_in,
            "hear_linear: W is {d_out}x{d_in} but x has {xr} rows"
        );
        assert_eq!(self.shape(c), (d_out, d_in), "hear_linear: C's shape");
        assert_eq!(self.shape(base), (d_out, n), "hear_linear: base shape");
        // Group the columns by class: the weight of their clique, or 0 without one.
        let (offs, wts) = (&graph.offsets, &graph.weights);
        let class_weight = |r: usize| {
            let a = offs[r] as usize;
            if a == offs[r + 1] as usize {
                0.0
            } else {
                wts[a]
            }
        };
        let mut keys = std::mem::take(&mut self.tape.tmp_f32);
        keys.clear();
        let mut counts = std::mem::take(&mut self.tape.tmp_u32);
        counts.clear();
        for r in 0..n {
            let wr = class_weight(r);
            match keys.iter().position(|&k| k.to_bits() == wr.to_bits()) {
                Some(k) => counts[k] += 1,
                None => {
                    keys.push(wr);
                    counts.push(1);
                }
            }
        }
        let n_classes = keys.len();
        let mut layout = Vec::new();
        std::mem::swap(&mut layout, &mut self.tape.u32s);
        let start = layout.len();
        layout.push(n_classes as u32);
        let mut at = 0u32;
        layout.push(0);
        for &k in &counts {
            at += k;
            layout.push(at);
        }
        for &wk in &keys {
            layout.push(self.class_matrix(w, c, wk) as u32);
        }
        // C^T for the backward's clique term, after the class matrices.
        layout.push(self.transposed(c) as u32);
        let cols0 = layout.len();
        layout.resize(cols0 + n, 0);
        // Counting sort, stable: class k fills cols[bounds[k]..], column order kept within.
        let mut next = std::mem::take(&mut counts);
        next.clear();
        next.extend_from_slice(&layout[start + 1..start + 1 + n_classes]);
        for r in 0..n {
            let wr = class_weight(r);
            let k = keys
                .iter()
                .position(|&k| k.to_bits() == wr.to_bits())
                .unwrap_or(0);
            layout[cols0 + next[k] as usize] = r as u32;
            next[k] += 1;
        }
        self.tape.tmp_u32 = next;
        self.tape.tmp_f32 = keys;
        let classes = Span {
            start: start as u32,
            len: (layout.len() - start) as u32,
        };
        self.tape.u32s = layout;
        let offsets = self.span_u32(&graph.offsets);
        let senders = self.span_u32(&graph.senders);
        let weights = self.span_f32(&graph.weights);
        let ng = [x, w, c, base].iter().any(|&v| self.needs(v))
            || bw.is_some_and(|b| self.needs(b))
            || bc.is_some_and(|b| self.needs(b));
        let op = Op::HearLinear {
            x,
            w,
            c,
            bw,
            bc,
            base,
            offsets,
            senders,
            weights,
            classes,
        };
        let (v, mut out) = self.push(op, d_out, n, ng);
        let t = &mut *self.tape;
        if matches!(
            t.nodes[base.index()].op,
            Op::Linear { .. } | Op::EmbedBag { .. } | Op::HearLinear { .. }
        ) {
            std::mem::swap(&mut out, &mut t.values[base.index()]);
            t.consumed[base.index()] = true;
        } else {
            let b = val(&t.nodes, &t.values, self.params, base);
            out.as_mut_slice().copy_from_slice(b.as_slice());
        }
        let (nodes, values, params) = (&t.nodes, &t.values, self.params);
        let v_of = |u: Var| val(nodes, values, params, u);
        // The biases summed once, for the single pass below.
        let bsum = &mut t.tmp_f32;
        bsum.clear();
        bsum.resize(d_out, 0.0);
        for b in [bw, bc].into_iter().flatten() {
            bsum.iter_mut()
                .zip(v_of(b).as_slice())
                .for_each(|(o, &x)| *o += x);
        }
        let (offs, snd, wts) = csr(&t.u32s, &t.f32s, [offsets, senders, weights]);
        let xv = v_of(x);
        let lay = &t.u32s[classes.range()];
        let (k, bounds, mats, cols) = class_layout(lay);
        // w C S for each clique, added to its members with the biases; the biases alone to the
        // columns of class weight 0 (no clique).
        let [sums, prods, ..] = &mut t.hear_tmp;
        clique_sums(d_in, offs, snd, None, xv.as_slice(), sums);
        reshape(prods, d_out, sums.ncols(), false);
        gemm(prods, 1.0, v_of(c), false, sums, false, 0.0);
        let lone = (0..k)
            .map(|class| &cols[bounds[class] as usize..bounds[class + 1] as usize])
            .find(|cc| class_weight_of(cc, offs, wts) == 0.0)
            .unwrap_or(&[]);
        let graph = (offs, snd, wts);
        let (p, o) = (prods.as_slice(), out.as_mut_slice());
        clique_spread(d_out, graph, p, true, Some(bsum), lone, o);
        for class in 0..k {
            let a = &t.hear_mats[2 * mats[class] as usize];
            let cc = &cols[bounds[class] as usize..bounds[class + 1] as usize];
            gemm_cols(&mut out, 1.0, a, xv, cc, 1.0);
        }
        self.finish(v, out)
    }

    /// The cached transpose of `c` for this pass (at `2 i + 1`; nothing at `2 i`): index i.
    /// The backward's `C^T (w sum g)` reads it every step of every pass, where `gemm` would
    /// transpose C anew each time.
    fn transposed(&mut self, c: Var) -> usize {
        let t = &mut *self.tape;
        let i = match t.hear_slot((c.0, c.0, u32::MAX)) {
            Ok(i) => return i,
            Err(i) => i,
        };
        let cv = val(&t.nodes, &t.values, self.params, c);
        let (r, q) = cv.shape();
        let at = &mut t.hear_mats[2 * i + 1];
        reshape(at, q, r, false);
        for j in 0..q {
            for row in 0..r {
                at[(j, row)] = cv[(row, j)];
            }
        }
        i
    }

    /// The cached `W - w C` of this pass (at `2 i`) and its transpose (at `2 i + 1`): index i.
    fn class_matrix(&mut self, w: Var, c: Var, wk: f32) -> usize {
        let t = &mut *self.tape;
        let i = match t.hear_slot((w.0, c.0, wk.to_bits())) {
            Ok(i) => return i,
            Err(i) => i,
        };
        let (wv, cv) = (
            val(&t.nodes, &t.values, self.params, w),
            val(&t.nodes, &t.values, self.params, c),
        );
        let (r, q) = wv.shape();
        let (a, at) = t.hear_mats[2 * i..2 * i + 2].split_at_mut(1);
        let (a, at) = (&mut a[0], &mut at[0]);
        reshape(a, r, q, false);
        reshape(at, q, r, false);
        for j in 0..q {
            for row in 0..r {
                let e = wv[(row, j)] - wk * cv[(row, j)];
                a[(row, j)] = e;
                at[(j, row)] = e;
            }
        }
        i
    }

    /// One LSTM cell (notes 3.1) from the 4d x N pre-activation, blocks in the original code's
    /// order [forget, input, output, candidate], and the previous cell state: returns (h, c) with
    /// c = f * c_prev + i * g and h = tanh(c) * o, where f, i, o are sigmoids and g a tanh.
    ///
    /// It is three nodes (gate activations, c, h) built back to back, but one backward sweep
    /// (`lstm_cell::cell_backward`): the backward sweep skips h's node and c's node reads dh
    /// from it, adds h's share to dc and forms the whole pre-activation gradient, all four
    /// blocks, and dc_prev. That saves zeroing and re-reading the 4d x N gate gradient (about a
    /// fifth of an LSTM step) and, since session 10, re-reading each column's activations in
    /// three loops (see docs/results.md). The forward is one sweep as well
    /// (`lstm_cell::step_forward`: each column's gates, c and h while its gates are in L1),
    /// and when `pre` is a layer's output read by nothing else, the gates are written over it:
    /// `pre` is then consumed (reading it later panics, as for [`Self::linear_acc_into`]'s
    /// base). The gate node never receives a gradient, so it is not exposed.
    pub fn lstm(&mut self, pre: Var, c_prev: Var) -> (Var, Var) {
        let (r, n) = self.shape(pre);
        assert_eq!(r % 4, 0, "lstm: pre-activation rows must be 4d");
        let d = r / 4;
        assert_eq!(self.shape(c_prev), (d, n), "lstm: c_prev shape");
        // Three nodes (gates, c, h; h right after c, see `lstm_partner`), one forward sweep.
        let ng = self.needs(pre);
        let (gates, mut gv) = self.push(Op::LstmGates(pre), r, n, ng);
        // A pre-activation read by the gates alone, of an op whose backward does not read its
        // own value (as for `linear_acc_into`), is not needed once the gates are formed: they
        // are written over it, column by column, while it is in L1 (`pre` is then consumed).
        let t = &mut *self.tape;
        let in_place = t.uses[pre.index()] == 1
            && matches!(
                t.nodes[pre.index()].op,
                Op::Linear { .. } | Op::EmbedBag { .. } | Op::HearLinear { .. }
            );
        if in_place {
            std::mem::swap(&mut gv, &mut t.values[pre.index()]);
            t.consumed[pre.index()] = true;
        }
        let (tanh, mut tv) = self.push(Op::LstmTanh, d, n, false);
        let ng = self.needs(gates) || self.needs(c_prev);
        let (c, mut cv) = self.push(
            Op::LstmCell {
                gates,
                c_prev,
                tanh,
            },
            d,
            n,
            ng,
        );
        let ng = self.needs(gates) || self.needs(c);
        let (h, mut hv) = self.push(Op::LstmHidden { gates, c }, d, n, ng);
        let (nodes, values, params) = self.vals();
        let (pv, cpv) = (
            if in_place {
                &[][..]
            } else {
                val(nodes, values, params, pre).as_slice()
            },
            val(nodes, values, params, c_prev).as_slice(),
        );
        lstm_cell::step_forward(
            d,
            pv,
            cpv,
            gv.as_mut_slice(),
            cv.as_mut_slice(),
            tv.as_mut_slice(),
            hv.as_mut_slice(),
        );
        self.finish(gates, gv);
        self.finish(tanh, tv);
        self.finish(c, cv);
        self.finish(h, hv);
        (h, c)
    }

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

    /// Columns of `x` picked by `idx` (repeats allowed): `out[:, c] = x[:, idx[c]]`. The rollout
    /// uses it to carry recurrent state between steps whose column sets differ, so that slots
    /// which never held a car share one column (see `train::rollout`); the backward pass sums
    /// the gradients of repeated columns.
    pub fn gather_cols(&mut self, x: Var, idx: &[u32]) -> Var {
        let (r, n) = self.shape(x);
        assert!(
            idx.iter().all(|&i| (i as usize) < n),
            "gather_cols: index out of range"
        );
        let span = self.span_u32(idx);
        let ng = self.needs(x);
        let identity = idx.len() == n && idx.iter().enumerate().all(|(c, &i)| i as usize == c);
        let op = Op::GatherCols {
            x,
            idx: span,
            identity,
        };
        let (v, mut out) = self.push(op, r, idx.len(), ng);
        let (nodes, values, params) = self.vals();
        let xv = val(nodes, values, params, x).as_slice();
        // One copy per run of consecutive source columns: the carried LSTM state keeps its
        // order from step to step but for arrivals, and a copy per 50-float column was mostly
        // the call.
        let ids = &self.tape.u32s[span.range()];
        let o = out.as_mut_slice();
        let mut c = 0;
        while c < ids.len() {
            let i = ids[c] as usize;
            let mut run = 1;
            while c + run < ids.len() && ids[c + run] as usize == i + run {
                run += 1;
            }
            o[c * r..(c + run) * r].copy_from_slice(&xv[i * r..(i + run) * r]);
            c += run;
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

    // ----------------------------------------------------------------------------------------
    // Backward

    /// Backpropagate from the scalar `loss` through the whole tape, accumulating into the
    /// parameter gradients.
    pub fn backward(&mut self, loss: Var) {
        self.backward_from(&[loss], 0);
    }

    /// Defer the weight gradients of parameter layers (linear W, embedding tables) while on:
    /// each backward pass adds a node's output gradient into a per-node sum instead of forming
    /// dW = g x^T, and [`Graph::flush_param_grads`] forms (sum g) x^T once. Exact by linearity,
    /// and the point of it for truncated BPTT (notes 4.3): there every step is covered by 2-3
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
                    let acc = &t.deferred[j];
                    match node.op {
                        Op::Linear { x, .. } => {
                            let xv = val(&t.nodes, &t.values, self.params, x);
                            gemm(&mut t.param_grads[p], 1.0, acc, false, xv, true, 1.0);
                        }
                        Op::HearLinear {
                            x,
                            c,
                            bw,
                            bc,
                            offsets,
                            senders,
                            weights,
                            classes,
                            ..
                        } => {
                            // Parameter biases were left to this flush (see the backward).
                            let biases = [bw, bc].into_iter().flatten();
                            let deferred_b = |b: Var| matches!(t.nodes[b.index()].op, Op::Param(_));
                            if biases.clone().all(deferred_b) {
                                t.tmp_f32.clear();
                                t.tmp_f32.resize(node.rows, 0.0);
                                row_sums_add(node.rows, acc.as_slice(), &mut t.tmp_f32);
                                for b in biases.filter(|b| t.nodes[b.index()].needs_grad) {
                                    let Op::Param(pb) = t.nodes[b.index()].op else {
                                        unreachable!("checked above")
                                    };
                                    let db = t.param_grads[pb.0].as_mut_slice();
                                    db.iter_mut().zip(&t.tmp_f32).for_each(|(o, &v)| *o += v);
                                }
                                // These are the sums of the base's own deferred sum when we
                                // rode on it: its bias takes them at its flush.
                                if j != i {
                                    t.sums.1.clear();
                                    t.sums.1.extend_from_slice(&t.tmp_f32);
                                    t.sums.0 = j as u32;
                                }
                            }
                            let xv = val(&t.nodes, &t.values, self.params, x);
                            let graph = csr(&t.u32s, &t.f32s, [offsets, senders, weights]);
                            let lay = &t.u32s[classes.range()];
                            hear_weight_grads(
                                acc,
                                xv,
                                lay,
                                graph,
                                &mut t.hear_tmp,
                                &mut t.live_cols,
                            );
                            let Op::Param(pc) = t.nodes[c.index()].op else {
                                unreachable!("deferred hear_linear without a C parameter")
                            };
                            let [.., dwt, dct] = &t.hear_tmp;
                            add_transposed(&mut t.param_grads[p], dwt, false);
                            add_transposed(&mut t.param_grads[pc.0], dct, false);
                        }
                        Op::EmbedBag {
                            offsets, idx, bias, ..
                        } => {
                            let d = node.rows;
                            if let Some(b) = bias
                                && let Op::Param(pb) = t.nodes[b.index()].op
                                && t.nodes[b.index()].needs_grad
                            {
                                let db = t.param_grads[pb.0].as_mut_slice();
                                if t.sums.0 as usize == j {
                                    db.iter_mut().zip(&t.sums.1).for_each(|(o, &v)| *o += v);
                                } else {
                                    row_sums_add(d, acc.as_slice(), db);
                                }
                            }
                            let (offs, ids) = (&t.u32s[offsets.range()], &t.u32s[idx.range()]);
                            kernel::embed_scatter(
                                d,
                                offs,
                                ids,
                                acc.as_slice(),
                                t.param_grads[p].as_mut_slice(),
                            );
                        }
                        _ => {}
                    }
                }
                match t.nodes[j].op {
                    Op::Linear { base: Some(b), .. } | Op::HearLinear { base: b, .. }
                        if t.rides[j] =>
                    {
                        j = b.index()
                    }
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
    /// with index >= `lowest`: gradients stop at that mark. Truncated BPTT (notes 4.3) needs one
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
    /// before moving on. Why: truncated BPTT (notes 4.3) crosses each step 2-3 times, and a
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
            let rides = match node.op {
                Op::Linear { base: Some(b), .. } | Op::HearLinear { base: b, .. } => {
                    let bi = b.index();
                    bi >= lowest
                        && t.uses[bi] == 1
                        && !t.grad_init[bi]
                        && defer_target(&t.nodes, t.nodes[bi]).is_some()
                }
                _ => false,
            };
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
        let mut sink = Sink {
            nodes: &t.nodes,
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
        let (y, values) = (&t.values[i], &t.values[..]);
        let (u, f, vars) = (&t.u32s[..], &t.f32s[..], &t.vars[..]);
        let tmp = &mut t.tmp_f32;
        backward_op_fast(
            node,
            &mut g,
            y,
            values,
            self.params,
            u,
            f,
            vars,
            &mut sink,
            tmp,
        );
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

wide_fn! {
    /// [`backward_op`] with wide (AVX-512 and AVX2) builds, so its elementwise loops (activation
    /// derivatives, the embedding-bag scatter, the communication mean) run 16 or 8 lanes wide;
    /// same operations in the same order, so bit-identical results.
    #[allow(clippy::too_many_arguments)]
    fn backward_op_fast(
        node: Node,
        g: &mut Mat,
        y: &Mat,
        values: &[Mat],
        params: &Params,
        u32s: &[u32],
        f32s: &[f32],
        vars: &[Var],
        sink: &mut Sink<'_>,
        tmp: &mut Vec<f32>,
    ) {
        backward_op(node, g, y, values, params, u32s, f32s, vars, sink, tmp)
    }
}

wide_fn! {
    /// [`clique_apply`] with wide builds (see [`backward_op_fast`]).
    #[allow(clippy::too_many_arguments)]
    fn clique_apply_fast(
        d: usize,
        offs: &[u32],
        snd: &[u32],
        wts: &[f32],
        x: &[f32],
        out: &mut [f32],
        first: bool,
        sum: &mut Vec<f32>,
    ) {
        clique_apply(d, offs, snd, wts, x, out, first, sum)
    }
}

/// The cell node whose backward also does this one's, when node `i` is an LSTM hidden state
/// (built right after its cell by [`Graph::lstm`]).
fn lstm_partner(nodes: &[Node], i: usize) -> Option<usize> {
    match nodes.get(i)?.op {
        Op::LstmHidden { c, .. } if c.index() + 1 == i => Some(c.index()),
        _ => None,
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
        Op::HearLinear { w, c, .. } => match nodes[c.index()] {
            Node {
                op: Op::Param(_),
                needs_grad: true,
                ..
            } => w,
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

/// dW = g x^T, dx = W^T g, db = row sums of g (a linear layer's backward, whatever its base).
#[inline(always)]
fn linear_backward(
    sink: &mut Sink<'_>,
    g: &Mat,
    xv: &Mat,
    wv: &Mat,
    x: Var,
    w: Var,
    b: Option<Var>,
) {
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

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn backward_op(
    node: Node,
    g: &mut Mat,
    y: &Mat,
    values: &[Mat],
    params: &Params,
    u32s: &[u32],
    f32s: &[f32],
    vars: &[Var],
    sink: &mut Sink<'_>,
    tmp: &mut Vec<f32>,
) {
    let nodes = sink.nodes;
    let v = |x: Var| val(nodes, values, params, x);
    // Pass-through ops hand the incoming buffer itself to one input (Sink::give) instead of
    // copying it; everything they need from `g` is read before that.
    match node.op {
        Op::AddBias { x, b } => {
            if let Some((db, first)) = sink.get(b) {
                row_sums_into(g, db, first);
            }
            pass_through(sink, x, g);
            return;
        }
        Op::Add(a, b) => {
            // Copy or add into one input, then hand the buffer to the other (a == b works:
            // the second sees the first's contribution and adds).
            let (copy, give) = if a != b && !sink.is_fresh(a) && sink.is_fresh(b) {
                (a, b)
            } else {
                (b, a)
            };
            add_into(sink, copy, g);
            pass_through(sink, give, g);
            return;
        }
        Op::Reshape(x)
        | Op::GatherCols {
            x, identity: true, ..
        } => {
            pass_through(sink, x, g);
            return;
        }
        Op::Linear {
            x,
            w,
            b,
            base: Some(base),
        } => {
            linear_backward(sink, g, v(x), v(w), x, w, b);
            pass_through(sink, base, g);
            return;
        }
        Op::HearLinear {
            x,
            w,
            c,
            bw,
            bc,
            base,
            offsets,
            senders,
            weights,
            classes,
        } => {
            // Both biases take the row sums of g: formed once, or at the flush from the summed
            // passes when they are parameters and the weights are deferred.
            tmp.clear();
            tmp.resize(node.rows, 0.0);
            let defer_b = sink.defer_w && [bw, bc].into_iter().flatten().all(|b| sink.is_param(b));
            if !defer_b {
                row_sums_add(node.rows, g.as_slice(), tmp);
            }
            for b in [bw, bc].into_iter().flatten().filter(|_| !defer_b) {
                if let Some((db, first)) = sink.get(b) {
                    let db = db.as_mut_slice();
                    if first {
                        db.copy_from_slice(tmp);
                    } else {
                        db.iter_mut().zip(tmp.iter()).for_each(|(o, &x)| *o += x);
                    }
                }
            }
            let (offs, snd, wts) = csr(u32s, f32s, [offsets, senders, weights]);
            let lay = &u32s[classes.range()];
            if !sink.defer_w {
                let live = &mut *sink.live_cols;
                hear_weight_grads(g, v(x), lay, (offs, snd, wts), sink.hear_tmp, live);
                let mut parts = std::mem::take(sink.hear_tmp);
                for (p, part) in [(w, &parts[3]), (c, &parts[4])] {
                    if let Some((dp, first)) = sink.get(p) {
                        add_transposed(dp, part, first);
                    }
                }
                std::mem::swap(sink.hear_tmp, &mut parts);
            }
            let (k, bounds, mats, cols) = class_layout(lay);
            let hear_mats = sink.hear_mats;
            // C^T (w sum_u g_u) per clique, computed before dx is borrowed (and not at all at
            // a truncated pass's lowest step, whose dx nothing reads).
            let mut prods = std::mem::take(&mut sink.hear_tmp[1]);
            if sink.wants(x) {
                let sums = &mut sink.hear_tmp[0];
                clique_sums(node.rows, offs, snd, Some(wts), g.as_slice(), sums);
                reshape(&mut prods, nodes[x.index()].rows, sums.ncols(), false);
                let ct = &hear_mats[2 * mats[k] as usize + 1];
                gemm(&mut prods, 1.0, ct, false, sums, false, 0.0);
            }
            let mut live = std::mem::take(&mut *sink.live_cols);
            let quiet = std::mem::take(sink.quiet);
            let told = quiet.0 as usize == sink.self_index;
            if let Some((dx, first)) = sink.get(x) {
                // The classes partition the columns, so beta = 0 writes all of a fresh dx.
                let beta = if first { 0.0 } else { 1.0 };
                for class in 0..k {
                    let at = &hear_mats[2 * mats[class] as usize + 1];
                    let cc = &cols[bounds[class] as usize..bounds[class + 1] as usize];
                    if class_weight_of(cc, offs, wts) == 0.0 {
                        // Gradient-free columns give zeros: written when dx is fresh.
                        if told {
                            live.clear();
                            live.extend(cc.iter().copied().filter(|&j| !quiet.1[j as usize]));
                        } else {
                            live_columns(g, cc, &mut live);
                        }
                        if first && live.len() < cc.len() {
                            // `live` is a subsequence of `cc`: zero the columns it left out.
                            let rows = dx.nrows();
                            let o = dx.as_mut_slice();
                            let mut at = 0;
                            for &j in cc {
                                if live.get(at) == Some(&j) {
                                    at += 1;
                                } else {
                                    lstm_cell::zero(&mut o[j as usize * rows..][..rows]);
                                }
                            }
                        }
                        gemm_cols(dx, 1.0, at, g, &live, beta);
                    } else {
                        gemm_cols(dx, 1.0, at, g, cc, beta);
                    }
                }
                let rows = dx.nrows();
                let (p, o) = (prods.as_slice(), dx.as_mut_slice());
                clique_spread(rows, (offs, snd, wts), p, false, None, &[], o);
            }
            *sink.live_cols = live;
            *sink.quiet = (u32::MAX, quiet.1);
            sink.hear_tmp[1] = prods;
            // A fresh base of the same shape, read by this node alone, is handed g itself and
            // nothing else: its bias gradient is these row sums.
            sink.sums.0 = u32::MAX;
            let (bi, rows) = (base.index(), node.rows);
            if !defer_b && sink.is_fresh(base) && sink.uses[bi] == 1 && sink.nodes[bi].rows == rows
            {
                sink.sums.1.clear();
                sink.sums.1.extend_from_slice(tmp);
                sink.sums.0 = base.index() as u32;
            }
            pass_through(sink, base, g);
            return;
        }
        _ => {}
    }
    let g: &Mat = g;
    let gs = g.as_slice();
    match node.op {
        Op::Param(_) | Op::Input => {}
        Op::Linear { x, w, b, base: _ } => linear_backward(sink, g, v(x), v(w), x, w, b),
        Op::EmbedBag {
            table,
            bias,
            offsets,
            idx,
        } => {
            let d = node.rows;
            if !sink.defer_w
                && let Some(dt) = sink.get_zeroed(table)
            {
                let (offs, ids) = (&u32s[offsets.range()], &u32s[idx.range()]);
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
        Op::AddBias { .. }
        | Op::Add(..)
        | Op::Reshape(_)
        | Op::HearLinear { .. }
        | Op::GatherCols { identity: true, .. } => {
            unreachable!("handled above")
        }
        Op::Mul(a, b) => {
            // Values are read before either gradient is written, so mul(a, a) is right too.
            if let Some((da, first)) = sink.get(a) {
                for ((o, &gg), &bv) in da.as_mut_slice().iter_mut().zip(gs).zip(v(b).as_slice()) {
                    put(o, gg * bv, first);
                }
            }
            if let Some((db, first)) = sink.get(b) {
                for ((o, &gg), &av) in db.as_mut_slice().iter_mut().zip(gs).zip(v(a).as_slice()) {
                    put(o, gg * av, first);
                }
            }
        }
        Op::Scale(a, s) => {
            if let Some((da, first)) = sink.get(a) {
                for (o, &gg) in da.as_mut_slice().iter_mut().zip(gs) {
                    put(o, gg * s, first);
                }
            }
        }
        Op::Tanh(a) | Op::Relu(a) | Op::Sigmoid(a) => {
            if let Some((da, first)) = sink.get(a) {
                let ys = y.as_slice();
                match node.op {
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
        Op::Concat { parts } => {
            let rows = node.rows;
            let mut r0 = 0;
            for &p in &vars[parts.range()] {
                let pr = nodes[p.index()].rows;
                if let Some((dp, first)) = sink.get(p) {
                    let dps = dp.as_mut_slice();
                    for j in 0..node.cols {
                        for (o, &gg) in dps[j * pr..(j + 1) * pr]
                            .iter_mut()
                            .zip(&gs[j * rows + r0..j * rows + r0 + pr])
                        {
                            put(o, gg, first);
                        }
                    }
                }
                r0 += pr;
            }
        }
        Op::Slice { x, start } => {
            let r = nodes[x.index()].rows;
            let len = node.rows;
            if let Some(dx) = sink.get_zeroed(x) {
                let dxs = dx.as_mut_slice();
                for j in 0..node.cols {
                    for (o, &gg) in dxs[j * r + start..j * r + start + len]
                        .iter_mut()
                        .zip(&gs[j * len..(j + 1) * len])
                    {
                        *o += gg;
                    }
                }
            }
        }
        Op::CommMean {
            h,
            offsets,
            senders,
            weights,
            clique,
        } => {
            let d = node.rows;
            let (offs, snd, wts) = csr(u32s, f32s, [offsets, senders, weights]);
            if clique {
                // The operator is symmetric on a clique partition: dh = w (G - g_s).
                if let Some((dh, first)) = sink.get(h) {
                    clique_apply(d, offs, snd, wts, gs, dh.as_mut_slice(), first, tmp);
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
        Op::LstmGates(_) | Op::LstmTanh => {
            // Never reached: the cell's backward writes the pre-activation gradient directly
            // (see `Graph::lstm`), so the gate and tanh nodes get none.
            unreachable!("lstm gate or tanh node received a gradient");
        }
        Op::LstmCell {
            gates,
            c_prev,
            tanh,
        } => {
            // The whole step's backward (see `Graph::lstm`): gs is the dc that later steps sent
            // (when any did: `init[me]`), the h node right after this one holds dh, untouched
            // by its own visit, and one sweep forms dc, the pre-activation's gradient (all four
            // gate blocks) and dc_prev.
            let d = node.rows;
            let Op::LstmGates(pre) = sink.nodes[gates.index()].op else {
                unreachable!("lstm cell without its gate node")
            };
            let gv = v(gates).as_slice();
            let cv = v(c_prev).as_slice();
            let me = sink.self_index;
            let dcn = if sink.init[me] { gs } else { &[][..] };
            let dh = if lstm_partner(sink.nodes, me + 1) == Some(me) && sink.init[me + 1] {
                Some(std::mem::take(&mut sink.grads[me + 1]))
            } else {
                None
            };
            let dhs = match &dh {
                Some(m) => m.as_slice(),
                None => {
                    tmp.clear();
                    tmp.resize(y.len(), 0.0);
                    &tmp[..]
                }
            };
            // `get` lends one buffer at a time: the pre-activation's is moved out meanwhile.
            let mut quiet = std::mem::take(&mut sink.quiet.1);
            let mut dp = sink.take(pre);
            // (No pre-activation gradient wanted but one for c_prev: a throwaway buffer, never
            // the case in training, where both come from parameters.)
            let (mut no_dp, mut no_dcp) = (Vec::new(), [0f32; 0]);
            let (dps, first_dp) = match &mut dp {
                Some((m, first)) => (m.as_mut_slice(), *first),
                None => {
                    no_dp.resize(4 * y.len(), 0.0);
                    (&mut no_dp[..], true)
                }
            };
            let (dcp, first_dcp) = match sink.get(c_prev) {
                Some((m, first)) => (m.as_mut_slice(), first),
                None => (&mut no_dcp[..], false),
            };
            let ts = v(tanh).as_slice();
            quiet.resize(node.cols, false);
            let q = &mut quiet[..];
            lstm_cell::cell_backward(d, gv, cv, ts, dcn, dhs, dps, first_dp, dcp, first_dcp, q);
            sink.quiet.1 = quiet;
            // Only a fresh gradient is exactly what this sweep wrote.
            sink.quiet.0 = if dp.is_some() && first_dp {
                pre.index() as u32
            } else {
                u32::MAX
            };
            if let Some((m, _)) = dp {
                sink.restore(pre, m);
            }
            if let Some(dh) = dh {
                sink.grads[me + 1] = dh;
            }
        }
        Op::LstmHidden { .. } => {
            // Never reached: `backward_from` leaves dh to the cell node just before it.
            unreachable!("lstm hidden node visited on its own");
        }
        Op::LogSoftmax(x) => {
            let r = node.rows;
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
        Op::Gather { x, idx } => {
            let r = nodes[x.index()].rows;
            if let Some(dx) = sink.get_zeroed(x) {
                let dxs = dx.as_mut_slice();
                for (j, &i) in u32s[idx.range()].iter().enumerate() {
                    dxs[j * r + i as usize] += gs[j];
                }
            }
        }
        Op::GatherCols { x, idx, .. } => {
            let r = node.rows;
            if let Some(dx) = sink.get_zeroed(x) {
                let dxs = dx.as_mut_slice();
                for (gc, &i) in gs.chunks_exact(r.max(1)).zip(&u32s[idx.range()]) {
                    let i = i as usize;
                    for (o, &gg) in dxs[i * r..(i + 1) * r].iter_mut().zip(gc) {
                        *o += gg;
                    }
                }
            }
        }
        Op::WeightedSum { x, w } => {
            if let Some((dx, first)) = sink.get(x) {
                let g0 = gs[0];
                for (o, &ww) in dx.as_mut_slice().iter_mut().zip(&f32s[w.range()]) {
                    put(o, g0 * ww, first);
                }
            }
        }
        Op::SqErr { x, target, w } => {
            if let Some((dx, first)) = sink.get(x) {
                let g0 = gs[0];
                let xv = v(x).as_slice();
                let it = dx
                    .as_mut_slice()
                    .iter_mut()
                    .zip(xv)
                    .zip(&f32s[target.range()])
                    .zip(&f32s[w.range()]);
                for (((o, &a), &t), &ww) in it {
                    put(o, g0 * 2.0 * ww * (a - t), first);
                }
            }
        }
        Op::Sum(x) => {
            if let Some((dx, first)) = sink.get(x) {
                let g0 = gs[0];
                for o in dx.as_mut_slice() {
                    put(o, g0, first);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
