//! The recurrent CommNet-LSTM step's communication product `W x + C comm(x)` as one op on a
//! clique partition ([`Graph::hear_linear`]): its forward, its backward, the flush of its
//! deferred weight gradients, and the clique algebra they share.

use super::comm::{CommGraph, csr, is_clique_partition};
use super::graph::{Graph, Tape, val};
use super::op::Op;
use super::sink::{Sink, pass_through, row_sums_add};
use super::{Span, Var};
use crate::nn::kernel::{self, wide_fn};
use crate::nn::lstm_cell;
use crate::nn::params::Params;
use crate::nn::tensor::{Mat, gemm, gemm_cols, gemm_inner_cols, reshape, transpose_into};

/// A recorded [`Graph::hear_linear`]: `base + W x + C (M x) + b_W + b_C`.
#[derive(Clone, Copy, Debug)]
pub(super) struct HearOp {
    pub(super) x: Var,
    pub(super) w: Var,
    pub(super) c: Var,
    pub(super) bw: Option<Var>,
    pub(super) bc: Option<Var>,
    pub(super) base: Var,
    /// M in CSR form (the clique sums).
    pub(super) offsets: Span,
    pub(super) senders: Span,
    pub(super) weights: Span,
    /// `[K, bounds (K + 1), cache index (K), columns grouped by class (N)]`: class k's
    /// columns are `cols[bounds[k]..bounds[k + 1]]` and take the cached `W - w_k C`.
    pub(super) classes: Span,
}

impl HearOp {
    fn graph(&self) -> [Span; 3] {
        [self.offsets, self.senders, self.weights]
    }
}

