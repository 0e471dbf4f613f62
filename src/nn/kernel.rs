//! A register-blocked matrix product for the crate's skinny shapes, written once over the vector
//! width and compiled for AVX-512 and for AVX2 + FMA, dispatched at run time, with
//! matrixmultiply as the fallback everywhere else.
//!
//! Why: every product of a CommNet step has a short side (the 50 or 200 features of a layer, the
//! 1 or 2 rows of a head) and a long side (the 2,880 agents of a batch). matrixmultiply packs
//! both operands into panels before its micro-kernel runs; on these shapes that packing was 16%
//! of a step and its kernel reached about 50 GFLOP/s on the AVX-512 Xeon of sessions 3-11
//! (measured with `commnet bench`).
//! Here the short operand `A` is read in place (its columns are contiguous: a weight matrix, or a
//! layer's gradient), each element of the long operand `B` is broadcast once from wherever its
//! strides put it, and a tile of C stays in registers for the whole inner dimension (AVX-512:
//! up to 64 rows x 6..16 columns in 32 registers; AVX2: 16 rows x 6 or 8 rows x 12 in 16).
//! `commnet bench` times it against matrixmultiply in alternation on the crate's shapes: on
//! AVX-512, 1.2-1.6x matrixmultiply's rate on a hop, the encoder and both gradient shapes (103
//! against 87 GFLOP/s forward, 91 against 63 for the weight gradient in one run), about equal on
//! the LSTM's 200-row gate product. On AVX2 (an EPYC, session 12) 1.0-1.1x on plain products and
//! 2x on a head's weight gradient. The products over a subset of a batch's columns (the LSTM's
//! communication classes) read and write the batch in place here, where matrixmultiply needs
//! them gathered and scattered: 1.2x on AVX2 with the copies counted.
//!
//! **The two builds give the same bits.** Every element of C is one fused multiply-add chain over
//! the inner index in order, then `alpha * acc (+ beta * c)`; which tile or vector width holds it
//! does not change it. The one reduction across lanes (a few tail rows formed as dot products)
//! keeps AVX-512's 16 partial sums and its reduction tree on AVX2 too. So a run trained on an
//! AVX-512 machine is repeated bit for bit on an AVX2 one; the tests check both builds against
//! a scalar model of that arithmetic, bit for bit.
//!
//! The kernel is chosen once per process: AVX-512F if present, else AVX2 with FMA, else
//! matrixmultiply. `COMMNET_SGEMM=matrixmultiply` forces the fallback (the benchmark's
//! comparison switch), `COMMNET_SGEMM=avx2` the AVX2 build on an AVX-512 machine. Results
//! differ from matrixmultiply's in float summation order.
#![allow(unsafe_code)]

use std::sync::OnceLock;

/// Which product kernel this process uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// The register-blocked kernel of this file, 16 lanes (AVX-512F).
    Avx512,
    /// The same kernel, 8 lanes (AVX2 and FMA): the same results.
    Avx2,
    /// `matrixmultiply::sgemm` (its own run-time SIMD dispatch).
    MatrixMultiply,
}

/// The kernel in use, detected once: the widest of AVX-512F and AVX2 + FMA that this CPU has,
/// unless `COMMNET_SGEMM` says `matrixmultiply` (or `avx2`, to take the narrower build).
pub fn kernel() -> Kernel {
    static KERNEL: OnceLock<Kernel> = OnceLock::new();
    *KERNEL.get_or_init(|| {
        let forced = std::env::var("COMMNET_SGEMM").unwrap_or_default();
        let available = available();
        match forced.as_str() {
            "matrixmultiply" => Kernel::MatrixMultiply,
            "avx2" if available.contains(&Kernel::Avx2) => Kernel::Avx2,
            _ => available.first().copied().unwrap_or(Kernel::MatrixMultiply),
        }
    })
}

/// The builds of this file that this CPU can run, widest first (the tests run every one).
pub fn available() -> &'static [Kernel] {
    static AVAILABLE: OnceLock<Vec<Kernel>> = OnceLock::new();
    AVAILABLE.get_or_init(|| {
        let mut out = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                out.push(Kernel::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                out.push(Kernel::Avx2);
            }
        }
        out
    })
}

