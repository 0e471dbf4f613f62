//! The rows a register tile would fill poorly: the last 1-4 rows of a product (AVX2's 2 at
//! 50 = 48 + 2), run along C's columns from 8 x 8 blocks of B transposed in registers
//! (`tail_rows`, `inner_tail`), or as dot products along k (`tail_dots`). Each keeps the
//! arithmetic the tiles' callers promise for its rows (see the tests), so the bits do not depend
//! on which of these paths a row takes beyond the rules that pick them.
//!
//! Safety throughout: the entry points' callers (`mod.rs`) have checked every bound and detected
//! AVX2 and FMA; masked lanes are never accessed.

use super::inner::Inner;
use super::panels::store_one;
use super::simd::Simd;
use std::arch::x86_64::*;

/// The 8 floats `p0..p0 + 8` of B's columns `j..j + 8` (column l at `b + (j + l) csb`),
/// transposed: vector q holds B(p0 + q, j..j + 8). The classic unpack / shuffle / lane
/// permute sequence (24 shuffles for 64 floats), AVX (every build here has AVX2).
#[inline(always)]
pub(super) unsafe fn load_transposed8(
    b: *const f32,
    csb: usize,
    p0: usize,
    j: usize,
) -> [__m256; 8] {
    // SAFETY: the caller guarantees the 8 floats at b + (j + l) csb + p0 are in bounds for
    // l < 8, and that AVX is available.
    unsafe {
        let r: [__m256; 8] =
            std::array::from_fn(|l| _mm256_loadu_ps(b.wrapping_add((j + l) * csb + p0)));
        let t0 = _mm256_unpacklo_ps(r[0], r[1]);
        let t1 = _mm256_unpackhi_ps(r[0], r[1]);
        let t2 = _mm256_unpacklo_ps(r[2], r[3]);
        let t3 = _mm256_unpackhi_ps(r[2], r[3]);
        let t4 = _mm256_unpacklo_ps(r[4], r[5]);
        let t5 = _mm256_unpackhi_ps(r[4], r[5]);
        let t6 = _mm256_unpacklo_ps(r[6], r[7]);
        let t7 = _mm256_unpackhi_ps(r[6], r[7]);
        let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        [
            _mm256_permute2f128_ps::<0x20>(u0, u4),
            _mm256_permute2f128_ps::<0x20>(u1, u5),
            _mm256_permute2f128_ps::<0x20>(u2, u6),
            _mm256_permute2f128_ps::<0x20>(u3, u7),
            _mm256_permute2f128_ps::<0x31>(u0, u4),
            _mm256_permute2f128_ps::<0x31>(u1, u5),
            _mm256_permute2f128_ps::<0x31>(u2, u6),
            _mm256_permute2f128_ps::<0x31>(u3, u7),
        ]
    }
}

/// T rows (T <= TAIL_ROWS) of a product with B's columns contiguous, vectorised along C's
/// columns 8 at a time: C(r, j..j + 8) gathers A(r, p) broadcast times B(p, j..j + 8),
/// taken from 8 x 8 blocks of B transposed in registers (the last k % 8 inner indices
/// gathered one by one), the columns past a multiple of 8 as scalar chains. Each element is
/// the same chain over p in order as in a tile, and the same write-back, so the same bits.
#[inline(always)]
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
pub(super) unsafe fn tail_rows<const T: usize>(
    k: usize,
    n: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    csb: usize,
    c: *mut f32,
    ldc: usize,
    alpha: f32,
    beta: f32,
) {
    // SAFETY (whole function): A's T x k at a (column p at a + p lda), B's k x n (column j
    // at b + j csb) and C's T x n (column j at c + j ldc) are in bounds; AVX2 and FMA are
    // available (the caller's build).
    unsafe {
        let out =
            |r: usize, j: usize, acc: f32| store_one(c.wrapping_add(r + j * ldc), acc, alpha, beta);
        let blocks = k / 8;
        let mut j = 0;
        while j + 8 <= n {
            let mut acc = [_mm256_setzero_ps(); T];
            for q0 in 0..blocks {
                let rows = load_transposed8(b, csb, 8 * q0, j);
                for (q, &y) in rows.iter().enumerate() {
                    let ap = a.wrapping_add((8 * q0 + q) * lda);
                    for r in 0..T {
                        acc[r] = _mm256_fmadd_ps(_mm256_set1_ps(*ap.wrapping_add(r)), y, acc[r]);
                    }
                }
            }
            for p in 8 * blocks..k {
                let bp = b.wrapping_add(j * csb + p);
                let y: [f32; 8] = std::array::from_fn(|l| *bp.wrapping_add(l * csb));
                let y = _mm256_loadu_ps(y.as_ptr());
                let ap = a.wrapping_add(p * lda);
                for r in 0..T {
                    acc[r] = _mm256_fmadd_ps(_mm256_set1_ps(*ap.wrapping_add(r)), y, acc[r]);
                }
            }
            let mut lanes = [0f32; 8];
            for r in 0..T {
                _mm256_storeu_ps(lanes.as_mut_ptr(), acc[r]);
                for (l, &x) in lanes.iter().enumerate() {
                    out(r, j + l, x);
                }
            }
            j += 8;
        }
        for j in j..n {
            for r in 0..T {
                let mut acc = 0f32;
                for p in 0..k {
                    acc = (*a.wrapping_add(r + p * lda)).mul_add(*b.wrapping_add(j * csb + p), acc);
                }
                out(r, j, acc);
            }
        }
    }
}

