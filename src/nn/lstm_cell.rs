//! The LSTM cell's elementwise loops (original-code §4.1), forward and backward, over column-major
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
    /// The LSTM step's forward in one sweep (original-code §4.1): per column, the gate activations
    /// (sigmoid on the forget, input and output blocks, tanh on the candidate), then
    /// c = f * c_prev + i * g and h = tanh(c) * o while the column's gates are still in L1.
    /// The same operations as three loops over the whole block would do (bit-identical), but
    /// the 4d x N gates are written once and not read back twice. With `pre` empty, `gates`
    /// holds the pre-activation on entry and the activations replace it in place. tanh(c)
    /// goes to `tc` as well: the backward reads it there instead of evaluating it again in
    /// each of its 2-3 passes.
    pub fn step_forward(
        d: usize,
        pre: &[f32],
        c_prev: &[f32],
        gates: &mut [f32],
        c: &mut [f32],
        tc: &mut [f32],
        h: &mut [f32],
    ) {
        if pre.is_empty() {
            step_forward_body::<true>(d, pre, c_prev, gates, c, tc, h)
        } else {
            step_forward_body::<false>(d, pre, c_prev, gates, c, tc, h)
        }
    }
}

/// A column's four gate blocks, [forget, input, output, candidate], each cut to exactly d
/// (so that the loops over them vectorise).
#[inline(always)]
fn gate_blocks(gc: &[f32], d: usize) -> (&[f32], &[f32], &[f32], &[f32]) {
    (
        &gc[..d],
        &gc[d..2 * d],
        &gc[2 * d..3 * d],
        &gc[3 * d..][..d],
    )
}

#[inline(always)]
fn step_forward_body<const IN_PLACE: bool>(
    d: usize,
    pre: &[f32],
    c_prev: &[f32],
    gates: &mut [f32],
    c: &mut [f32],
    tc: &mut [f32],
    h: &mut [f32],
) {
    let (r, dd) = ((4 * d).max(1), d.max(1));
    let n = c.len() / dd;
    for j in 0..n {
        let gc = &mut gates[j * r..][..r];
        {
            let (os, og) = gc.split_at_mut(3 * d);
            if IN_PLACE {
                for o in os.iter_mut() {
                    *o = fast_sigmoid(*o);
                }
                for o in og.iter_mut() {
                    *o = fast_tanh(*o);
                }
            } else {
                let (ps, pg) = pre[j * r..][..r].split_at(3 * d);
                for (o, &x) in os.iter_mut().zip(ps) {
                    *o = fast_sigmoid(x);
                }
                for (o, &x) in og.iter_mut().zip(pg) {
                    *o = fast_tanh(x);
                }
            }
        }
        let (f, i, o, g) = gate_blocks(gc, d);
        let at = j * d;
        let (cp, cc) = (&c_prev[at..][..d], &mut c[at..][..d]);
        let (tcc, hc) = (&mut tc[at..][..d], &mut h[at..][..d]);
        for k in 0..d {
            cc[k] = f[k] * cp[k] + i[k] * g[k];
        }
        for k in 0..d {
            let t = fast_tanh(cc[k]);
            tcc[k] = t;
            hc[k] = t * o[k];
        }
    }
}

wide_fn! {
    /// The whole LSTM step's backward in one sweep (the h node's and the cell's, original-code §4.1):
    /// dc = dcn + dh * o * (1 - tanh(c)^2), with tanh(c) as the forward stored it in `tc` and
    /// dcn the gradient c received from the next step (absent: `dcn` empty), then d pre =
    /// [dc c_prev f(1-f), dc g i(1-i), dh tanh(c) o(1-o), dc i (1-g^2)] and dc_prev (+)= dc * f
    /// (skipped when `dcp` is empty).
    /// `quiet[j]` tells whether column j received no gradient at all (so gave zeros).
    /// The same operations in the same order as three separate loops would do (bit-identical),
    /// but each column's activations are read once: the truncated BPTT runs this 2-3 times per
    /// step (original-code §5.3), over data that has left the L2 cache.
    #[allow(clippy::too_many_arguments)]
    pub fn cell_backward(
        d: usize,
        gates: &[f32],
        c_prev: &[f32],
        tc: &[f32],
        dcn: &[f32],
        dh: &[f32],
        dpre: &mut [f32],
        first_dpre: bool,
        dcp: &mut [f32],
        first_dcp: bool,
        quiet: &mut [bool],
    ) {
        let has_dcn = !dcn.is_empty();
        let want_dcp = !dcp.is_empty();
        macro_rules! go {
            ($($n:literal $a:literal $b:literal $c:literal),*) => {
                match (has_dcn, first_dpre, want_dcp && first_dcp, want_dcp) {
                    $(($n, $a, $b, $c) => cell_backward_body::<$n, $a, $b, $c>(d, gates, c_prev, tc, dcn, dh, dpre, dcp, quiet),)*
                    _ => unreachable!(),
                }
            };
        }
        go!(
            true true true true, true true false true, true false true true, true false false true,
            false true true true, false true false true, false false true true, false false false true,
            true true false false, true false false false, false true false false, false false false false
        )
    }
}