/// Whether [`try_gemm`] takes an m-row product with inner dimension k: a build of this file is
/// in use, and not a long inner dimension with more than 64 rows (there matrixmultiply's cache
/// blocking wins, 50 against 45 GFLOP/s at 200 x 2,880 x 50). The same rule for both builds, so
/// that they choose the same products (and give the same bits).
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
/// CPU lacks, or an empty product).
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
            Kernel::Avx512 => avx512::gemm(m, k, n, alpha, a, lda, b, rsb, csb, beta, c, ldc),
            Kernel::Avx2 => avx2::gemm(m, k, n, alpha, a, lda, b, rsb, csb, beta, c, ldc),
            Kernel::MatrixMultiply => return false,
        }
    }
    true
}

/// `c[:, j'] = alpha * A * b[:, j'] + beta * c[:, j']` for the columns `j'` of `cols` only: B's
/// column j' is the k floats at `b[j' * ldb..]` and C's the m floats at `c[j' * ldc..]`. This is
/// [`try_gemm`] with the long operand's columns picked by index instead of by stride, so that
/// products over a subset of a batch's columns (the LSTM's communication classes, notes 3.2 and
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
            Kernel::Avx512 => avx512::gemm_cols(m, k, cols, alpha, a, lda, b, ldb, beta, c, ldc),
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
/// Returns false, touching nothing, unless a build of this file is in use and m <= 64 (a short
/// side: the inner dimension is long by design).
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
            Kernel::Avx512 => {
                avx512::gemm_inner_cols(m, n, cols, alpha, a, lda, b, ldb, beta, c, ldc)
            }
            Kernel::Avx2 => avx2::gemm_inner_cols(m, n, cols, alpha, a, lda, b, ldb, beta, c, ldc),
            Kernel::MatrixMultiply => return false,
        }
    }
    true
}

wide_fn! {
    /// Apply `f` elementwise, `out[i] = f(x[i])`, 16 lanes wide on AVX-512 (8 on AVX2), so the
    /// rational tanh of `tensor::fast_tanh` no longer runs at SSE's 4 (it was 9% of a step).
    pub fn map(out: &mut [f32], x: &[f32], f: impl Fn(f32) -> f32) {
        assert_eq!(out.len(), x.len(), "map: lengths differ");
        for (o, &v) in out.iter_mut().zip(x) {
            *o = f(v);
        }
    }
}

wide_fn! {
    /// `out[i] = f(out[i], x[i], y[i])` (elementwise ops and their backward passes).
    pub fn zip3(out: &mut [f32], x: &[f32], y: &[f32], f: impl Fn(f32, f32, f32) -> f32) {
        assert!(out.len() == x.len() && x.len() == y.len(), "zip3: lengths differ");
        for ((o, &a), &b) in out.iter_mut().zip(x).zip(y) {
            *o = f(*o, a, b);
        }
    }
}

/// Define a function compiled three times, for baseline x86-64, for AVX-512 and for AVX2 + FMA,
/// the wide copies chosen at run time with the product kernel (same operations in the same
/// order, so the same results: Rust does not contract `a * b + c` into a fused multiply-add on
/// any target; the gain is 16- or 8-lane vectorisation of plain loops where baseline x86-64 has
/// SSE2's 4). The body is written once; each wide copy is a nested `#[target_feature]`
/// function, called only after `kernel()` has detected its features.
macro_rules! wide_fn {
    ($(#[$m:meta])* $vis:vis fn $name:ident ( $($arg:ident : $ty:ty),* $(,)? ) $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                #[allow(clippy::too_many_arguments, unsafe_code)]
                unsafe fn wide($($arg: $ty),*) $body
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments, unsafe_code)]
                unsafe fn wide8($($arg: $ty),*) $body
                match $crate::nn::kernel::kernel() {
                    $crate::nn::kernel::Kernel::Avx512 => {
                        // SAFETY: AVX-512F was detected at run time (`kernel()`).
                        #[allow(unsafe_code)]
                        unsafe { wide($($arg),*) };
                        return;
                    }
                    $crate::nn::kernel::Kernel::Avx2 => {
                        // SAFETY: AVX2 and FMA were detected at run time (`kernel()`).
                        #[allow(unsafe_code)]
                        unsafe { wide8($($arg),*) };
                        return;
                    }
                    $crate::nn::kernel::Kernel::MatrixMultiply => {}
                }
            }
            $body
        }
    };
}
pub(crate) use wide_fn;

