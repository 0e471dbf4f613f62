//! Ops that move data without arithmetic: stacking rows, a row slice, a reshape and a gather of
//! columns; each op's forward next to its backward.

use super::graph::{Graph, val};
use super::op::Op;
use super::sink::{Sink, pass_through, put};
use super::{Span, Var};
use crate::nn::tensor::Mat;

impl<'a> Graph<'a> {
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
        // order from step to step but for arrivals, and a copy per 50-float column would be
        // mostly the call.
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
}

/// `concat`'s backward: each part takes its rows of g.
#[inline(always)]
pub(super) fn concat_backward(sink: &mut Sink<'_>, g: &Mat, parts: Span) {
    let (node, rec, gs) = (sink.node(), sink.rec, g.as_slice());
    let rows = node.rows;
    let mut r0 = 0;
    for &p in &rec.vars[parts.range()] {
        let pr = rec.nodes[p.index()].rows;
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

/// `slice_rows`' backward: g added to x's rows `start..`, zeros elsewhere on first touch.
#[inline(always)]
pub(super) fn slice_backward(sink: &mut Sink<'_>, g: &Mat, x: Var, start: usize) {
    let (node, gs) = (sink.node(), g.as_slice());
    let r = sink.rec.nodes[x.index()].rows;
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

/// `reshape`'s backward: g itself, handed on.
#[inline(always)]
pub(super) fn reshape_backward(sink: &mut Sink<'_>, g: &mut Mat, x: Var) {
    pass_through(sink, x, g);
}

/// `gather_cols`' backward: each column of g added to the column of x it came from (g handed
/// on whole when the map is the identity).
#[inline(always)]
pub(super) fn gather_cols_backward(
    sink: &mut Sink<'_>,
    g: &mut Mat,
    x: Var,
    idx: Span,
    identity: bool,
) {
    if identity {
        pass_through(sink, x, g);
        return;
    }
    let (r, rec, gs) = (sink.node().rows, sink.rec, g.as_slice());
    if let Some(dx) = sink.get_zeroed(x) {
        let dxs = dx.as_mut_slice();
        for (gc, &i) in gs.chunks_exact(r.max(1)).zip(rec.u32_span(idx)) {
            let i = i as usize;
            for (o, &gg) in dxs[i * r..(i + 1) * r].iter_mut().zip(gc) {
                *o += gg;
            }
        }
    }
}