/// Whether every element is +0 or -0 (NaN and infinities count as non-zero, so a NaN still
/// reaches the trainer's guard). Branch-free within 16-lane blocks, so they vectorise, and it
/// stops at the first block holding a non-zero.
#[inline(always)]
pub fn is_zero(x: &[f32]) -> bool {
    x.chunks(16)
        .all(|b| b.iter().fold(0u32, |m, &v| m | (v.to_bits() << 1)) == 0)
}

/// Zero a short slice with 16-lane stores in place (a column: `fill` would call memset,
/// whose call costs more than the stores at these lengths).
#[inline(always)]
pub fn zero(x: &mut [f32]) {
    let mut it = x.chunks_exact_mut(16);
    for b in &mut it {
        b.copy_from_slice(&[0.0; 16]);
    }
    for v in it.into_remainder() {
        *v = 0.0;
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn cell_backward_body<
    const HAS_DCN: bool,
    const FIRST_DP: bool,
    const FIRST_DCP: bool,
    const WANT_DCP: bool,
>(
    d: usize,
    gates: &[f32],
    c_prev: &[f32],
    tc: &[f32],
    dcn: &[f32],
    dh: &[f32],
    dpre: &mut [f32],
    dcp: &mut [f32],
    quiet: &mut [bool],
) {
    let (r, dd) = (4 * d, d.max(1));
    let n = tc.len() / dd;
    assert_eq!(quiet.len(), n, "cell_backward: one quiet flag per column");
    for j in 0..n {
        // Every slice cut to exactly d (or 4d) before the loop, so both copies vectorise.
        let gc = &gates[j * r..][..r];
        let (f, i, o, g) = gate_blocks(gc, d);
        let at = j * d;
        let (cp, tcc, dhc) = (&c_prev[at..][..d], &tc[at..][..d], &dh[at..][..d]);
        let dnc = if HAS_DCN { &dcn[at..][..d] } else { dhc };
        let dpc: &mut [f32] = if WANT_DCP {
            &mut dcp[at..][..d]
        } else {
            &mut []
        };
        // A column that received no gradient (a parked slot outside this pass's reach: its car
        // has gone and no later step of the window uses the slot) gives exact zeros: write
        // them, or add nothing, without reading its activations.
        quiet[j] = is_zero(dhc) && (!HAS_DCN || is_zero(dnc));
        if quiet[j] {
            if FIRST_DP {
                zero(&mut dpre[j * r..][..r]);
            }
            if WANT_DCP && FIRST_DCP {
                zero(dpc);
            }
            continue;
        }
        let (df, rest) = dpre[j * r..][..r].split_at_mut(d);
        let (di, rest) = rest.split_at_mut(d);
        let (d_o, dg) = rest.split_at_mut(d);
        let (d_o, dg) = (&mut d_o[..d], &mut dg[..d]);
        for k in 0..d {
            let t = tcc[k];
            let own = dhc[k] * o[k] * (1.0 - t * t);
            let dc = if HAS_DCN { dnc[k] + own } else { own };
            put::<FIRST_DP>(&mut df[k], dc * cp[k] * f[k] * (1.0 - f[k]));
            put::<FIRST_DP>(&mut di[k], dc * g[k] * i[k] * (1.0 - i[k]));
            put::<FIRST_DP>(&mut d_o[k], dhc[k] * t * o[k] * (1.0 - o[k]));
            put::<FIRST_DP>(&mut dg[k], dc * i[k] * (1.0 - g[k] * g[k]));
            if WANT_DCP {
                put::<FIRST_DCP>(&mut dpc[k], dc * f[k]);
            }
        }
    }
}