wide_fn! {
    /// `out[:, j] += bias` for every column j of a column-major matrix with `bias.len()` rows.
    pub fn add_cols(out: &mut [f32], bias: &[f32]) {
        for col in out.chunks_exact_mut(bias.len().max(1)) {
            for (o, &b) in col.iter_mut().zip(bias) {
                *o += b;
            }
        }
    }
}

wide_fn! {
    /// `out[:, j] = x[:, j] + bias` (the tape's add_bias).
    pub fn add_cols_from(out: &mut [f32], x: &[f32], bias: &[f32]) {
        let r = bias.len().max(1);
        for (o, xc) in out.chunks_exact_mut(r).zip(x.chunks_exact(r)) {
            for ((o, &x), &b) in o.iter_mut().zip(xc).zip(bias) {
                *o = x + b;
            }
        }
    }
}

wide_fn! {
    /// The embedding bag's forward: column j of `out` (d rows) is `bias` (or 0) plus the sum of
    /// the table's columns `ids[offs[j]..offs[j + 1]]`.
    pub fn embed_gather(
        d: usize,
        offs: &[u32],
        ids: &[u32],
        table: &[f32],
        bias: Option<&[f32]>,
        out: &mut [f32],
    ) {
        for (j, col) in out.chunks_exact_mut(d.max(1)).enumerate() {
            match bias {
                Some(b) => col.copy_from_slice(b),
                None => col.fill(0.0),
            }
            for &k in &ids[offs[j] as usize..offs[j + 1] as usize] {
                let e = &table[k as usize * d..(k as usize + 1) * d];
                for (o, &x) in col.iter_mut().zip(e) {
                    *o += x;
                }
            }
        }
    }
}

wide_fn! {
    /// The embedding table's gradient, the adjoint of [`embed_gather`]: column k of `dt` gets the
    /// sum of the gradient columns j whose bag holds word k.
    pub fn embed_scatter(d: usize, offs: &[u32], ids: &[u32], g: &[f32], dt: &mut [f32]) {
        for (j, gc) in g.chunks_exact(d.max(1)).enumerate() {
            for &k in &ids[offs[j] as usize..offs[j + 1] as usize] {
                for (o, &x) in dt[k as usize * d..(k as usize + 1) * d].iter_mut().zip(gc) {
                    *o += x;
                }
            }
        }
    }
}

