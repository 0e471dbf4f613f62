//! A register-blocked AVX-512 matrix product for the crate's skinny shapes, dispatched at run
//! time, with matrixmultiply as the fallback everywhere else.
//!
//! Why: every product of a CommNet step has a short side (the 50 or 200 features of a layer, the
//! 1 or 2 rows of a head) and a long side (the 2,880 agents of a batch). matrixmultiply packs
//! both operands into panels before its micro-kernel runs; on these shapes that packing is 16% of
//! a step and its kernel reaches about 50 GFLOP/s on this machine (measured with `commnet bench`).
//! Here the short operand `A` is read in place (its columns are contiguous: a weight matrix, or a
//! layer's gradient), each element of the long operand `B` is broadcast once from wherever its
//! strides put it, and a tile of up to 64 rows x 6..16 columns of `C` stays in registers for the
//! whole inner dimension. `commnet bench` times it against matrixmultiply in alternation on six
//! of the crate's shapes: 1.2-1.6x matrixmultiply's rate on a hop, the encoder and both gradient
//! shapes (for example 103 against 87 GFLOP/s forward and 91 against 63 for the weight gradient
//! in one run; this VM's absolute rates drift by up to 2x), about equal on the LSTM's 200-row
//! gate product.
//!
//! The kernel is chosen once per process: AVX-512F present and `COMMNET_SGEMM` not set to
//! `matrixmultiply` (the benchmark's comparison switch). Results differ from matrixmultiply's
//! only in float summation order.
#![allow(unsafe_code)]

use std::sync::OnceLock;

/// Which product kernel this process uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// The register-blocked AVX-512 kernel of this file.
    Avx512,
    /// `matrixmultiply::sgemm` (its own run-time SIMD dispatch).
    MatrixMultiply,
}

/// The kernel in use, detected once: AVX-512F and not overridden by `COMMNET_SGEMM=matrixmultiply`.
pub fn kernel() -> Kernel {
    static KERNEL: OnceLock<Kernel> = OnceLock::new();
    *KERNEL.get_or_init(|| {
        let forced = std::env::var("COMMNET_SGEMM").is_ok_and(|v| v == "matrixmultiply");
        if !forced && avx512_available() {
            Kernel::Avx512
        } else {
            Kernel::MatrixMultiply
        }
    })
}

