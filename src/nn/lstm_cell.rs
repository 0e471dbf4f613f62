//! The LSTM cell's elementwise loops (notes 3.1), forward and backward, over column-major
//! blocks: a 4d x N gate matrix whose column j is [forget, input, output, candidate] for agent
//! j, and d x N states. Each is compiled twice by [`wide_fn!`] and written so that both copies
//! vectorise (slices cut to length d before the loop, no branches in it): in scalar form the
//! cell's backward pass alone was a fifth of an LSTM training step.

use super::kernel::wide_fn;
use super::tensor::{fast_sigmoid, fast_tanh};

#[inline(always)]
fn put<const FIRST: bool>(o: &mut f32, v: f32) {
    if FIRST { *o = v } else { *o += v }
}

wide_fn! {
    /// Gate activations: sigmoid on the first three blocks, tanh on the candidate.
    pub fn gates_forward(d: usize, pre: &[f32], out: &mut [f32]) {
        let r = 4 * d;
        for (o, p) in out.chunks_exact_mut(r.max(1)).zip(pre.chunks_exact(r.max(1))) {
            let (os, og) = o.split_at_mut(3 * d);
            let (ps, pg) = p.split_at(3 * d);
            for (o, &x) in os.iter_mut().zip(ps) {
                *o = fast_sigmoid(x);
            }
            for (o, &x) in og.iter_mut().zip(pg) {
                *o = fast_tanh(x);
            }
        }
    }
}

wide_fn! {
    /// c = f * c_prev + i * g.
    pub fn cell_forward(d: usize, gates: &[f32], c_prev: &[f32], c: &mut [f32]) {
        let (r, dd) = (4 * d, d.max(1));
        let it = gates.chunks_exact(r.max(1)).zip(c_prev.chunks_exact(dd));
        for ((gc, cp), cc) in it.zip(c.chunks_exact_mut(dd)) {
            let (f, i, g) = (&gc[..d], &gc[d..2 * d], &gc[3 * d..4 * d]);
            let (cp, cc) = (&cp[..d], &mut cc[..d]);
            for k in 0..d {
                cc[k] = f[k] * cp[k] + i[k] * g[k];
            }
        }
    }
}

wide_fn! {
    /// h = tanh(c) * o.
    pub fn hidden_forward(d: usize, gates: &[f32], c: &[f32], h: &mut [f32]) {
        let (r, dd) = (4 * d, d.max(1));
        let it = gates.chunks_exact(r.max(1)).zip(c.chunks_exact(dd));
        for ((gc, cc), hc) in it.zip(h.chunks_exact_mut(dd)) {
            let (o, cc, hc) = (&gc[2 * d..3 * d], &cc[..d], &mut hc[..d]);
            for k in 0..d {
                hc[k] = fast_tanh(cc[k]) * o[k];
            }
        }
    }
}

wide_fn! {
    /// The h node's share of dc: dc (+)= dh * o * (1 - tanh(c)^2).
    pub fn hidden_backward(d: usize, gates: &[f32], c: &[f32], dh: &[f32], dc: &mut [f32], first: bool) {
        if first {
            hidden_backward_body::<true>(d, gates, c, dh, dc)
        } else {
            hidden_backward_body::<false>(d, gates, c, dh, dc)
        }
    }
}

#[inline(always)]
fn hidden_backward_body<const FIRST: bool>(
    d: usize,
    gates: &[f32],
    c: &[f32],
    dh: &[f32],
    dc: &mut [f32],
) {
    let r = 4 * d;
    let it = gates.chunks_exact(r.max(1)).zip(c.chunks_exact(d.max(1)));
    let it = it
        .zip(dh.chunks_exact(d.max(1)))
        .zip(dc.chunks_exact_mut(d.max(1)));
    for (((gc, cc), dhc), dcc) in it {
        let o = &gc[2 * d..3 * d];
        let (cc, dhc, dcc) = (&cc[..d], &dhc[..d], &mut dcc[..d]);
        for k in 0..d {
            let t = fast_tanh(cc[k]);
            put::<FIRST>(&mut dcc[k], dhc[k] * o[k] * (1.0 - t * t));
        }
    }
}

wide_fn! {
    /// The whole pre-activation gradient from dc (the cell's total) and dh (zeros when h got
    /// none): d pre = [dc c_prev f(1-f), dc g i(1-i), dh tanh(c) o(1-o), dc i (1-g^2)].
    #[allow(clippy::too_many_arguments)]
    pub fn pre_backward(
        d: usize,
        gates: &[f32],
        c_prev: &[f32],
        c: &[f32],
        dc: &[f32],
        dh: &[f32],
        dpre: &mut [f32],
        first: bool,
    ) {
        if first {
            pre_backward_body::<true>(d, gates, c_prev, c, dc, dh, dpre)
        } else {
            pre_backward_body::<false>(d, gates, c_prev, c, dc, dh, dpre)
        }
    }
}

#[inline(always)]
fn pre_backward_body<const FIRST: bool>(
    d: usize,
    gates: &[f32],
    c_prev: &[f32],
    c: &[f32],
    dc: &[f32],
    dh: &[f32],
    dpre: &mut [f32],
) {
    let (r, dd) = (4 * d, d.max(1));
    let it = gates
        .chunks_exact(r.max(1))
        .zip(dpre.chunks_exact_mut(r.max(1)));
    let it = it.zip(c_prev.chunks_exact(dd)).zip(c.chunks_exact(dd));
    for ((((gc, dp), cp), cc), (dcc, dhc)) in it.zip(dc.chunks_exact(dd).zip(dh.chunks_exact(dd))) {
        let (f, i, o, g) = (
            &gc[..d],
            &gc[d..2 * d],
            &gc[2 * d..3 * d],
            &gc[3 * d..4 * d],
        );
        let (df, rest) = dp.split_at_mut(d);
        let (di, rest) = rest.split_at_mut(d);
        let (d_o, dg) = rest.split_at_mut(d);
        let (cp, cc, dcc, dhc) = (&cp[..d], &cc[..d], &dcc[..d], &dhc[..d]);
        for k in 0..d {
            put::<FIRST>(&mut df[k], dcc[k] * cp[k] * f[k] * (1.0 - f[k]));
            put::<FIRST>(&mut di[k], dcc[k] * g[k] * i[k] * (1.0 - i[k]));
            let t = fast_tanh(cc[k]);
            put::<FIRST>(&mut d_o[k], dhc[k] * t * o[k] * (1.0 - o[k]));
            put::<FIRST>(&mut dg[k], dcc[k] * i[k] * (1.0 - g[k] * g[k]));
        }
    }
}

wide_fn! {
    /// dc_prev (+)= dc * f.
    pub fn c_prev_backward(d: usize, gates: &[f32], dc: &[f32], dcp: &mut [f32], first: bool) {
        let (r, dd) = (4 * d, d.max(1));
        let it = gates.chunks_exact(r.max(1)).zip(dc.chunks_exact(dd));
        for ((gc, dcc), o) in it.zip(dcp.chunks_exact_mut(dd)) {
            let (f, dcc, o) = (&gc[..d], &dcc[..d], &mut o[..d]);
            if first {
                for k in 0..d {
                    o[k] = dcc[k] * f[k];
                }
            } else {
                for k in 0..d {
                    o[k] += dcc[k] * f[k];
                }
            }
        }
    }
}
