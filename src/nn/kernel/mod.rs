//! The crate's one boundary for unsafe code: a register-blocked matrix product for the crate's
//! skinny shapes, compiled for AVX2 + FMA and dispatched at run time, with matrixmultiply as the
//! fallback everywhere else; the elementwise loops' AVX2 copies ([`wide_fn!`]); the safe
//! wrapper of `matrixmultiply::sgemm`; and the MXCSR write that flushes denormals. Every entry
//! point here is a safe function that checks its bounds (or its CPU features) before it enters
//! unsafe code; the rest of the crate denies `unsafe_code`, but for the one feature-checked call
//! that each [`wide_fn!`] expansion makes, written in `wide.rs` with its SAFETY argument.
//!
//! Why a kernel of our own: every product of a CommNet step has a short side (the 50 or 200
//! features of a layer, the 1 or 2 rows of a head) and a long side (the 2,880 agents of a
//! batch). matrixmultiply packs both operands into panels before its micro-kernel runs, and on
//! these shapes that packing is a large share of a step. Here the short operand `A` is read in
//! place (its columns are contiguous: a weight matrix, or a layer's gradient), each element of
//! the long operand `B` is broadcast once from wherever its strides put it, and a tile of C
//! stays in registers for the whole inner dimension (16 rows x 6 or 8 rows x 12 in AVX2's 16
//! registers). The products over a subset of a batch's columns (the LSTM's communication
//! classes) read and write the batch in place here, where matrixmultiply needs them gathered
//! and scattered. `commnet bench` times it against matrixmultiply on the crate's shapes;
//! `docs/decisions.md` records why this kernel is kept and what it buys in whole training.
//!
//! **The results are defined by a scalar model.** Every element of C is one fused multiply-add
//! chain over the inner index in order, then `alpha * acc (+ beta * c)`; which tile holds it
//! does not change it. The one reduction across lanes (a few tail rows formed as dot products)
//! uses 16 partial sums and a fixed reduction tree. The tests check the kernel against a scalar
//! model of that arithmetic, bit for bit.
//!
//! The kernel is chosen once per process: AVX2 with FMA if present, else matrixmultiply.
//! `COMMNET_SGEMM=matrixmultiply` forces the fallback (the benchmark's comparison switch).
//! Results differ from matrixmultiply's in float summation order.
//!
//! Layout: this file holds the dispatch and every bounds check; `simd.rs` the vector trait;
//! `panels.rs` the row panels and tiles; `tails.rs` the short last rows; `inner.rs` the products
//! over listed inner indices; `wide.rs` the elementwise copies.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
mod inner;
#[cfg(target_arch = "x86_64")]
mod panels;
#[cfg(target_arch = "x86_64")]
mod simd;
#[cfg(target_arch = "x86_64")]
mod tails;
#[cfg(test)]
mod tests;
mod wide;

pub(crate) use wide::wide_fn;
pub use wide::{add_cols, add_cols_from, embed_gather, embed_scatter, map, zip3};

use std::sync::OnceLock;

/// Which product kernel this process uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// The register-blocked kernel of this module (AVX2 and FMA).
    Avx2,
    /// `matrixmultiply::sgemm` (its own run-time SIMD dispatch).
    MatrixMultiply,
}

/// The kernel in use, detected once: AVX2 + FMA if this CPU has them, unless
/// `COMMNET_SGEMM=matrixmultiply` forces the fallback.
pub fn kernel() -> Kernel {
    static KERNEL: OnceLock<Kernel> = OnceLock::new();
    *KERNEL.get_or_init(|| {
        let forced = std::env::var("COMMNET_SGEMM").unwrap_or_default();
        if forced == "matrixmultiply" {
            return Kernel::MatrixMultiply;
        }
        available()
            .first()
            .copied()
            .unwrap_or(Kernel::MatrixMultiply)
    })
}

/// The builds of this module that this CPU can run (the tests run every one): AVX2 if it has
/// AVX2 and FMA, none otherwise.
pub fn available() -> &'static [Kernel] {
    static AVAILABLE: OnceLock<Vec<Kernel>> = OnceLock::new();
    AVAILABLE.get_or_init(|| {
        let mut out = Vec::new();
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            out.push(Kernel::Avx2);
        }
        out
    })
}

