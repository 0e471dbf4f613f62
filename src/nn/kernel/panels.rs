//! Row panels and register tiles of the blocked product (`try_gemm`, `try_gemm_cols`): a
//! panel of up to `S::PANEL` rows of C is swept in tiles of NR columns, each tile's
//! accumulators held in registers for the whole inner dimension, every element of C one fused
//! multiply-add chain over the inner index in order.
//!
//! Safety throughout: the entry points' callers (`mod.rs`) have checked every bound for m x n
//! (or for every listed column) and detected AVX2 and FMA; masked lanes are never accessed.

use super::inner::{INNER_BLOCK, Span, gemm_inner_cols};
use super::simd::Simd;
use super::tails::{TAIL_K, TAIL_ROWS, tail_dots, tail_rows};

/// Run `$f::<S, V, NR>` for a panel of `$rows` rows (at most `S::PANEL`): V vectors of rows by
/// NR columns of accumulators, as many as the registers hold (12 of 16, plus the A vectors and
/// the broadcast).
macro_rules! by_shape {
    ($s:ident $(, $t:ident)*; $rows:expr, $f:ident($($arg:expr),* $(,)?)) => {
        match ($rows.div_ceil($s::LANES), $rows % $s::LANES == 0) {
            (2, true) => $f::<$s, $($t,)* 2, 6, true>($($arg),*),
            (2, false) => $f::<$s, $($t,)* 2, 6, false>($($arg),*),
            (_, true) => $f::<$s, $($t,)* 1, 12, true>($($arg),*),
            (_, false) => $f::<$s, $($t,)* 1, 12, false>($($arg),*),
        }
    };
}
pub(super) use by_shape;

/// A-vector v of a tile with V vectors: a plain load unless it is the last one of a
/// partial panel (FULL false), whose rows past the panel's are masked.
#[inline(always)]
pub(super) unsafe fn load_a<S: Simd, const V: usize, const FULL: bool>(
    v: usize,
    masks: &[S::M; 4],
    p: *const f32,
) -> S::V {
    // SAFETY: the caller guarantees the unmasked lanes are in bounds (all of them for a
    // vector of a full panel, or before the last).
    unsafe {
        if FULL || v + 1 < V {
            S::load_full(p)
        } else {
            S::load(masks[v], p)
        }
    }
}

/// The lane masks of a panel's `rows` rows, one per vector (up to 4).
///
/// A plain loop, not `std::array::from_fn`: the closure of `from_fn` was compiled out of
/// line, without the caller's target features, so its intrinsics became function calls
/// (1.9 % of a CommNet-LSTM update, most of it from `gemm_inner_cols`' many panels).
#[inline(always)]
pub(super) unsafe fn row_masks<S: Simd>(rows: usize) -> [S::M; 4] {
    // SAFETY: `mask` only builds a register value.
    unsafe {
        let mut m = [S::mask(0); 4];
        for (v, m) in m.iter_mut().enumerate() {
            *m = S::mask(rows.saturating_sub(S::LANES * v).min(S::LANES));
        }
        m
    }
}

/// One element's write-back, as [`store_tile`] does it lane by lane: `alpha acc`, then
/// `+ beta old` fused (old not read when beta = 0).
#[inline(always)]
pub(super) unsafe fn store_one(cp: *mut f32, acc: f32, alpha: f32, beta: f32) {
    let y = acc * alpha;
    // SAFETY: the caller guarantees cp is in bounds.
    unsafe {
        *cp = if beta != 0.0 {
            (*cp).mul_add(beta, y)
        } else {
            y
        }
    };
}

/// A finished tile's write-back, shared by the three tile shapes: column j of C (at
/// `col(j)`, unmasked lanes) becomes `alpha acc[.][j] + beta C` (C not read when beta = 0).
#[inline(always)]
#[allow(clippy::needless_range_loop)]
pub(super) unsafe fn store_tile<S: Simd, const V: usize, const NR: usize>(
    acc: &[[S::V; NR]; V],
    col: impl Fn(usize) -> *mut f32,
    mask: impl Fn(usize) -> S::M,
    alpha: f32,
    beta: f32,
) {
    // SAFETY: the callers guarantee the unmasked lanes of every col(j) + LANES v are in
    // bounds.
    unsafe {
        let al = S::splat(alpha);
        let be = S::splat(beta);
        for j in 0..NR {
            let cp = col(j);
            for v in 0..V {
                let mut r = S::mul(acc[v][j], al);
                if beta != 0.0 {
                    let old = S::load(mask(v), cp.wrapping_add(S::LANES * v));
                    r = S::fmadd(old, be, r);
                }
                S::store(mask(v), cp.wrapping_add(S::LANES * v), r);
            }
        }
    }
}