pub(super) const TAIL_ROWS: usize = 4;
pub(super) const TAIL_K: usize = 512;

/// Rows `r0..r0 + tail` of C over the listed columns, each a dot product of A's row
/// (gathered once, contiguous) with B's column: 16 partial sums along k (two vectors), then
/// `Simd::reduce16`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn tail_dots<S: Simd, I: Inner>(
    r0: usize,
    tail: usize,
    k: usize,
    cols: I,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    alpha: f32,
    beta: f32,
) {
    let mut rows = [[0f32; TAIL_K]; TAIL_ROWS];
    let parts = 16 / S::LANES;
    // SAFETY (whole function): A's rows r0..r0 + tail over k columns, B's listed columns
    // (k floats each) and C's rows r0..r0 + tail of the listed columns are in bounds.
    unsafe {
        for (r, row) in rows.iter_mut().enumerate().take(tail) {
            for (p, x) in row.iter_mut().enumerate().take(k) {
                *x = *a.wrapping_add(r0 + r + p * lda);
            }
        }
        let (full, rest) = (k / 16, k % 16);
        let all = S::mask(S::LANES);
        let rest_masks: [S::M; 2] =
            std::array::from_fn(|q| S::mask(rest.saturating_sub(q * S::LANES).min(S::LANES)));
        for t in 0..cols.len() {
            let j = cols.at(t);
            let bp = b.wrapping_add(j * ldb);
            let cp = c.wrapping_add(r0 + j * ldc);
            for (r, row) in rows.iter().enumerate().take(tail) {
                let mut acc = [S::zero(); 2];
                for q in 0..full {
                    for (part, acc) in acc.iter_mut().enumerate().take(parts) {
                        let at = 16 * q + part * S::LANES;
                        let x = S::load(all, row.as_ptr().add(at));
                        let y = S::load(all, bp.wrapping_add(at));
                        *acc = S::fmadd(x, y, *acc);
                    }
                }
                if rest != 0 {
                    for (part, acc) in acc.iter_mut().enumerate().take(parts) {
                        let at = 16 * full + part * S::LANES;
                        let x = S::load(rest_masks[part], row.as_ptr().add(at));
                        let y = S::load(rest_masks[part], bp.wrapping_add(at));
                        *acc = S::fmadd(x, y, *acc);
                    }
                }
                let dot = alpha * S::reduce16(acc);
                let out = cp.wrapping_add(r);
                *out = if beta != 0.0 { dot + beta * *out } else { dot };
            }
        }
    }
}

/// T rows (T <= TAIL_ROWS, under a vector) of a `gemm_inner_cols` product, vectorised
/// along C's columns in chunks of NV vectors: C(r, j..j + LANES) gathers A(r, p) broadcast
/// times B's column p (contiguous along j). Each element is the same chain over the listed
/// inner indices in their order as in a tile, and the same write-back, so the same bits.
/// The register budget: T broadcasts, T x NV accumulators and one B vector (16 on AVX2).
#[inline(always)]
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
pub(super) unsafe fn inner_tail<S: Simd, I: Inner, const T: usize, const NV: usize>(
    n: usize,
    cols: I,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    alpha: f32,
    beta: f32,
) {
    // SAFETY (whole function): for each listed p, A's T floats at a + p lda and B's n
    // floats at b + p ldb are in bounds, as are C's T rows of its n columns; masked lanes
    // (past column n) are never accessed.
    unsafe {
        let width = S::LANES * NV;
        let mut j0 = 0;
        while j0 < n {
            let w = (n - j0).min(width);
            let masks: [S::M; NV] =
                std::array::from_fn(|v| S::mask(w.saturating_sub(v * S::LANES).min(S::LANES)));
            let mut acc = [[S::zero(); NV]; T];
            let full = w == width;
            for q in 0..cols.len() {
                let p = cols.at(q);
                let (ap, bp) = (a.wrapping_add(p * lda), b.wrapping_add(p * ldb + j0));
                let x: [S::V; T] = std::array::from_fn(|r| S::splat(*ap.wrapping_add(r)));
                for v in 0..NV {
                    let y = if full {
                        S::load_full(bp.wrapping_add(S::LANES * v))
                    } else {
                        S::load(masks[v], bp.wrapping_add(S::LANES * v))
                    };
                    for r in 0..T {
                        acc[r][v] = S::fmadd(x[r], y, acc[r][v]);
                    }
                }
            }
            // Write-back as `store_tile` does it: alpha acc, then + beta old fused.
            let mut lanes = [0f32; 16];
            for r in 0..T {
                for v in 0..NV {
                    let jv = j0 + S::LANES * v;
                    if jv >= j0 + w {
                        break;
                    }
                    S::store(S::mask(S::LANES), lanes.as_mut_ptr(), acc[r][v]);
                    for (l, &x) in lanes.iter().enumerate().take((j0 + w - jv).min(S::LANES)) {
                        store_one(c.wrapping_add(r + (jv + l) * ldc), x, alpha, beta);
                    }
                }
            }
            j0 += w;
        }
    }
}