/// Whether [`try_gemm`] takes an m-row product with inner dimension k: the kernel is in use, and
/// not a long inner dimension with more than 64 rows (there matrixmultiply's cache blocking
/// wins, at 200 x 2,880 x 50). This rule decides which products the kernel forms, hence bits.
pub fn suits(m: usize, k: usize) -> bool {
    kernel() != Kernel::MatrixMultiply && !(k > 512 && m > 64)
}

/// `c = alpha * A * B + beta * c` with `A` m x k column-major (column p at `a[p * lda..]`),
/// `B` k x n with element (p, j) at `b[p * rsb + j * csb]`, `c` m x n column-major (`ldc`).
/// With `beta == 0` the old contents of `c` are not read. Returns false, touching nothing, unless
/// [`suits`] (the caller then uses matrixmultiply).
#[allow(clippy::too_many_arguments)]
pub fn try_gemm(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    lda: usize,
    b: &[f32],
    rsb: usize,
    csb: usize,
    beta: f32,
    c: &mut [f32],
    ldc: usize,
) -> bool {
    if !suits(m, k) {
        return false;
    }
    gemm_with(kernel(), m, k, n, alpha, a, lda, b, rsb, csb, beta, c, ldc)
}

/// [`try_gemm`] on a given build (false, touching nothing, for matrixmultiply or a build this
/// CPU lacks, or an empty product). The tests call it with each build this CPU has.
#[allow(clippy::too_many_arguments)]
fn gemm_with(
    isa: Kernel,
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    lda: usize,
    b: &[f32],
    rsb: usize,
    csb: usize,
    beta: f32,
    c: &mut [f32],
    ldc: usize,
) -> bool {
    if m == 0 || n == 0 || k == 0 || !available().contains(&isa) {
        return false;
    }
    // Every index the kernel forms lies inside the three slices (masked lanes are never read
    // or written, so rows past m in a tile need no room).
    assert!(lda >= m && ldc >= m, "try_gemm: leading dimensions");
    assert!(a.len() >= (k - 1) * lda + m, "try_gemm: A too short");
    assert!(
        b.len() > (k - 1) * rsb + (n - 1) * csb,
        "try_gemm: B too short"
    );
    assert!(c.len() >= (n - 1) * ldc + m, "try_gemm: C too short");
    let (a, b, c) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
    let (rsb, csb) = (rsb as isize, csb as isize);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the build's features were detected at run time (`available()`), and the bounds
    // were checked above.
    unsafe {
        match isa {
            Kernel::Avx2 => avx2::gemm(m, k, n, alpha, a, lda, b, rsb, csb, beta, c, ldc),
            Kernel::MatrixMultiply => return false,
        }
    }
    true
}

/// `c[:, j'] = alpha * A * b[:, j'] + beta * c[:, j']` for the columns `j'` of `cols` only: B's
/// column j' is the k floats at `b[j' * ldb..]` and C's the m floats at `c[j' * ldc..]`. This is
/// [`try_gemm`] with the long operand's columns picked by index instead of by stride, so that
/// products over a subset of a batch's columns (the LSTM's communication classes, original-code §4.2 and
/// `Graph::hear_linear`) read and write the batch in place, without a gather and a scatter.
/// Returns false, touching nothing, unless [`suits`].
#[allow(clippy::too_many_arguments)]
pub fn try_gemm_cols(
    m: usize,
    k: usize,
    cols: &[u32],
    alpha: f32,
    a: &[f32],
    lda: usize,
    b: &[f32],
    ldb: usize,
    beta: f32,
    c: &mut [f32],
    ldc: usize,
) -> bool {
    if !suits(m, k) {
        return false;
    }
    gemm_cols_with(kernel(), m, k, cols, alpha, a, lda, b, ldb, beta, c, ldc)
}