/// One tile: rows `LANES V` (masked) x `NR` columns of C, accumulated over the whole of k.
#[inline(always)]
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
pub(super) unsafe fn tile<S: Simd, const V: usize, const NR: usize, const FULL: bool>(
    k: usize,
    a: *const f32,
    lda: usize,
    masks: &[S::M; 4],
    b: *const f32,
    rsb: isize,
    csb: isize,
    c: *mut f32,
    ldc: usize,
    alpha: f32,
    beta: f32,
) {
    // SAFETY (whole function): the caller guarantees that for p < k, v < V and j < NR the
    // unmasked lanes of a + p lda + LANES v, the elements b + p rsb + j csb and the
    // unmasked lanes of c + j ldc + LANES v are in bounds.
    unsafe {
        let mut acc = [[S::zero(); NR]; V];
        let mut ap = a;
        let mut bp = b;
        for _ in 0..k {
            let mut av = [S::zero(); V];
            for v in 0..V {
                av[v] = load_a::<S, V, FULL>(v, masks, ap.wrapping_add(S::LANES * v));
            }
            for j in 0..NR {
                let bb = S::splat(*bp.wrapping_offset(j as isize * csb));
                for v in 0..V {
                    acc[v][j] = S::fmadd(av[v], bb, acc[v][j]);
                }
            }
            ap = ap.wrapping_add(lda);
            bp = bp.wrapping_offset(rsb);
        }
        store_tile::<S, V, NR>(&acc, |j| c.wrapping_add(j * ldc), |v| masks[v], alpha, beta);
    }
}

/// A row panel: tiles of NR columns, then single columns for the remainder.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn panel<S: Simd, const V: usize, const NR: usize, const FULL: bool>(
    rows: usize,
    k: usize,
    n: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    rsb: isize,
    csb: isize,
    c: *mut f32,
    ldc: usize,
    alpha: f32,
    beta: f32,
) {
    // SAFETY: the column ranges j..j + NR (or j) are below n, as the caller's bounds require.
    unsafe {
        let masks = row_masks::<S>(rows);
        let mut j = 0;
        while j + NR <= n {
            let (bj, cj) = (b.wrapping_offset(j as isize * csb), c.wrapping_add(j * ldc));
            tile::<S, V, NR, FULL>(k, a, lda, &masks, bj, rsb, csb, cj, ldc, alpha, beta);
            j += NR;
        }
        while j < n {
            let (bj, cj) = (b.wrapping_offset(j as isize * csb), c.wrapping_add(j * ldc));
            tile::<S, V, 1, FULL>(k, a, lda, &masks, bj, rsb, csb, cj, ldc, alpha, beta);
            j += 1;
        }
    }
}