/// The vector operations the blocked product needs, for one instruction set. Every method is
/// `#[inline(always)]` and reached only from the `#[target_feature]` entry points that
/// [`build!`] defines, where the intrinsics inline.
#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    pub(super) trait Simd {
        /// f32 lanes per vector.
        const LANES: usize;
        /// Rows of a full row panel, the tallest tile (64 in 32 registers, 16 in 16).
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
        /// The sum of 16 lanes, in the order of AVX-512's `_mm512_reduce_add_ps` (halves, then
        /// quarters, then pairs): one vector on AVX-512 (`parts[1]` unused), `parts[0]` holding
        /// lanes 0-7 and `parts[1]` lanes 8-15 on AVX2.
        unsafe fn reduce16(parts: [Self::V; 2]) -> f32;
    }

    /// The methods of [`Simd`] that are one intrinsic each, for a vector type and its intrinsics.
    macro_rules! plain_ops {
        ($v:ty, $zero:ident, $splat:ident, $fmadd:ident, $mul:ident, $loadu:ident) => {
            #[inline(always)]
            unsafe fn zero() -> $v {
                // SAFETY: the features were detected by the entry point's caller.
                unsafe { $zero() }
            }
            #[inline(always)]
            unsafe fn splat(x: f32) -> $v {
                // SAFETY: as for `zero`.
                unsafe { $splat(x) }
            }
            #[inline(always)]
            unsafe fn fmadd(a: $v, b: $v, c: $v) -> $v {
                // SAFETY: as for `zero`.
                unsafe { $fmadd(a, b, c) }
            }
            #[inline(always)]
            unsafe fn mul(a: $v, b: $v) -> $v {
                // SAFETY: as for `zero`.
                unsafe { $mul(a, b) }
            }
            #[inline(always)]
            unsafe fn load_full(p: *const f32) -> $v {
                // SAFETY: the features were detected, and the caller guarantees that a whole
                // vector's floats are in bounds.
                unsafe { $loadu(p) }
            }
        };
    }

    /// AVX-512F: 16 lanes, 32 registers, masks in mask registers.
    pub(super) struct Avx512;

    impl Simd for Avx512 {
        const LANES: usize = 16;
        const PANEL: usize = 64;
        type V = __m512;
        type M = __mmask16;
        plain_ops!(
            __m512,
            _mm512_setzero_ps,
            _mm512_set1_ps,
            _mm512_fmadd_ps,
            _mm512_mul_ps,
            _mm512_loadu_ps
        );
        #[inline(always)]
        unsafe fn mask(lanes: usize) -> __mmask16 {
            if lanes >= 16 {
                0xffff
            } else {
                ((1u32 << lanes) - 1) as __mmask16
            }
        }
        #[inline(always)]
        unsafe fn load(m: __mmask16, p: *const f32) -> __m512 {
            // SAFETY: the caller guarantees the unmasked lanes are in bounds.
            unsafe { _mm512_maskz_loadu_ps(m, p) }
        }
        #[inline(always)]
        unsafe fn store(m: __mmask16, p: *mut f32, v: __m512) {
            // SAFETY: the caller guarantees the unmasked lanes are in bounds.
            unsafe { _mm512_mask_storeu_ps(p, m, v) }
        }
        #[inline(always)]
        unsafe fn reduce16(parts: [__m512; 2]) -> f32 {
            // SAFETY: the features were detected by the entry point's caller.
            unsafe { _mm512_reduce_add_ps(parts[0]) }
        }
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
        plain_ops!(
            __m256,
            _mm256_setzero_ps,
            _mm256_set1_ps,
            _mm256_fmadd_ps,
            _mm256_mul_ps,
            _mm256_loadu_ps
        );
        #[inline(always)]
        unsafe fn mask(lanes: usize) -> Mask8 {
            // SAFETY: the features were detected by the entry point's caller.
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
            // _mm512_reduce_add_ps: s[i] = x[i] + x[i + 8], t[i] = s[i] + s[i + 4],
            // then (t[0] + t[2]) + (t[1] + t[3]).
            let mut s = [0f32; 8];
            // SAFETY: s holds 8 floats.
            unsafe { _mm256_storeu_ps(s.as_mut_ptr(), _mm256_add_ps(parts[0], parts[1])) };
            let t: [f32; 4] = std::array::from_fn(|i| s[i] + s[i + 4]);
            (t[0] + t[2]) + (t[1] + t[3])
        }
    }
}

/// The blocked product, generic over the instruction set. Safety throughout: the entry points'
/// callers have checked every bound for m x n (or every listed column) and detected `S`'s
/// features; masked lanes are never accessed.
#[cfg(target_arch = "x86_64")]
mod blocked {
    use super::simd::Simd;
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;

    /// Run `$f::<S, V, NR>` for a panel of `$rows` rows (at most `S::PANEL`): V vectors of rows
    /// by NR columns of accumulators, as many as the registers hold (AVX-512: 24 of 32 at 64
    /// rows, 16 below; AVX2: 12 of 16, plus the A vectors and the broadcast).
    macro_rules! by_shape {
        ($s:ident $(, $t:ident)*; $rows:expr, $f:ident($($arg:expr),* $(,)?)) => {
            match ($s::LANES, $rows.div_ceil($s::LANES), $rows % $s::LANES == 0) {
                (16, 4, true) => $f::<$s, $($t,)* 4, 6, true>($($arg),*),
                (16, 4, false) => $f::<$s, $($t,)* 4, 6, false>($($arg),*),
                (16, 3, true) => $f::<$s, $($t,)* 3, 8, true>($($arg),*),
                (16, 3, false) => $f::<$s, $($t,)* 3, 8, false>($($arg),*),
                (16, 2, true) => $f::<$s, $($t,)* 2, 12, true>($($arg),*),
                (16, 2, false) => $f::<$s, $($t,)* 2, 12, false>($($arg),*),
                (16, _, true) => $f::<$s, $($t,)* 1, 16, true>($($arg),*),
                (16, _, false) => $f::<$s, $($t,)* 1, 16, false>($($arg),*),
                (_, 2, true) => $f::<$s, $($t,)* 2, 6, true>($($arg),*),
                (_, 2, false) => $f::<$s, $($t,)* 2, 6, false>($($arg),*),
                (_, _, true) => $f::<$s, $($t,)* 1, 12, true>($($arg),*),
                (_, _, false) => $f::<$s, $($t,)* 1, 12, false>($($arg),*),
            }
        };
    }

