//! The product whose inner dimension runs over listed columns (`try_gemm_inner_cols`, a weight
//! gradient over one communication class), and the plain product's long-inner-dimension case:
//! blocks of inner indices swept through every tile of every row panel, accumulators parked
//! between blocks so that each sum keeps its one chain.
//!
//! Safety throughout: the entry points' callers (`mod.rs`) have checked every bound for m x n
//! and for every listed index, and detected AVX2 and FMA; masked lanes are never accessed.

use super::panels::{by_shape, load_a, row_masks, store_tile};
use super::simd::Simd;
use super::tails::{TAIL_ROWS, inner_tail};
use std::mem::MaybeUninit;

/// [`gemm_inner_cols`]' blocks: of inner indices, of C's columns (a multiple of every NR
/// used: 6, 12), and the most row panels (64 rows in panels of 16).
pub(super) const INNER_BLOCK: usize = 64;
pub(super) const C_BLOCK: usize = 48;
pub(super) const PANELS: usize = 4;

/// The inner indices of a [`gemm_inner_cols`] product: a list (a communication class's
/// columns), or all of `lo..hi` (a plain product's inner dimension, `panels::gemm`).
pub(super) trait Inner: Copy {
    fn len(self) -> usize;
    /// The t-th index (t < len).
    fn at(self, t: usize) -> usize;
    /// Indices lo..hi of this list (hi <= len).
    fn part(self, lo: usize, hi: usize) -> Self;
}

impl Inner for &[u32] {
    #[inline(always)]
    fn len(self) -> usize {
        <[u32]>::len(self)
    }
    #[inline(always)]
    fn at(self, t: usize) -> usize {
        self[t] as usize
    }
    #[inline(always)]
    fn part(self, lo: usize, hi: usize) -> Self {
        &self[lo..hi]
    }
}

/// The indices `.0..` (`.1` of them).
#[derive(Clone, Copy)]
pub(super) struct Span(pub(super) usize, pub(super) usize);

impl Inner for Span {
    #[inline(always)]
    fn len(self) -> usize {
        self.1
    }
    #[inline(always)]
    fn at(self, t: usize) -> usize {
        self.0 + t
    }
    #[inline(always)]
    fn part(self, lo: usize, hi: usize) -> Self {
        Span(self.0 + lo, hi - lo)
    }
}

/// A parked tile's accumulators (up to 4 vectors per column of C) between blocks of listed
/// columns in [`gemm_inner_cols`]; written before it is read.
pub(super) type Parked<S> = MaybeUninit<[<S as Simd>::V; 4]>;

/// One tile of [`gemm_inner_cols`]: rows `LANES V` (masked) x `NR` columns of C (B's rows
/// `b..b + NR`), accumulated over the listed inner indices, resumed from and parked in
/// `keep` (NR entries) between blocks.
#[inline(always)]
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
pub(super) unsafe fn tile_inner<
    S: Simd,
    I: Inner,
    const V: usize,
    const NR: usize,
    const FULL: bool,
>(
    cols: I,
    a: *const f32,
    lda: usize,
    masks: &[S::M; 4],
    b: *const f32,
    ldb: usize,
    (keep, resume, done): (&mut [Parked<S>], bool, bool),
    c: *mut f32,
    ldc: usize,
    alpha: f32,
    beta: f32,
) {
    // SAFETY (whole function): for each listed p, the unmasked lanes of a + p lda + LANES v
    // and the elements b + p ldb + j (j < NR) are in bounds, as are C's unmasked lanes;
    // `keep` holds NR entries, written by the previous block when `resume`.
    unsafe {
        let mut acc = [[S::zero(); NR]; V];
        if resume {
            for j in 0..NR {
                let parked = keep[j].assume_init();
                for v in 0..V {
                    acc[v][j] = parked[v];
                }
            }
        }
        for t in 0..cols.len() {
            let p = cols.at(t);
            let ap = a.wrapping_add(p * lda);
            let bp = b.wrapping_add(p * ldb);
            let mut av = [S::zero(); V];
            for v in 0..V {
                av[v] = load_a::<S, V, FULL>(v, masks, ap.wrapping_add(S::LANES * v));
            }
            for j in 0..NR {
                let bb = S::splat(*bp.wrapping_add(j));
                for v in 0..V {
                    acc[v][j] = S::fmadd(av[v], bb, acc[v][j]);
                }
            }
        }
        if done {
            store_tile::<S, V, NR>(&acc, |j| c.wrapping_add(j * ldc), |v| masks[v], alpha, beta);
        } else {
            for j in 0..NR {
                let mut parked = [S::zero(); 4];
                for v in 0..V {
                    parked[v] = acc[v][j];
                }
                keep[j] = MaybeUninit::new(parked);
            }
        }
    }
}

/// The tiles of one row panel over C's columns `j0..j1` and one block of listed columns.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn inner_tiles<
    S: Simd,
    I: Inner,
    const V: usize,
    const NR: usize,
    const FULL: bool,