/// `try_gemm`: row panels of `S::PANEL` rows; a last, shorter panel uses narrower tiles
/// with more columns.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn gemm<S: Simd>(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: *const f32,
    lda: usize,
    b: *const f32,
    rsb: isize,
    csb: isize,
    beta: f32,
    c: *mut f32,
    ldc: usize,
) {
    // One or two columns over several row panels (an action head's weight gradient, solved
    // transposed as X g^T): panel after panel, each element's chain would wait on its own
    // previous multiply-add (one in flight per accumulator, two per panel); one tile over
    // all of the rows keeps every row vector's chain in flight at once. Same chains.
    if n <= 2 && m > S::PANEL && m <= 64 {
        // SAFETY: the caller checked the bounds for m x n.
        unsafe {
            match (m.div_ceil(S::LANES), n) {
                (2, 1) => tall::<S, 2, 1>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (3, 1) => tall::<S, 3, 1>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (4, 1) => tall::<S, 4, 1>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (5, 1) => tall::<S, 5, 1>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (6, 1) => tall::<S, 6, 1>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (7, 1) => tall::<S, 7, 1>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (8, 1) => tall::<S, 8, 1>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (2, _) => tall::<S, 2, 2>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (3, _) => tall::<S, 3, 2>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (4, _) => tall::<S, 4, 2>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (5, _) => tall::<S, 5, 2>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (6, _) => tall::<S, 6, 2>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                (7, _) => tall::<S, 7, 2>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
                _ => tall::<S, 8, 2>(m, k, alpha, a, lda, b, rsb, csb, beta, c, ldc),
            }
        }
        return;
    }
    // A weight gradient, G X^T: a long inner dimension with B transposed (B's row p, C's
    // n columns, contiguous at b + p rsb). When its rows span several row panels (AVX2's
    // 16 at 50 rows), panel after panel would each stream the whole of B (576 kB at 50 x
    // 2,880) from beyond L2, at less than half matrixmultiply's rate. The blocked sweep
    // of `gemm_inner_cols` takes every panel through one block of k at a time instead, with
    // the same chain per element (the same bits).
    if csb == 1 && rsb >= n as isize && m > S::PANEL && m <= 64 && k > 2 * INNER_BLOCK {
        // SAFETY: B's row p is the n floats at b + p rsb, in bounds for p < k (checked by
        // the caller), as are A's k columns and C.
        unsafe {
            let span = Span(0, k);
            gemm_inner_cols::<S, Span>(m, n, span, alpha, a, lda, b, rsb as usize, beta, c, ldc)
        };
        return;
    }
    // An action head's forward, W h with 1-4 rows: a tile would fill 1-4 of its lanes, so
    // each element is a dot product of W's row with h's column instead (contiguous, B not
    // transposed), by the tail rows' rule (16 partial sums).
    if m <= TAIL_ROWS && rsb == 1 && (16..=TAIL_K).contains(&k) {
        // SAFETY: every column of B is k contiguous floats at b + j csb (csb >= k > 0), and
        // A and C are in bounds (checked by the caller); m <= TAIL_ROWS, k <= TAIL_K.
        unsafe {
            let cols = Span(0, n);
            tail_dots::<S, _>(0, m, k, cols, a, lda, b, csb as usize, c, ldc, alpha, beta)
        };
        return;
    }
    // A last panel of at most TAIL_ROWS rows (AVX2's 2 at 50 = 48 + 2) would run tiles of
    // one row vector, 2/8 full, with one broadcast per multiply-add: as slow as a whole
    // panel. When B's columns are contiguous, those rows run along C's columns instead,
    // from 8 x 8 blocks of B transposed in registers (`tail_rows`), the same chains.
    let tail = m % S::PANEL;
    let by_columns = m > S::PANEL && tail <= TAIL_ROWS && rsb == 1 && csb > 0 && n >= 8 && k >= 8;
    let main = if by_columns { m - tail } else { m };
    let mut i = 0;
    while i < main {
        let rows = (main - i).min(S::PANEL);
        let (ap, cp) = (a.wrapping_add(i), c.wrapping_add(i));
        // SAFETY: rows i..i + rows are below m; the caller checked the bounds for m x n.
        unsafe {
            by_shape!(S; rows,
                panel(rows, k, n, ap, lda, b, rsb, csb, cp, ldc, alpha, beta)
            )
        }
        i += S::PANEL;
    }
    if by_columns && tail > 0 {
        let (a, c, csb) = (a.wrapping_add(main), c.wrapping_add(main), csb as usize);
        // SAFETY: rows main..m of A and C, and B's k x n (element (p, j) at b + p + j csb),
        // are in bounds (the caller's checks); every build here has AVX2 and FMA.
        unsafe {
            match tail {
                1 => tail_rows::<1>(k, n, a, lda, b, csb, c, ldc, alpha, beta),
                2 => tail_rows::<2>(k, n, a, lda, b, csb, c, ldc, alpha, beta),
                3 => tail_rows::<3>(k, n, a, lda, b, csb, c, ldc, alpha, beta),
                _ => tail_rows::<4>(k, n, a, lda, b, csb, c, ldc, alpha, beta),
            }
        }
    }
}

/// All `m` rows (V vectors, the last masked) x NR <= 2 columns of C in one tile, over the
/// whole of k: [`tile`]'s chains and write-back with up to 8 row vectors.
#[inline(always)]
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
pub(super) unsafe fn tall<S: Simd, const V: usize, const NR: usize>(
    m: usize,
    k: usize,
    alpha: f32,
    a: *const f32,
    lda: usize,
    b: *const f32,
    rsb: isize,
    csb: isize,
    beta: f32,
    c: *mut f32,
    ldc: usize,
) {
    // SAFETY (whole function): the caller guarantees A's m x k, B's k x NR (at b + p rsb +
    // j csb) and C's m x NR are in bounds; only the last vector reaches past row m - LANES,
    // and it is masked to the rows below m.
    unsafe {
        let last = S::mask(m - S::LANES * (V - 1));
        let full = S::mask(S::LANES);
        let mask = |v: usize| if v + 1 < V { full } else { last };
        let mut acc = [[S::zero(); NR]; V];
        let (mut ap, mut bp) = (a, b);
        for _ in 0..k {
            let mut bb = [S::zero(); NR];
            for j in 0..NR {
                bb[j] = S::splat(*bp.wrapping_offset(j as isize * csb));
            }
            for v in 0..V {
                let x = if v + 1 < V {
                    S::load_full(ap.wrapping_add(S::LANES * v))
                } else {
                    S::load(last, ap.wrapping_add(S::LANES * v))
                };
                for j in 0..NR {
                    acc[v][j] = S::fmadd(x, bb[j], acc[v][j]);
                }
            }
            ap = ap.wrapping_add(lda);
            bp = bp.wrapping_offset(rsb);
        }
        store_tile::<S, V, NR>(&acc, |j| c.wrapping_add(j * ldc), mask, alpha, beta);
    }
}