impl<'a> Graph<'a> {
    /// `base + W x + C comm(x) + b_W + b_C`, the recurrent CommNet-LSTM step's pre-activation
    /// `E x + W h + C mean_{j != i} h_j` (original-code §4.2: the LSTM's C acts after the mean), where
    /// nothing else reads `base`, now or later (as for [`Self::linear_acc_into`]).
    ///
    /// Why one op: on the broadcast graph of Eq. (2) the mean is `w (S - h_t)` over a clique
    /// with weight w = 1/(n - 1) and column sum S, so a column's pre-activation is
    /// `(W - w C) h_t + w C S`: one product per column with the matrix of its class (a clique
    /// weight, or 0 for the dead and the alone), plus one per clique, where `W h` and `C mean(h)`
    /// took two per column. The backward pass is the transpose, `dh_t = (W - w C)^T g_t +
    /// C^T (w sum_{u in clique} g_u)`, so every truncated-BPTT pass (original-code §5.3) saves a product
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
        let mut leader = std::mem::take(&mut self.tape.tmp_u32);
        let clique = is_clique_partition(graph, &mut leader);
        self.tape.tmp_u32 = leader;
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
        let classes = self.class_layout_of(w, c, graph, n);
        let offsets = self.span_u32(&graph.offsets);
        let senders = self.span_u32(&graph.senders);
        let weights = self.span_f32(&graph.weights);
        let ng = [x, w, c, base].iter().any(|&v| self.needs(v))
            || bw.is_some_and(|b| self.needs(b))
            || bc.is_some_and(|b| self.needs(b));
        let op = Op::HearLinear(HearOp {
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
        });
        let (v, mut out) = self.push(op, d_out, n, ng);
        let t = &mut *self.tape;
        if matches!(
            t.nodes[base.index()].op,
            Op::Linear { .. } | Op::EmbedBag { .. } | Op::HearLinear(_)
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

    /// Group the `n` columns of `graph` by class (the weight of their clique, or 0 without
    /// one) and record the layout of [`HearOp::classes`] in the tape's `u32s`, making each
    /// class's `W - w C` (and C^T, for the backward's clique term) on the way.
    fn class_layout_of(&mut self, w: Var, c: Var, graph: &CommGraph, n: usize) -> Span {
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
        classes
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
        let it = a
            .as_mut_slice()
            .iter_mut()
            .zip(wv.as_slice())
            .zip(cv.as_slice());
        for ((e, &w), &c) in it {
            *e = w - wk * c;
        }
        transpose_into(at, a);
        i
    }
}

/// `hear_linear`'s backward: the biases' row sums of g, dW and dC by class (unless deferred,
/// `hear_weight_grads`), dx = (W - w C)^T g + C^T (w sum g) per class and clique, and g
/// itself handed on to the base. `tmp` is scratch.
#[inline(always)]
pub(super) fn hear_linear_backward(
    sink: &mut Sink<'_>,
    g: &mut Mat,
    op: HearOp,
    tmp: &mut Vec<f32>,
) {
    let HearOp {
        x,
        w,
        c,
        bw,
        bc,
        base,
        classes,
        ..
    } = op;
    let (node, rec) = (sink.node(), sink.rec);
    let v = |u: Var| rec.val(u);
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
    let (offs, snd, wts) = csr(rec.u32s, rec.f32s, op.graph());
    let lay = rec.u32_span(classes);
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
        reshape(&mut prods, rec.nodes[x.index()].rows, sums.ncols(), false);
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
    if !defer_b && sink.is_fresh(base) && sink.uses[bi] == 1 && rec.nodes[bi].rows == rows {
        sink.sums.1.clear();
        sink.sums.1.extend_from_slice(tmp);
        sink.sums.0 = base.index() as u32;
    }
    pass_through(sink, base, g);
}

impl Tape {
    /// A `hear_linear` node's deferred weight gradients (and its parameter biases', which the
    /// backward left to this flush) from node `j`'s deferred sum: node `i` itself, or a base
    /// it rode on.
    pub(super) fn flush_hear_linear(
        &mut self,
        params: &Params,
        op: HearOp,
        p: usize,
        i: usize,
        j: usize,
    ) {
        let HearOp { x, c, bw, bc, .. } = op;
        let rows = self.nodes[i].rows;
        let acc = &self.deferred[j];
        // Parameter biases were left to this flush (see the backward).
        let biases = [bw, bc].into_iter().flatten();
        let deferred_b = |b: Var| matches!(self.nodes[b.index()].op, Op::Param(_));
        if biases.clone().all(deferred_b) {
            self.tmp_f32.clear();
            self.tmp_f32.resize(rows, 0.0);
            row_sums_add(rows, acc.as_slice(), &mut self.tmp_f32);
            for b in biases.filter(|b| self.nodes[b.index()].needs_grad) {
                let Op::Param(pb) = self.nodes[b.index()].op else {
                    unreachable!("checked above")
                };
                let db = self.param_grads[pb.0].as_mut_slice();
                db.iter_mut().zip(&self.tmp_f32).for_each(|(o, &v)| *o += v);
            }
            // These are the sums of the base's own deferred sum when we
            // rode on it: its bias takes them at its flush.
            if j != i {
                self.sums.1.clear();
                self.sums.1.extend_from_slice(&self.tmp_f32);
                self.sums.0 = j as u32;
            }
        }
        let xv = val(&self.nodes, &self.values, params, x);
        let graph = csr(&self.u32s, &self.f32s, op.graph());
        let lay = &self.u32s[op.classes.range()];
        hear_weight_grads(acc, xv, lay, graph, &mut self.hear_tmp, &mut self.live_cols);
        let Op::Param(pc) = self.nodes[c.index()].op else {
            unreachable!("deferred hear_linear without a C parameter")
        };
        let [.., dwt, dct] = &self.hear_tmp;
        add_transposed(&mut self.param_grads[p], dwt, false);
        add_transposed(&mut self.param_grads[pc.0], dct, false);
    }
}

/// The column sums of each clique of a clique partition (see [`clique_partition`](super::comm::clique_partition)), into `out`
/// (d x cliques, in the order of their leaders), each scaled by the clique's weight when
/// `wts` is given: `hear_linear`'s S, and `w sum g` in its backward.
fn clique_sums(d: usize, offs: &[u32], snd: &[u32], wts: Option<&[f32]>, x: &[f32], out: &mut Mat) {
    let n = offs.len().saturating_sub(1);
    let count = (0..n).filter(|&r| is_leader(offs, snd, r)).count();
    reshape(out, d, count, false);
    clique_sums_into(d, offs, snd, wts, x, out.as_mut_slice());
}

wide_fn! {
    /// [`clique_sums`]' loop, 8 lanes wide on AVX2.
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
/// gradient until a later step of the pass re-uses it, often never (original-code §4.3, §5.3),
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