>(
    rows: usize,
    part: I,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    (keep, resume, done): (&mut [Parked<S>], bool, bool),
    (j0, j1): (usize, usize),
    c: *mut f32,
    ldc: usize,
    alpha: f32,
    beta: f32,
) {
    // SAFETY: the column ranges j..j + NR (or j) are below j1 <= n; keep holds j1 - j0.
    unsafe {
        let masks = row_masks::<S>(rows);
        let mut j = j0;
        while j + NR <= j1 {
            let (bj, cj) = (b.wrapping_add(j), c.wrapping_add(j * ldc));
            let kp = (&mut keep[j - j0..j - j0 + NR], resume, done);
            tile_inner::<S, I, V, NR, FULL>(
                part, a, lda, &masks, bj, ldb, kp, cj, ldc, alpha, beta,
            );
            j += NR;
        }
        while j < j1 {
            let (bj, cj) = (b.wrapping_add(j), c.wrapping_add(j * ldc));
            let kp = (&mut keep[j - j0..j - j0 + 1], resume, done);
            tile_inner::<S, I, V, 1, FULL>(part, a, lda, &masks, bj, ldb, kp, cj, ldc, alpha, beta);
            j += 1;
        }
    }
}

/// `try_gemm_inner_cols` for m <= 64 (up to four row panels).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn gemm_inner_cols<S: Simd, I: Inner>(
    m: usize,
    n: usize,
    cols: I,
    alpha: f32,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    beta: f32,
    c: *mut f32,
    ldc: usize,
) {
    // The listed columns come in blocks of INNER_BLOCK, each taken through every tile of
    // every row panel over a block of C's columns before the next: a block of B (the
    // gradient, cold from the backward passes) then comes from memory once, not once per
    // tile, which made this product run at half its warm rate. Each accumulator is parked
    // between blocks in `keep` and resumed, so every sum runs in the same order as one
    // sweep (same bits).
    let blocks = cols.len().div_ceil(INNER_BLOCK).max(1);
    let mut panels = m.div_ceil(S::PANEL);
    debug_assert!(panels <= PANELS);
    // A last panel of at most TAIL_ROWS rows (AVX2's 2 at 50 = 48 + 2) would run tiles
    // of one row vector, 2/8 full, with one broadcast per multiply-add: as slow as a whole
    // panel. Those rows run along C's columns instead (`inner_tail`), the same chains.
    let tail = m - (panels - 1) * S::PANEL;
    if panels > 1 && tail <= TAIL_ROWS && tail < S::LANES && n >= S::LANES {
        panels -= 1;
        let r0 = panels * S::PANEL;
        let (a, c) = (a.wrapping_add(r0), c.wrapping_add(r0));
        // SAFETY: rows r0..m of A's listed columns and of C's n columns are in bounds
        // (checked by the caller), as are B's n floats of each listed column.
        unsafe {
            match tail {
                1 => inner_tail::<S, I, 1, 12>(n, cols, a, lda, b, ldb, c, ldc, alpha, beta),
                2 => inner_tail::<S, I, 2, 6>(n, cols, a, lda, b, ldb, c, ldc, alpha, beta),
                3 => inner_tail::<S, I, 3, 4>(n, cols, a, lda, b, ldb, c, ldc, alpha, beta),
                _ => inner_tail::<S, I, 4, 2>(n, cols, a, lda, b, ldb, c, ldc, alpha, beta),
            }
        }
    }
    let mut keep: [Parked<S>; PANELS * C_BLOCK] =
        [const { MaybeUninit::uninit() }; PANELS * C_BLOCK];
    let mut j0 = 0;
    // SAFETY: the caller checked the bounds for m x n and every listed index; row panel
    // r covers rows r PANEL..min(m, (r + 1) PANEL).
    unsafe {
        while j0 < n {
            let j1 = (j0 + C_BLOCK).min(n);
            for blk in 0..blocks {
                let lo = (blk * INNER_BLOCK).min(cols.len());
                let part = cols.part(lo, (lo + INNER_BLOCK).min(cols.len()));
                let (resume, done) = (blk > 0, blk + 1 == blocks);
                for r in 0..panels {
                    let i0 = r * S::PANEL;
                    let rows = (m - i0).min(S::PANEL);
                    let (ar, cr) = (a.wrapping_add(i0), c.wrapping_add(i0));
                    let kp = (&mut keep[r * C_BLOCK..(r + 1) * C_BLOCK], resume, done);
                    by_shape!(S, I; rows, inner_tiles(
                            rows,
                            part,
                            ar,
                            lda,
                            b,
                            ldb,
                            kp,
                            (j0, j1),
                            cr,
                            ldc,
                            alpha,
                            beta
                        )
                    );
                }
            }
            j0 = j1;
        }
    }
}