/// [`try_gemm_cols`] on a given build.
#[allow(clippy::too_many_arguments)]
fn gemm_cols_with(
    isa: Kernel,
    m: usize,
    k: usize,
    cols: &[u32],
    alpha: f32,
    a: &[f32],
    lda: usize,
    b: &[f32],
    ldb: usize,
    beta: f32,
    c: &mut [f32],
    ldc: usize,
) -> bool {
    if m == 0 || k == 0 || !available().contains(&isa) {
        return false;
    }
    if cols.is_empty() {
        return true;
    }
    assert!(
        lda >= m && ldc >= m && ldb >= k,
        "try_gemm_cols: leading dimensions"
    );
    assert!(a.len() >= (k - 1) * lda + m, "try_gemm_cols: A too short");
    let top = *cols.iter().max().expect("non-empty") as usize;
    assert!(b.len() >= top * ldb + k, "try_gemm_cols: B too short");
    assert!(c.len() >= top * ldc + m, "try_gemm_cols: C too short");
    let (a, b, c) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the build's features were detected at run time (`available()`), and the bounds
    // were checked above for the largest column index, hence for all of them.
    unsafe {
        match isa {
            Kernel::Avx2 => avx2::gemm_cols(m, k, cols, alpha, a, lda, b, ldb, beta, c, ldc),
            Kernel::MatrixMultiply => return false,
        }
    }
    true
}

/// `c = alpha * sum_{p in cols} A[:, p] B[:, p]^T + beta * c`, a product whose *inner*
/// dimension runs over the listed columns only: A's column p is the m floats at `a[p * lda..]`,
/// B's the n floats at `b[p * ldb..]`, `c` is m x n column-major (`ldc`). The weight gradient
/// of one communication class of `Graph::hear_linear` (h^T and g over that class's columns).
/// Returns false, touching nothing, unless the kernel is in use and m <= 64 (a short side: the
/// inner dimension is long by design).
#[allow(clippy::too_many_arguments)]
pub fn try_gemm_inner_cols(
    m: usize,
    n: usize,
    cols: &[u32],
    alpha: f32,
    a: &[f32],
    lda: usize,
    b: &[f32],
    ldb: usize,
    beta: f32,
    c: &mut [f32],
    ldc: usize,
) -> bool {
    gemm_inner_cols_with(kernel(), m, n, cols, alpha, a, lda, b, ldb, beta, c, ldc)
}

/// [`try_gemm_inner_cols`] on a given build.
#[allow(clippy::too_many_arguments)]
fn gemm_inner_cols_with(
    isa: Kernel,
    m: usize,
    n: usize,
    cols: &[u32],
    alpha: f32,
    a: &[f32],
    lda: usize,
    b: &[f32],
    ldb: usize,
    beta: f32,
    c: &mut [f32],
    ldc: usize,
) -> bool {
    if m == 0 || n == 0 || m > 64 || !available().contains(&isa) {
        return false;
    }
    assert!(
        lda >= m && ldb >= n && ldc >= m,
        "try_gemm_inner_cols: leading dimensions"
    );
    assert!(
        c.len() >= (n - 1) * ldc + m,
        "try_gemm_inner_cols: C too short"
    );
    if let Some(&top) = cols.iter().max() {
        let top = top as usize;
        assert!(a.len() >= top * lda + m, "try_gemm_inner_cols: A too short");
        assert!(b.len() >= top * ldb + n, "try_gemm_inner_cols: B too short");
    }
    let (a, b, c) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the build's features were detected at run time (`available()`), and the bounds
    // were checked above for the largest column index.
    unsafe {
        match isa {
            Kernel::Avx2 => avx2::gemm_inner_cols(m, n, cols, alpha, a, lda, b, ldb, beta, c, ldc),
            Kernel::MatrixMultiply => return false,
        }
    }
    true
}