    /// A-vector v of a tile with V vectors: a plain load unless it is the last one of a
    /// partial panel (FULL false), whose rows past the panel's are masked.
    #[inline(always)]
    unsafe fn load_a<S: Simd, const V: usize, const FULL: bool>(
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
    unsafe fn row_masks<S: Simd>(rows: usize) -> [S::M; 4] {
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
    unsafe fn store_one(cp: *mut f32, acc: f32, alpha: f32, beta: f32) {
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
    unsafe fn store_tile<S: Simd, const V: usize, const NR: usize>(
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
    unsafe fn tile<S: Simd, const V: usize, const NR: usize, const FULL: bool>(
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
    unsafe fn panel<S: Simd, const V: usize, const NR: usize, const FULL: bool>(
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
        // 2,880) from beyond L2: 24 against matrixmultiply's 60 GFLOP/s here. The blocked sweep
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
        // transposed), by the tail rows' rule (16 partial sums), so the same on both builds.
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
        let by_columns =
            m > S::PANEL && tail <= TAIL_ROWS && rsb == 1 && csb > 0 && n >= 8 && k >= 8;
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

    /// The 8 floats `p0..p0 + 8` of B's columns `j..j + 8` (column l at `b + (j + l) csb`),
    /// transposed: vector q holds B(p0 + q, j..j + 8). The classic unpack / shuffle / lane
    /// permute sequence (24 shuffles for 64 floats), AVX (every build here has AVX2).
    #[inline(always)]
    unsafe fn load_transposed8(b: *const f32, csb: usize, p0: usize, j: usize) -> [__m256; 8] {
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
    unsafe fn tail_rows<const T: usize>(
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
            let out = |r: usize, j: usize, acc: f32| {
                store_one(c.wrapping_add(r + j * ldc), acc, alpha, beta)
            };
            let blocks = k / 8;
            let mut j = 0;
            while j + 8 <= n {
                let mut acc = [_mm256_setzero_ps(); T];
                for q0 in 0..blocks {
                    let rows = load_transposed8(b, csb, 8 * q0, j);
                    for (q, &y) in rows.iter().enumerate() {
                        let ap = a.wrapping_add((8 * q0 + q) * lda);
                        for r in 0..T {
                            acc[r] =
                                _mm256_fmadd_ps(_mm256_set1_ps(*ap.wrapping_add(r)), y, acc[r]);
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
                        acc = (*a.wrapping_add(r + p * lda))
                            .mul_add(*b.wrapping_add(j * csb + p), acc);
                    }
                    out(r, j, acc);
                }
            }
        }
    }

    /// All `m` rows (V vectors, the last masked) x NR <= 2 columns of C in one tile, over the
    /// whole of k: [`tile`]'s chains and write-back with up to 8 row vectors.
    #[inline(always)]
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    unsafe fn tall<S: Simd, const V: usize, const NR: usize>(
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
    unsafe fn tile_cols<S: Simd, const V: usize, const NR: usize, const FULL: bool>(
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
    unsafe fn panel_cols<S: Simd, const V: usize, const NR: usize, const FULL: bool>(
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
                let cs: [*mut f32; NR] =
                    std::array::from_fn(|j| c.wrapping_add(ch[j] as usize * ldc));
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
        // product, 50 = 48 + 2 rows over k = 200) would fill a fourth AVX-512 vector 2/16 full:
        // those rows are formed as dot products along k instead, a fifth of the multiply-adds.
        // The rule counts in 16s on AVX2 too, so that both builds form the same rows this way.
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

    const TAIL_ROWS: usize = 4;
    const TAIL_K: usize = 512;

    /// Rows `r0..r0 + tail` of C over the listed columns, each a dot product of A's row
    /// (gathered once, contiguous) with B's column: 16 partial sums along k (one AVX-512
    /// vector, two AVX2 ones), then `Simd::reduce16`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn tail_dots<S: Simd, I: Inner>(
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

    /// T rows (T <= TAIL_ROWS, under a vector) of a [`gemm_inner_cols`] product, vectorised
    /// along C's columns in chunks of NV vectors: C(r, j..j + LANES) gathers A(r, p) broadcast
    /// times B's column p (contiguous along j). Each element is the same chain over the listed
    /// inner indices in their order as in a tile, and the same write-back, so the same bits.
    /// The register budget: T broadcasts, T x NV accumulators and one B vector (16 on AVX2).
    #[inline(always)]
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    unsafe fn inner_tail<S: Simd, I: Inner, const T: usize, const NV: usize>(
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

    /// [`gemm_inner_cols`]' blocks: of inner indices, of C's columns (a multiple of every NR
    /// used: 6, 8, 12, 16), and the most row panels (64 rows of AVX2's 16).
    const INNER_BLOCK: usize = 64;
    const C_BLOCK: usize = 48;
    const PANELS: usize = 4;

    /// The inner indices of a [`gemm_inner_cols`] product: a list (a communication class's
    /// columns), or all of `lo..hi` (a plain product's inner dimension, [`gemm`]).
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
    pub(super) struct Span(usize, usize);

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
    type Parked<S> = MaybeUninit<[<S as Simd>::V; 4]>;

    /// One tile of [`gemm_inner_cols`]: rows `LANES V` (masked) x `NR` columns of C (B's rows
    /// `b..b + NR`), accumulated over the listed inner indices, resumed from and parked in
    /// `keep` (NR entries) between blocks.
    #[inline(always)]
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    unsafe fn tile_inner<S: Simd, I: Inner, const V: usize, const NR: usize, const FULL: bool>(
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
                store_tile::<S, V, NR>(
                    &acc,
                    |j| c.wrapping_add(j * ldc),
                    |v| masks[v],
                    alpha,
                    beta,
                );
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
    unsafe fn inner_tiles<S: Simd, I: Inner, const V: usize, const NR: usize, const FULL: bool>(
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
                tile_inner::<S, I, V, 1, FULL>(
                    part, a, lda, &masks, bj, ldb, kp, cj, ldc, alpha, beta,
                );
                j += 1;
            }
        }
    }

    /// `try_gemm_inner_cols` for m <= 64 (one AVX-512 row panel, up to four AVX2 ones).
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
}

/// The `#[target_feature]` entry points of one build: the generic code of [`blocked`]
/// monomorphised for one instruction set and compiled with its features.
macro_rules! build {
    ($name:ident, $isa:ident, $features:literal) => {
        #[cfg(target_arch = "x86_64")]
        mod $name {
            use super::blocked;
            use super::simd::$isa as S;

            #[target_feature(enable = $features)]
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
                unsafe { blocked::gemm::<S>(m, k, n, alpha, a, lda, b, rsb, csb, beta, c, ldc) }
            }

            #[target_feature(enable = $features)]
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
                unsafe { blocked::gemm_cols::<S>(m, k, cols, alpha, a, lda, b, ldb, beta, c, ldc) }
            }

            #[target_feature(enable = $features)]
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
                    blocked::gemm_inner_cols::<S, &[u32]>(
                        m, n, cols, alpha, a, lda, b, ldb, beta, c, ldc,
                    )
                }
            }
        }
    };
}

build!(avx512, Avx512, "avx512f");
build!(avx2, Avx2, "avx2,fma");

#[cfg(test)]
mod tests {
    use super::*;

    /// Floats with full mantissas in [-1, 1) (a fixed LCG), so that every product rounds.
    fn data(len: usize, seed: u64) -> Vec<f32> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..len)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 23) as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// The arithmetic both builds promise for one element of C: one fused multiply-add chain
    /// over the inner terms in order from +0, then `alpha * acc`, then `+ beta * old` fused
    /// (skipped for beta = 0).
    fn chain(terms: impl Iterator<Item = (f32, f32)>, alpha: f32, beta: f32, old: f32) -> f32 {
        let acc = terms.fold(0f32, |s, (x, y)| x.mul_add(y, s));
        let r = acc * alpha;
        if beta != 0.0 { old.mul_add(beta, r) } else { r }
    }

    /// The tail rows' dot product (`tail_dots`): 16 partial chains along k, the last block
    /// zero-padded, reduced as `_mm512_reduce_add_ps` does; then `alpha dot + beta old` unfused.
    fn dot16(x: &[f32], y: &[f32], alpha: f32, beta: f32, old: f32) -> f32 {
        let mut s = [0f32; 16];
        for q in 0..x.len().div_ceil(16) {
            for (l, s) in s.iter_mut().enumerate() {
                let p = 16 * q + l;
                let (a, b) = if p < x.len() {
                    (x[p], y[p])
                } else {
                    (0.0, 0.0)
                };
                *s = a.mul_add(b, *s);
            }
        }
        let h: [f32; 8] = std::array::from_fn(|i| s[i] + s[i + 8]);
        let t: [f32; 4] = std::array::from_fn(|i| h[i] + h[i + 4]);
        let dot = alpha * ((t[0] + t[2]) + (t[1] + t[3]));
        if beta != 0.0 { dot + beta * old } else { dot }
    }

    fn builds() -> &'static [Kernel] {
        if available().is_empty() {
            eprintln!("neither AVX-512 nor AVX2 here: the kernel is not used, nothing to compare");
        }
        available()
    }

    /// `got` is the scalar model's `want` to the bit, and close to the product in f64:
    /// `alpha sum x y + beta old` over `terms`.
    fn check(
        got: f32,
        want: f32,
        terms: impl Iterator<Item = (f32, f32)>,
        (alpha, beta, old): (f32, f32, f32),
        what: &str,
    ) {
        assert_eq!(
            got.to_bits(),
            want.to_bits(),
            "{what}: {got} against the model's {want}"
        );
        let exact: f64 = terms.map(|(x, y)| x as f64 * y as f64).sum();
        let w = alpha as f64 * exact + beta as f64 * old as f64;
        assert!(
            (got as f64 - w).abs() <= 1e-4 * (1.0 + w.abs()),
            "{what}: {got} is not a product, want {w}"
        );
    }

    /// Every tile width and row-panel height of both builds, with remainders, both B
    /// orientations, and beta = 0 over garbage (NaN) as the backward passes use it: each
    /// element bit for bit the scalar chain, or the 16-lane dot product for 1-4 rows over
    /// contiguous B columns (hence the same on AVX-512 and AVX2), and close to the product in
    /// f64.
    #[test]
    fn both_builds_give_the_scalar_chain_bit_for_bit() {
        for &isa in builds() {
            for &(m, k, n) in &[
                (1, 1, 1),
                (2, 50, 37),
                (4, 16, 9),
                (50, 300, 1),
                (50, 40, 2),
                (64, 9, 1),
                (17, 200, 2),
                (1, 15, 5),
                (3, 513, 4),
                (5, 50, 7),
                (17, 3, 13),
                (50, 50, 61),
                (64, 7, 6),
                (65, 9, 5),
                (200, 50, 29),
                (33, 100, 100),
                (50, 600, 7),
                (50, 700, 50),
                (40, 129, 3),
                (8, 5, 25),
                (24, 11, 14),
            ] {
                for trans_b in [false, true] {
                    let (a, b) = (data(m * k, 1), data(k * n, 2));
                    let (rsb, csb) = if trans_b { (n, 1) } else { (1, k) };
                    for (alpha, beta) in [(1.0f32, 0.0f32), (0.5, 1.0), (2.0, -0.5)] {
                        let old = data(m * n, 3);
                        let mut c = if beta == 0.0 {
                            vec![f32::NAN; m * n]
                        } else {
                            old.clone()
                        };
                        assert!(gemm_with(
                            isa, m, k, n, alpha, &a, m, &b, rsb, csb, beta, &mut c, m
                        ));
                        for j in 0..n {
                            for i in 0..m {
                                let terms = (0..k).map(|p| (a[i + p * m], b[p * rsb + j * csb]));
                                // 1-4 rows over contiguous columns of B: dot products.
                                let dots = m <= 4 && !trans_b && (16..=512).contains(&k);
                                let want = if dots {
                                    let row: Vec<f32> = (0..k).map(|p| a[i + p * m]).collect();
                                    dot16(&row, &b[j * k..(j + 1) * k], alpha, beta, old[i + j * m])
                                } else {
                                    chain(terms.clone(), alpha, beta, old[i + j * m])
                                };
                                let what = format!(
                                    "{isa:?} ({m},{k},{n}) trans_b {trans_b} alpha {alpha} beta {beta} c[{i},{j}]"
                                );
                                let abo = (alpha, beta, old[i + j * m]);
                                check(c[i + j * m], want, terms, abo, &what);
                            }
                        }
                    }
                }
            }
        }
    }

    /// The indexed-column product touches exactly the listed columns of C, each as the scalar
    /// model says (the chain, or for tail rows the 16-lane dot product), for every panel height
    /// and tile width of both builds.
    #[test]
    fn gemm_cols_gives_the_scalar_model_on_listed_columns_only() {
        for &isa in builds() {
            for &(m, k, n) in &[
                (1, 1, 3),
                (50, 200, 40),
                // Tail rows as dot products: 2, 4 and 1 rows past 16 or 48, k with and
                // without a remainder of 16, one under 8.
                (52, 200, 11),
                (17, 64, 9),
                (50, 71, 5),
                (33, 67, 4),
                (200, 50, 37),
                (33, 7, 29),
                (70, 3, 19),
                (8, 9, 13),
            ] {
                let (a, b) = (data(m * k, 4), data(k * n, 5));
                // Every third column, in a scrambled order, plus the last one.
                let mut cols: Vec<u32> = (0..n as u32).filter(|j| j % 3 == 1).rev().collect();
                if !cols.contains(&(n as u32 - 1)) {
                    cols.push(n as u32 - 1);
                }
                let tail = m % 16;
                let dots = m > 16 && tail <= 4 && (64..=512).contains(&k);
                for (alpha, beta) in [(1.0f32, 0.0f32), (0.5, 1.0)] {
                    let old = data(m * n, 6);
                    let mut c = old.clone();
                    assert!(gemm_cols_with(
                        isa, m, k, &cols, alpha, &a, m, &b, k, beta, &mut c, m
                    ));
                    for j in 0..n {
                        for i in 0..m {
                            let x = i + j * m;
                            let what = format!("{isa:?} ({m},{k},{n}) beta {beta} c[{i},{j}]");
                            if !cols.contains(&(j as u32)) {
                                assert_eq!(c[x].to_bits(), old[x].to_bits(), "{what} touched");
                                continue;
                            }
                            let terms = (0..k).map(|p| (a[i + p * m], b[p + j * k]));
                            let want = if dots && i >= m - tail {
                                let row: Vec<f32> = (0..k).map(|p| a[i + p * m]).collect();
                                dot16(&row, &b[j * k..(j + 1) * k], alpha, beta, old[x])
                            } else {
                                chain(terms.clone(), alpha, beta, old[x])
                            };
                            check(c[x], want, terms, (alpha, beta, old[x]), &what);
                        }
                    }
                }
            }
        }
    }

    /// The product over listed inner indices: each element the chain over the listed columns
    /// in their order (blocking over columns and row panels reorders no sum), on both builds.
    #[test]
    fn gemm_inner_cols_gives_the_chain_over_the_listed_columns() {
        for &isa in builds() {
            for &(m, n, big) in &[
                (50, 200, 61),
                (1, 1, 3),
                (17, 13, 40),
                (64, 7, 9),
                (33, 50, 20),
                // Several blocks of listed columns and of C's columns (the blocked sweep).
                (50, 200, 300),
                (20, 100, 130),
                (50, 9, 0),
            ] {
                let (a, b) = (data(m * big, 7), data(n * big, 8));
                let cols: Vec<u32> = (0..big as u32).filter(|p| p % 3 != 1).rev().collect();
                for (alpha, beta) in [(1.0f32, 0.0f32), (0.5, 1.0)] {
                    let old = data(m * n, 9);
                    let mut c = if beta == 0.0 {
                        vec![f32::NAN; m * n]
                    } else {
                        old.clone()
                    };
                    assert!(gemm_inner_cols_with(
                        isa, m, n, &cols, alpha, &a, m, &b, n, beta, &mut c, m
                    ));
                    for j in 0..n {
                        for i in 0..m {
                            let terms = cols
                                .iter()
                                .map(|&p| (a[i + p as usize * m], b[j + p as usize * n]));
                            let got = c[i + j * m];
                            let what = format!("{isa:?} ({m},{n}) beta {beta} c[{i},{j}]");
                            let want = chain(terms.clone(), alpha, beta, old[i + j * m]);
                            check(got, want, terms, (alpha, beta, old[i + j * m]), &what);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn map_and_zip3_match_scalar_loops() {
        let x: Vec<f32> = (0..1000).map(|i| (i as f32 - 500.0) * 0.013).collect();
        let mut out = vec![0.0; x.len()];
        map(&mut out, &x, crate::nn::tensor::fast_tanh);
        for (o, &v) in out.iter().zip(&x) {
            assert_eq!(o.to_bits(), crate::nn::tensor::fast_tanh(v).to_bits());
        }
        let mut acc = vec![1.0f32; x.len()];
        zip3(&mut acc, &x, &out, |o, g, y| o + g * (1.0 - y * y));
        for i in 0..x.len() {
            assert_eq!(acc[i], 1.0 + x[i] * (1.0 - out[i] * out[i]));
        }
    }
}
