//! The vector operations the blocked product needs, as a trait over one instruction set (AVX2
//! with FMA, the one build): the tile code of `panels.rs`, `tails.rs` and `inner.rs` is written
//! against it, with the lane count and panel height as constants. Every method is
//! `#[inline(always)]` and reached only from the `#[target_feature]` entry points of `mod.rs`,
//! where the intrinsics inline.
//!
//! Safety contract of every method: the caller runs inside a function compiled with AVX2 and
//! FMA, entered only after `available()` detected both; for a load or store, the unmasked lanes
//! at the pointer lie inside one live allocation (masked lanes are never accessed).

use std::arch::x86_64::*;

pub(super) trait Simd {
    /// f32 lanes per vector.
    const LANES: usize;
    /// Rows of a full row panel, the tallest tile (16: two vectors of 8 in 16 registers).
    const PANEL: usize;
    type V: Copy;
    type M: Copy;
    unsafe fn zero() -> Self::V;
    unsafe fn splat(x: f32) -> Self::V;
    /// `a * b + c`, rounded once.
    unsafe fn fmadd(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
    /// The mask of a vector's first `lanes` lanes (0 to LANES).
    unsafe fn mask(lanes: usize) -> Self::M;
    /// The unmasked lanes from memory; the others read as 0 and are never accessed.
    unsafe fn load(m: Self::M, p: *const f32) -> Self::V;
    /// A whole vector from memory (a full one: the inner loops need no mask test).
    unsafe fn load_full(p: *const f32) -> Self::V;
    /// The unmasked lanes to memory; the others are never accessed.
    unsafe fn store(m: Self::M, p: *mut f32, v: Self::V);
    /// The sum of 16 lanes (`parts[0]` holding lanes 0-7, `parts[1]` lanes 8-15) in the order of
    /// a 16-lane tree: halves, then quarters, then pairs. The tail rows' dot products
    /// (`tails::tail_dots`) are defined by this order, so it is part of the results' bits.
    unsafe fn reduce16(parts: [Self::V; 2]) -> f32;
}

/// AVX2 with FMA: 8 lanes, 16 registers; a mask is a lane vector for `vmaskmovps`, used only
/// on a partial vector (a full one takes the plain load and store).
pub(super) struct Avx2;

#[derive(Clone, Copy)]
pub(super) struct Mask8 {
    bits: __m256i,
    full: bool,
}

impl Simd for Avx2 {
    const LANES: usize = 8;
    const PANEL: usize = 16;
    type V = __m256;
    type M = Mask8;
    #[inline(always)]
    unsafe fn zero() -> __m256 {
        // SAFETY: AVX was detected by the entry point's caller (the trait's contract).
        unsafe { _mm256_setzero_ps() }
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> __m256 {
        // SAFETY: as for `zero`.
        unsafe { _mm256_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn fmadd(a: __m256, b: __m256, c: __m256) -> __m256 {
        // SAFETY: FMA was detected by the entry point's caller (the trait's contract).
        unsafe { _mm256_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn mul(a: __m256, b: __m256) -> __m256 {
        // SAFETY: as for `zero`.
        unsafe { _mm256_mul_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn load_full(p: *const f32) -> __m256 {
        // SAFETY: AVX was detected, and the caller guarantees that the 8 floats at p are in
        // bounds (the trait's contract).
        unsafe { _mm256_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn mask(lanes: usize) -> Mask8 {
        // SAFETY: AVX2 was detected by the entry point's caller (the trait's contract).
        unsafe {
            let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
            Mask8 {
                bits: _mm256_cmpgt_epi32(_mm256_set1_epi32(lanes.min(8) as i32), lane),
                full: lanes >= 8,
            }
        }
    }
    #[inline(always)]
    unsafe fn load(m: Mask8, p: *const f32) -> __m256 {
        // SAFETY: the caller guarantees the unmasked lanes are in bounds (vmaskmovps does
        // not access the masked ones) and has detected the features.
        unsafe {
            if m.full {
                _mm256_loadu_ps(p)
            } else {
                _mm256_maskload_ps(p, m.bits)
            }
        }
    }
    #[inline(always)]
    unsafe fn store(m: Mask8, p: *mut f32, v: __m256) {
        // SAFETY: as for `load`.
        unsafe {
            if m.full {
                _mm256_storeu_ps(p, v)
            } else {
                _mm256_maskstore_ps(p, m.bits, v)
            }
        }
    }
    #[inline(always)]
    unsafe fn reduce16(parts: [__m256; 2]) -> f32 {
        // s[i] = x[i] + x[i + 8], t[i] = s[i] + s[i + 4], then (t[0] + t[2]) + (t[1] + t[3]).
        let mut s = [0f32; 8];
        // SAFETY: s holds the 8 floats stored; AVX was detected (the trait's contract).
        unsafe { _mm256_storeu_ps(s.as_mut_ptr(), _mm256_add_ps(parts[0], parts[1])) };
        let t: [f32; 4] = std::array::from_fn(|i| s[i] + s[i + 4]);
        (t[0] + t[2]) + (t[1] + t[3])
    }
}