/// [`tile`] with each column's B and C located by pointer (`try_gemm_cols`): B's columns
/// are contiguous (row stride 1).
#[inline(always)]
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
pub(super) unsafe fn tile_cols<S: Simd, const V: usize, const NR: usize, const FULL: bool>(
    k: usize,
    a: *const f32,
    lda: usize,
    masks: &[S::M; 4],
    b: &[*const f32; NR],
    c: &[*mut f32; NR],
    alpha: f32,
    beta: f32,
) {
    // SAFETY (whole function): as for `tile`, with column j of B at b[j] (k floats) and of
    // C at c[j] (the unmasked lanes of LANES V rows).
    unsafe {
        let mut acc = [[S::zero(); NR]; V];
        let mut ap = a;
        for p in 0..k {
            let mut av = [S::zero(); V];
            for v in 0..V {
                av[v] = load_a::<S, V, FULL>(v, masks, ap.wrapping_add(S::LANES * v));
            }
            for j in 0..NR {
                let bb = S::splat(*b[j].wrapping_add(p));
                for v in 0..V {
                    acc[v][j] = S::fmadd(av[v], bb, acc[v][j]);
                }
            }
            ap = ap.wrapping_add(lda);
        }
        store_tile::<S, V, NR>(&acc, |j| c[j], |v| masks[v], alpha, beta);
    }
}

/// [`panel`] over the listed columns.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn panel_cols<S: Simd, const V: usize, const NR: usize, const FULL: bool>(
    rows: usize,
    k: usize,
    cols: &[u32],
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    alpha: f32,
    beta: f32,
) {
    // SAFETY: every listed column is in bounds (checked by `try_gemm_cols`).
    unsafe {
        let masks = row_masks::<S>(rows);
        let mut chunks = cols.chunks_exact(NR);
        for ch in &mut chunks {
            let bs: [*const f32; NR] =
                std::array::from_fn(|j| b.wrapping_add(ch[j] as usize * ldb));
            let cs: [*mut f32; NR] = std::array::from_fn(|j| c.wrapping_add(ch[j] as usize * ldc));
            tile_cols::<S, V, NR, FULL>(k, a, lda, &masks, &bs, &cs, alpha, beta);
        }
        for &j in chunks.remainder() {
            let bs = [b.wrapping_add(j as usize * ldb)];
            let cs = [c.wrapping_add(j as usize * ldc)];
            tile_cols::<S, V, 1, FULL>(k, a, lda, &masks, &bs, &cs, alpha, beta);
        }
    }
}

/// `try_gemm_cols`, [`gemm`] over the listed columns of B and C.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn gemm_cols<S: Simd>(
    m: usize,
    k: usize,
    cols: &[u32],
    alpha: f32,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    beta: f32,
    c: *mut f32,
    ldc: usize,
) {
    // A few rows past a multiple of 16 over a long inner dimension (the LSTM's backward
    // product, 50 = 48 + 2 rows over k = 200) would fill a last vector 2/8 full: those rows
    // are formed as dot products along k instead. The rule counts in 16s (the row panel),
    // which fixes which rows are dot products, hence the bits.
    let tail = m % 16;
    let dots = m > 16 && tail <= TAIL_ROWS && (64..=TAIL_K).contains(&k);
    let main = if dots { m - tail } else { m };
    let mut i = 0;
    while i < main {
        let rows = (main - i).min(S::PANEL);
        let (ap, cp) = (a.wrapping_add(i), c.wrapping_add(i));
        // SAFETY: rows i..i + rows are below m; the caller checked the bounds.
        unsafe {
            by_shape!(S; rows,
                panel_cols(rows, k, cols, ap, lda, b, ldb, cp, ldc, alpha, beta)
            )
        }
        i += S::PANEL;
    }
    if dots {
        // SAFETY: rows main..m are below m and the listed columns are in bounds (checked
        // by the caller); the gathered rows fit the buffer (k <= TAIL_K).
        unsafe { tail_dots::<S, _>(main, tail, k, cols, a, lda, b, ldb, c, ldc, alpha, beta) }
    }
}