/// The `#[target_feature]` entry points: the generic code of `panels.rs` and `inner.rs`
/// monomorphised for AVX2 and compiled with its features.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::simd::Avx2 as S;
    use super::{inner, panels};

    /// # Safety
    /// AVX2 and FMA are present, and the bounds of `gemm_with` hold for these pointers.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn gemm(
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
        // SAFETY: the caller's guarantees (`gemm_with`).
        unsafe { panels::gemm::<S>(m, k, n, alpha, a, lda, b, rsb, csb, beta, c, ldc) }
    }

    /// # Safety
    /// AVX2 and FMA are present, and the bounds of `gemm_cols_with` hold for these pointers.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn gemm_cols(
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
        // SAFETY: the caller's guarantees (`gemm_cols_with`).
        unsafe { panels::gemm_cols::<S>(m, k, cols, alpha, a, lda, b, ldb, beta, c, ldc) }
    }

    /// # Safety
    /// AVX2 and FMA are present, and the bounds of `gemm_inner_cols_with` hold for these
    /// pointers.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn gemm_inner_cols(
        m: usize,
        n: usize,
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
        // SAFETY: the caller's guarantees (`gemm_inner_cols_with`).
        unsafe {
            inner::gemm_inner_cols::<S, &[u32]>(m, n, cols, alpha, a, lda, b, ldb, beta, c, ldc)
        }
    }
}

/// `matrixmultiply::sgemm` behind a bounds check: `c = alpha A B + beta c` with A m x k
/// (element (i, p) at `a[i rsa + p csa]`), B k x n (`b[p rsb + j csb]`) and C m x n
/// (`c[i rsc + j csc]`), strides non-negative. With `beta == 0` the old contents of `c` are not
/// read. Panics unless every element each stride pattern reaches lies in its slice.
#[allow(clippy::too_many_arguments)]
pub fn sgemm(
    (m, k, n): (usize, usize, usize),
    alpha: f32,
    (a, rsa, csa): (&[f32], usize, usize),
    (b, rsb, csb): (&[f32], usize, usize),
    beta: f32,
    (c, rsc, csc): (&mut [f32], usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    // The largest index of an r x s strided matrix, and whether it fits in `len`.
    let fits = |len: usize, r: usize, s: usize, rs: usize, cs: usize| {
        r == 0 || s == 0 || (r - 1) * rs + (s - 1) * cs < len
    };
    assert!(fits(a.len(), m, k, rsa, csa), "sgemm: A too short");
    assert!(fits(b.len(), k, n, rsb, csb), "sgemm: B too short");
    assert!(fits(c.len(), m, n, rsc, csc), "sgemm: C too short");
    // Two distinct elements of C at one address would make the result depend on the order of
    // sgemm's writes: C must be laid out column-major-like or row-major-like.
    assert!(
        m == 1 || n == 1 || (rsc > 0 && csc > (m - 1) * rsc) || (csc > 0 && rsc > (n - 1) * csc),
        "sgemm: C's elements overlap"
    );
    assert!(
        (m == 1 || rsc > 0) && (n == 1 || csc > 0),
        "sgemm: C's elements overlap"
    );
    // SAFETY: every index sgemm forms, (i, p) -> i rsa + p csa for i < m, p < k, and likewise
    // for B and C, was checked above to lie inside its slice; `c` is a unique borrow, so it
    // cannot alias `a` or `b`, and its strides map distinct elements to distinct addresses.
    // matrixmultiply has no other requirement (it packs A and B and dispatches on the CPU's
    // features itself).
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            alpha,
            a.as_ptr(),
            rsa as isize,
            csa as isize,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            beta,
            c.as_mut_ptr(),
            rsc as isize,
            csc as isize,
        );
    }
}

/// Flush denormal floats to zero on this thread (x86-64: the FTZ and DAZ bits of MXCSR).
///
/// As a policy sharpens, log-probabilities of rejected actions fall below ln(f32::MIN_POSITIVE)
/// and their gradients become denormal; every product with them then takes a microcode path
/// about 100x slower, enough to slow a lever REINFORCE epoch several times over. Values that
/// small carry no information for training. Every rollout calls this on the thread it runs on
/// (it is one register write).
pub fn flush_denormals() {
    #[cfg(target_arch = "x86_64")]
    #[allow(deprecated)]
    // SAFETY: reading and writing MXCSR only changes this thread's floating-point mode; setting
    // FTZ (bit 15) and DAZ (bit 6) is supported by every x86-64 CPU with SSE2/SSE3.
    unsafe {
        use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
        _mm_setcsr(_mm_getcsr() | 0x8040);
    }
}