fn avx512_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether [`try_gemm`] takes an m-row product with inner dimension k: the AVX-512 kernel is in
/// use, and not a long inner dimension with more than 64 rows (there matrixmultiply's cache
/// blocking wins, 50 against 45 GFLOP/s at 200 x 2,880 x 50).
pub fn suits(m: usize, k: usize) -> bool {
    kernel() == Kernel::Avx512 && !(k > 512 && m > 64)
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
    if m == 0 || n == 0 || k == 0 {
        return false;
    }
    // Every index the kernel forms lies inside the three slices (masked lanes are never read
    // or written, so rows m..64 of a tile need no room).
    assert!(lda >= m && ldc >= m, "try_gemm: leading dimensions");
    assert!(a.len() >= (k - 1) * lda + m, "try_gemm: A too short");
    assert!(
        b.len() > (k - 1) * rsb + (n - 1) * csb,
        "try_gemm: B too short"
    );
    assert!(c.len() >= (n - 1) * ldc + m, "try_gemm: C too short");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX-512F was detected at run time (`kernel()`), and the bounds were checked above.
    unsafe {
        avx512::gemm(
            m,
            k,
            n,
            alpha,
            a.as_ptr(),
            lda,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            beta,
            c.as_mut_ptr(),
            ldc,
        );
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
    if !suits(m, k) || m == 0 || k == 0 {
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
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX-512F was detected at run time (`kernel()`), and the bounds were checked above
    // for the largest column index, hence for all of them.
    unsafe {
        avx512::gemm_cols(
            m,
            k,
            cols,
            alpha,
            a.as_ptr(),
            lda,
            b.as_ptr(),
            ldb,
            beta,
            c.as_mut_ptr(),
            ldc,
        );
    }
    true
}

/// `c = alpha * sum_{p in cols} A[:, p] B[:, p]^T + beta * c`, a product whose *inner*
/// dimension runs over the listed columns only: A's column p is the m floats at `a[p * lda..]`,
/// B's the n floats at `b[p * ldb..]`, `c` is m x n column-major (`ldc`). The weight gradient
/// of one communication class of `Graph::hear_linear` (h^T and g over that class's columns).
/// Returns false, touching nothing, unless [`suits`] the m rows (a short side: the inner
/// dimension is long by design).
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
    if kernel() != Kernel::Avx512 || m == 0 || n == 0 || m > 64 {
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
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX-512F was detected at run time (`kernel()`), and the bounds were checked above
    // for the largest column index.
    unsafe {
        avx512::gemm_inner_cols(
            m,
            n,
            cols,
            alpha,
            a.as_ptr(),
            lda,
            b.as_ptr(),
            ldb,
            beta,
            c.as_mut_ptr(),
            ldc,
        );
    }
    true
}

wide_fn! {
    /// Apply `f` elementwise, `out[i] = f(x[i])`, 16 lanes wide on AVX-512, so the rational tanh
    /// of `tensor::fast_tanh` no longer runs at SSE's 4 (it was 9% of a step).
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

/// Define a function compiled twice, for baseline x86-64 and for AVX-512, the latter chosen at
/// run time (same operations in the same order, so the same results; the gain is 16-lane
/// vectorisation of plain loops). The body is written once; its AVX-512 copy is a nested
/// `#[target_feature]` function, called only after `kernel()` has detected the feature.
macro_rules! wide_fn {
    ($(#[$m:meta])* $vis:vis fn $name:ident ( $($arg:ident : $ty:ty),* $(,)? ) $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                #[allow(clippy::too_many_arguments, unsafe_code)]
                unsafe fn wide($($arg: $ty),*) $body
                if $crate::nn::kernel::kernel() == $crate::nn::kernel::Kernel::Avx512 {
                    // SAFETY: AVX-512F was detected at run time (`kernel()`).
                    #[allow(unsafe_code)]
                    unsafe { wide($($arg),*) };
                    return;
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

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    /// A finished tile's write-back, shared by the three tile shapes: column j of C (at
    /// `col(j)`, unmasked lanes) becomes `alpha acc[.][j] + beta C` (C not read when beta = 0).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)]
    unsafe fn store_tile<const V: usize, const NR: usize>(
        acc: &[[__m512; NR]; V],
        col: impl Fn(usize) -> *mut f32,
        masks: &[__mmask16; 4],
        alpha: f32,
        beta: f32,
    ) {
        // SAFETY: the callers guarantee the unmasked lanes of every col(j) + 16 v are in bounds.
        unsafe {
            let al = _mm512_set1_ps(alpha);
            let be = _mm512_set1_ps(beta);
            for j in 0..NR {
                let cp = col(j);
                for v in 0..V {
                    let mut r = _mm512_mul_ps(acc[v][j], al);
                    if beta != 0.0 {
                        let old = _mm512_maskz_loadu_ps(masks[v], cp.wrapping_add(16 * v));
                        r = _mm512_fmadd_ps(old, be, r);
                    }
                    _mm512_mask_storeu_ps(cp.wrapping_add(16 * v), masks[v], r);
                }
            }
        }
    }

    /// One tile: rows `16 V` (masked) x `NR` columns of C, accumulated over the whole of k.
    #[inline(always)]
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    unsafe fn tile<const V: usize, const NR: usize>(
        k: usize,
        a: *const f32,
        lda: usize,
        masks: &[__mmask16; 4],
        b: *const f32,
        rsb: isize,
        csb: isize,
        c: *mut f32,
        ldc: usize,
        alpha: f32,
        beta: f32,
    ) {
        // SAFETY (whole function): the caller guarantees that for p < k, v < V and j < NR the
        // unmasked lanes of a + p lda + 16 v, the elements b + p rsb + j csb and the unmasked
        // lanes of c + j ldc + 16 v are in bounds; masked lanes are never accessed.
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); NR]; V];
            let mut ap = a;
            let mut bp = b;
            for _ in 0..k {
                let mut av = [_mm512_setzero_ps(); V];
                for v in 0..V {
                    av[v] = _mm512_maskz_loadu_ps(masks[v], ap.wrapping_add(16 * v));
                }
                for j in 0..NR {
                    let bb = _mm512_set1_ps(*bp.wrapping_offset(j as isize * csb));
                    for v in 0..V {
                        acc[v][j] = _mm512_fmadd_ps(av[v], bb, acc[v][j]);
                    }
                }
                ap = ap.wrapping_add(lda);
                bp = bp.wrapping_offset(rsb);
            }
            store_tile(&acc, |j| c.wrapping_add(j * ldc), masks, alpha, beta);
        }
    }

    /// The lane masks of a panel's `rows` (up to 16 V) rows, one per vector.
    #[inline(always)]
    fn row_masks<const V: usize>(rows: usize) -> [__mmask16; 4] {
        let mut masks: [__mmask16; 4] = [0; 4];
        for (v, mask) in masks.iter_mut().enumerate().take(V) {
            let r = rows.saturating_sub(16 * v).min(16);
            *mask = if r == 16 {
                0xffff
            } else {
                ((1u32 << r) - 1) as u16
            };
        }
        masks
    }

    /// A panel of up to 64 rows: tiles of NR columns, then single columns for the remainder.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn panel<const V: usize, const NR: usize>(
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
        let masks = row_masks::<V>(rows);
        let mut j = 0;
        // SAFETY: the column ranges j..j + NR (or j) are below n, as the caller's bounds require.
        unsafe {
            while j + NR <= n {
                tile::<V, NR>(
                    k,
                    a,
                    lda,
                    &masks,
                    b.wrapping_offset(j as isize * csb),
                    rsb,
                    csb,
                    c.wrapping_add(j * ldc),
                    ldc,
                    alpha,
                    beta,
                );
                j += NR;
            }
            while j < n {
                tile::<V, 1>(
                    k,
                    a,
                    lda,
                    &masks,
                    b.wrapping_offset(j as isize * csb),
                    rsb,
                    csb,
                    c.wrapping_add(j * ldc),
                    ldc,
                    alpha,
                    beta,
                );
                j += 1;
            }
        }
    }

    /// Row panels of 64 (4 vectors x 6 columns of accumulators, 24 of the 32 registers); a last,
    /// shorter panel uses narrower tiles with more columns.
    #[target_feature(enable = "avx512f")]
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
        let mut i = 0;
        while i < m {
            let rows = (m - i).min(64);
            let (ap, cp) = (a.wrapping_add(i), c.wrapping_add(i));
            // SAFETY: rows i..i + rows are below m; the caller checked the bounds for m x n.
            unsafe {
                match rows.div_ceil(16) {
                    4 => panel::<4, 6>(rows, k, n, ap, lda, b, rsb, csb, cp, ldc, alpha, beta),
                    3 => panel::<3, 8>(rows, k, n, ap, lda, b, rsb, csb, cp, ldc, alpha, beta),
                    2 => panel::<2, 12>(rows, k, n, ap, lda, b, rsb, csb, cp, ldc, alpha, beta),
                    _ => panel::<1, 16>(rows, k, n, ap, lda, b, rsb, csb, cp, ldc, alpha, beta),
                }
            }
            i += 64;
        }
    }

    /// [`tile`] with each column's B and C located by pointer (`try_gemm_cols`): B's columns
    /// are contiguous (row stride 1).
    #[inline(always)]
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    unsafe fn tile_cols<const V: usize, const NR: usize>(
        k: usize,
        a: *const f32,
        lda: usize,
        masks: &[__mmask16; 4],
        b: &[*const f32; NR],
        c: &[*mut f32; NR],
        alpha: f32,
        beta: f32,
    ) {
        // SAFETY (whole function): as for `tile`, with column j of B at b[j] (k floats) and of
        // C at c[j] (the unmasked lanes of 16 V rows).
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); NR]; V];
            let mut ap = a;
            for p in 0..k {
                let mut av = [_mm512_setzero_ps(); V];
                for v in 0..V {
                    av[v] = _mm512_maskz_loadu_ps(masks[v], ap.wrapping_add(16 * v));
                }
                for j in 0..NR {
                    let bb = _mm512_set1_ps(*b[j].wrapping_add(p));
                    for v in 0..V {
                        acc[v][j] = _mm512_fmadd_ps(av[v], bb, acc[v][j]);
                    }
                }
                ap = ap.wrapping_add(lda);
            }
            store_tile(&acc, |j| c[j], masks, alpha, beta);
        }
    }

    /// [`panel`] over the listed columns.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn panel_cols<const V: usize, const NR: usize>(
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
        let masks = row_masks::<V>(rows);
        let mut chunks = cols.chunks_exact(NR);
        // SAFETY: every listed column is in bounds (checked by `try_gemm_cols`).
        unsafe {
            for ch in &mut chunks {
                let bs: [*const f32; NR] =
                    std::array::from_fn(|j| b.wrapping_add(ch[j] as usize * ldb));
                let cs: [*mut f32; NR] =
                    std::array::from_fn(|j| c.wrapping_add(ch[j] as usize * ldc));
                tile_cols::<V, NR>(k, a, lda, &masks, &bs, &cs, alpha, beta);
            }
            for &j in chunks.remainder() {
                let bs = [b.wrapping_add(j as usize * ldb)];
                let cs = [c.wrapping_add(j as usize * ldc)];
                tile_cols::<V, 1>(k, a, lda, &masks, &bs, &cs, alpha, beta);
            }
        }
    }

    /// One tile of [`gemm_inner_cols`]: rows `16 V` (masked) x `NR` columns of C (B's rows
    /// `b..b + NR`), accumulated over the listed inner indices.
    #[inline(always)]
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    unsafe fn tile_inner<const V: usize, const NR: usize>(
        cols: &[u32],
        a: *const f32,
        lda: usize,
        masks: &[__mmask16; 4],
        b: *const f32,
        ldb: usize,
        (keep, resume, done): (&mut [[__m512; V]], bool, bool),
        c: *mut f32,
        ldc: usize,
        alpha: f32,
        beta: f32,
    ) {
        // SAFETY (whole function): for each listed p, the unmasked lanes of a + p lda + 16 v
        // and the elements b + p ldb + j (j < NR) are in bounds, as are C's unmasked lanes;
        // `keep` holds NR entries.
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); NR]; V];
            if resume {
                for j in 0..NR {
                    for v in 0..V {
                        acc[v][j] = keep[j][v];
                    }
                }
            }
            for &p in cols {
                let ap = a.wrapping_add(p as usize * lda);
                let bp = b.wrapping_add(p as usize * ldb);
                let mut av = [_mm512_setzero_ps(); V];
                for v in 0..V {
                    av[v] = _mm512_maskz_loadu_ps(masks[v], ap.wrapping_add(16 * v));
                }
                for j in 0..NR {
                    let bb = _mm512_set1_ps(*bp.wrapping_add(j));
                    for v in 0..V {
                        acc[v][j] = _mm512_fmadd_ps(av[v], bb, acc[v][j]);
                    }
                }
            }
            if done {
                store_tile(&acc, |j| c.wrapping_add(j * ldc), masks, alpha, beta);
            } else {
                for j in 0..NR {
                    for v in 0..V {
                        keep[j][v] = acc[v][j];
                    }
                }
            }
        }
    }

    /// `try_gemm_inner_cols` for m <= 64: one row panel, tiles of 6 columns of C (4 vectors)
    /// or wider for fewer rows, then single columns.
    #[target_feature(enable = "avx512f")]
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
        // SAFETY: the caller checked the bounds for m x n and every listed index.
        unsafe {
            match m.div_ceil(16) {
                4 => panel_inner::<4, 6>(m, n, cols, a, lda, b, ldb, c, ldc, alpha, beta),
                3 => panel_inner::<3, 8>(m, n, cols, a, lda, b, ldb, c, ldc, alpha, beta),
                2 => panel_inner::<2, 12>(m, n, cols, a, lda, b, ldb, c, ldc, alpha, beta),
                _ => panel_inner::<1, 16>(m, n, cols, a, lda, b, ldb, c, ldc, alpha, beta),
            }
        }
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn panel_inner<const V: usize, const NR: usize>(
        rows: usize,
        n: usize,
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
        let masks = row_masks::<V>(rows);
        // The listed columns come in blocks of INNER_BLOCK, each taken through every tile of a
        // block of C's columns before the next: a block of B (the gradient, cold from the
        // backward passes) then comes from memory once, not once per tile, which made this
        // product run at half its warm rate. Each accumulator is parked between blocks in
        // `keep` and resumed, so every sum runs in the same order as one sweep (same bits).
        // C_BLOCK is a multiple of every NR used (6, 8, 12, 16).
        const INNER_BLOCK: usize = 64;
        const C_BLOCK: usize = 48;
        let blocks = cols.len().div_ceil(INNER_BLOCK).max(1);
        let mut j0 = 0;
        // SAFETY: the column ranges j..j + NR (or j) are below n.
        unsafe {
            let mut keep = [[_mm512_setzero_ps(); V]; C_BLOCK];
            while j0 < n {
                let j1 = (j0 + C_BLOCK).min(n);
                for blk in 0..blocks {
                    let lo = (blk * INNER_BLOCK).min(cols.len());
                    let part = &cols[lo..(lo + INNER_BLOCK).min(cols.len())];
                    let (resume, done) = (blk > 0, blk + 1 == blocks);
                    let mut j = j0;
                    while j + NR <= j1 {
                        let (bj, cj) = (b.wrapping_add(j), c.wrapping_add(j * ldc));
                        let kp = (&mut keep[j - j0..j - j0 + NR], resume, done);
                        tile_inner::<V, NR>(
                            part, a, lda, &masks, bj, ldb, kp, cj, ldc, alpha, beta,
                        );
                        j += NR;
                    }
                    while j < j1 {
                        let (bj, cj) = (b.wrapping_add(j), c.wrapping_add(j * ldc));
                        let kp = (&mut keep[j - j0..j - j0 + 1], resume, done);
                        tile_inner::<V, 1>(part, a, lda, &masks, bj, ldb, kp, cj, ldc, alpha, beta);
                        j += 1;
                    }
                }
                j0 = j1;
            }
        }
    }

    /// [`gemm`] over the listed columns of B and C (`try_gemm_cols`).
    #[target_feature(enable = "avx512f")]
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
        // A few rows past a multiple of 16 over a long inner dimension (the LSTM's backward
        // product, 50 = 48 + 2 rows over k = 200) would fill a fourth vector 2/16 full: those
        // rows are formed as dot products along k instead, a fifth of the multiply-adds.
        let tail = m % 16;
        let dots = m > 16 && tail <= TAIL_ROWS && (64..=TAIL_K).contains(&k);
        let main = if dots { m - tail } else { m };
        let mut i = 0;
        while i < main {
            let rows = (main - i).min(64);
            let (ap, cp) = (a.wrapping_add(i), c.wrapping_add(i));
            // SAFETY: rows i..i + rows are below m; the caller checked the bounds.
            unsafe {
                match rows.div_ceil(16) {
                    4 => panel_cols::<4, 6>(rows, k, cols, ap, lda, b, ldb, cp, ldc, alpha, beta),
                    3 => panel_cols::<3, 8>(rows, k, cols, ap, lda, b, ldb, cp, ldc, alpha, beta),
                    2 => panel_cols::<2, 12>(rows, k, cols, ap, lda, b, ldb, cp, ldc, alpha, beta),
                    _ => panel_cols::<1, 16>(rows, k, cols, ap, lda, b, ldb, cp, ldc, alpha, beta),
                }
            }
            i += 64;
        }
        if dots {
            // SAFETY: rows main..m are below m and the listed columns are in bounds (checked
            // by the caller); the gathered rows fit the buffer (k <= TAIL_K).
            unsafe { tail_dots(main, tail, k, cols, a, lda, b, ldb, c, ldc, alpha, beta) }
        }
    }

    const TAIL_ROWS: usize = 4;
    const TAIL_K: usize = 512;

    /// Rows `r0..r0 + tail` of C over the listed columns, each a dot product of A's row
    /// (gathered once, contiguous) with B's column, 16 lanes along k.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn tail_dots(
        r0: usize,
        tail: usize,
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
        let mut rows = [[0f32; TAIL_K]; TAIL_ROWS];
        // SAFETY (whole function): A's rows r0..r0 + tail over k columns, B's listed columns
        // (k floats each) and C's rows r0..r0 + tail of the listed columns are in bounds.
        unsafe {
            for (r, row) in rows.iter_mut().enumerate().take(tail) {
                for (p, x) in row.iter_mut().enumerate().take(k) {
                    *x = *a.wrapping_add(r0 + r + p * lda);
                }
            }
            let full = k / 16;
            let rest: __mmask16 = ((1u32 << (k % 16)) - 1) as __mmask16;
            for &j in cols {
                let bp = b.wrapping_add(j as usize * ldb);
                let cp = c.wrapping_add(r0 + j as usize * ldc);
                for (r, row) in rows.iter().enumerate().take(tail) {
                    let mut acc = _mm512_setzero_ps();
                    for q in 0..full {
                        let x = _mm512_loadu_ps(row.as_ptr().add(16 * q));
                        let y = _mm512_loadu_ps(bp.wrapping_add(16 * q));
                        acc = _mm512_fmadd_ps(x, y, acc);
                    }
                    if rest != 0 {
                        let x = _mm512_maskz_loadu_ps(rest, row.as_ptr().add(16 * full));
                        let y = _mm512_maskz_loadu_ps(rest, bp.wrapping_add(16 * full));
                        acc = _mm512_fmadd_ps(x, y, acc);
                    }
                    let dot = alpha * _mm512_reduce_add_ps(acc);
                    let out = cp.wrapping_add(r);
                    *out = if beta != 0.0 { dot + beta * *out } else { dot };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(
        m: usize,
        k: usize,
        n: usize,
        a: &[f32],
        b: &[f32],
        rsb: usize,
        csb: usize,
    ) -> Vec<f64> {
        let mut c = vec![0f64; m * n];
        for j in 0..n {
            for p in 0..k {
                let bb = b[p * rsb + j * csb] as f64;
                for i in 0..m {
                    c[i + j * m] += a[i + p * m] as f64 * bb;
                }
            }
        }
        c
    }

    /// Every tile width and row-panel height, with remainders, both B orientations, and
    /// beta = 0 over garbage (NaN) as the backward passes use it.
    #[test]
    fn avx512_kernel_matches_a_naive_product() {
        if kernel() != Kernel::Avx512 {
            eprintln!("no AVX-512 here: the kernel is not used, nothing to compare");
            return;
        }
        for &(m, k, n) in &[
            (1, 1, 1),
            (2, 50, 37),
            (17, 3, 13),
            (50, 50, 61),
            (64, 7, 6),
            (65, 9, 5),
            (200, 50, 29),
            (33, 100, 100),
            (50, 600, 7),
        ] {
            for trans_b in [false, true] {
                let a: Vec<f32> = (0..m * k)
                    .map(|i| ((i * 7 % 13) as f32 - 6.0) * 0.1)
                    .collect();
                let b: Vec<f32> = (0..k * n)
                    .map(|i| ((i * 5 % 11) as f32 - 5.0) * 0.2)
                    .collect();
                let (rsb, csb) = if trans_b { (n, 1) } else { (1, k) };
                let want = naive(m, k, n, &a, &b, rsb, csb);
                for (alpha, beta) in [(1.0f32, 0.0f32), (0.5, 1.0), (2.0, -0.5)] {
                    let old: Vec<f32> = (0..m * n).map(|i| (i % 3) as f32).collect();
                    let mut c = if beta == 0.0 {
                        vec![f32::NAN; m * n]
                    } else {
                        old.clone()
                    };
                    assert!(try_gemm(
                        m, k, n, alpha, &a, m, &b, rsb, csb, beta, &mut c, m
                    ));
                    for i in 0..m * n {
                        let w = alpha as f64 * want[i] + beta as f64 * old[i] as f64;
                        assert!(
                            (c[i] as f64 - w).abs() <= 1e-4 * (1.0 + w.abs()),
                            "({m},{k},{n}) trans_b {trans_b} alpha {alpha} beta {beta}: c[{i}] = {} want {w}",
                            c[i]
                        );
                    }
                }
            }
        }
    }

    /// The indexed-column product touches exactly the listed columns of C, each as the plain
    /// product would, for every panel height and tile width (remainders included).
    #[test]
    fn gemm_cols_matches_a_naive_product_on_listed_columns_only() {
        if kernel() != Kernel::Avx512 {
            eprintln!("no AVX-512 here: the kernel is not used, nothing to compare");
            return;
        }
        for &(m, k, n) in &[
            (1, 1, 3),
            (50, 200, 40),
            // Tail rows as dot products: 2, 4 and 1 rows past 16 or 48, k with and without a
            // remainder of 16.
            (52, 200, 11),
            (17, 64, 9),
            (50, 71, 5),
            (200, 50, 37),
            (33, 7, 29),
            (70, 3, 19),
        ] {
            let a: Vec<f32> = (0..m * k)
                .map(|i| ((i * 7 % 13) as f32 - 6.0) * 0.1)
                .collect();
            let b: Vec<f32> = (0..k * n)
                .map(|i| ((i * 5 % 11) as f32 - 5.0) * 0.2)
                .collect();
            let want = naive(m, k, n, &a, &b, 1, k);
            // Every third column, in a scrambled order, plus the last one.
            let mut cols: Vec<u32> = (0..n as u32).filter(|j| j % 3 == 1).rev().collect();
            if !cols.contains(&(n as u32 - 1)) {
                cols.push(n as u32 - 1);
            }
            for (alpha, beta) in [(1.0f32, 0.0f32), (0.5, 1.0)] {
                let old: Vec<f32> = (0..m * n).map(|i| (i % 3) as f32).collect();
                let mut c = old.clone();
                assert!(try_gemm_cols(
                    m, k, &cols, alpha, &a, m, &b, k, beta, &mut c, m
                ));
                for j in 0..n {
                    for i in 0..m {
                        let x = i + j * m;
                        let w = if cols.contains(&(j as u32)) {
                            alpha as f64 * want[x] + beta as f64 * old[x] as f64
                        } else {
                            old[x] as f64
                        };
                        assert!(
                            (c[x] as f64 - w).abs() <= 1e-4 * (1.0 + w.abs()),
                            "({m},{k},{n}) col {j} row {i}: {} want {w}",
                            c[x]
                        );
                    }
                }
            }
        }
    }

    /// The product over listed inner indices against a naive sum over the same indices.
    #[test]
    fn gemm_inner_cols_matches_a_naive_sum_over_the_listed_columns() {
        if kernel() != Kernel::Avx512 {
            eprintln!("no AVX-512 here: the kernel is not used, nothing to compare");
            return;
        }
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
            let a: Vec<f32> = (0..m * big)
                .map(|i| ((i * 7 % 13) as f32 - 6.0) * 0.1)
                .collect();
            let b: Vec<f32> = (0..n * big)
                .map(|i| ((i * 5 % 11) as f32 - 5.0) * 0.2)
                .collect();
            let cols: Vec<u32> = (0..big as u32).filter(|p| p % 3 != 1).rev().collect();
            for (alpha, beta) in [(1.0f32, 0.0f32), (0.5, 1.0)] {
                let old: Vec<f32> = (0..m * n).map(|i| (i % 3) as f32).collect();
                let mut c = if beta == 0.0 {
                    vec![f32::NAN; m * n]
                } else {
                    old.clone()
                };
                assert!(try_gemm_inner_cols(
                    m, n, &cols, alpha, &a, m, &b, n, beta, &mut c, m
                ));
                for j in 0..n {
                    for i in 0..m {
                        let sum: f64 = cols
                            .iter()
                            .map(|&p| a[i + p as usize * m] as f64 * b[j + p as usize * n] as f64)
                            .sum();
                        let w = alpha as f64 * sum + beta as f64 * old[i + j * m] as f64;
                        let got = c[i + j * m] as f64;
                        assert!(
                            (got - w).abs() <= 1e-4 * (1.0 + w.abs()),
                            "({m},{n}) c[{i},{j}] = {got} want {w}"
                        );
                        // Blocking must not reorder a sum: the same bits as one fused
                        // multiply-add chain over the listed columns, in their order.
                        if alpha == 1.0 && beta == 0.0 {
                            let chain = cols.iter().fold(0f32, |s, &p| {
                                a[i + p as usize * m].mul_add(b[j + p as usize * n], s)
                            });
                            assert_eq!(got as f32, chain, "({m},{n}) c[{i},{j}] not one chain");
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
