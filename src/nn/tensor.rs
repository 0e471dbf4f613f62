//! Matrix storage and the three kernels every op is built from: a safe `sgemm` wrapper, the
//! rational `tanh`, and buffer reshaping without allocation.
//!
//! Layout convention used by the whole crate: **one column per agent**, one row per feature, as
//! in the paper's column vectors `h_j` (Eq. 1-2). A batch of N agents with d features is a d x N
//! `DMatrix<f32>` (column-major), so each agent's vector is contiguous: the embedding bag, the
//! communication mean and the per-agent softmax all read and write contiguous columns.
//! A linear layer is `Y = W X + b`, with `W` of shape out x in.

use nalgebra::DMatrix;

/// The matrix type of the crate: f32, column-major, features x agents.
pub type Mat = DMatrix<f32>;

/// Give `m` the shape `rows x cols`, reusing its allocation. The contents are unspecified
/// (zero where the buffer grew) unless `zero` is set. Reshaping within capacity never allocates,
/// which is what keeps the training loop allocation-free after its first step.
pub fn reshape(m: &mut Mat, rows: usize, cols: usize, zero: bool) {
    if m.nrows() == rows && m.ncols() == cols {
        if zero {
            m.as_mut_slice().fill(0.0);
        }
        return;
    }
    let mut v: Vec<f32> = std::mem::take(m).data.into();
    if zero {
        v.clear();
    }
    v.resize(rows * cols, 0.0);
    *m = Mat::from_vec(rows, cols, v);
}

/// `dst = src^T` (reshaped to fit), in 8 x 8 blocks over contiguous slices: the tape's per-pass
/// transposes of the weights (`W^T` for `gemm_tn`, a class's `(W - w C)^T`) read a 100 x 100
/// matrix once instead of element by element through checked indexing.
pub fn transpose_into(dst: &mut Mat, src: &Mat) {
    let (r, q) = src.shape();
    reshape(dst, q, r, false);
    let (s, d) = (src.as_slice(), dst.as_mut_slice());
    const B: usize = 8;
    for j0 in (0..q).step_by(B) {
        let j1 = (j0 + B).min(q);
        for i0 in (0..r).step_by(B) {
            let i1 = (i0 + B).min(r);
            for j in j0..j1 {
                let col = &s[j * r + i0..j * r + i1];
                for (i, &v) in (i0..i1).zip(col) {
                    d[i * q + j] = v;
                }
            }
        }
    }
}

/// `c = alpha * op(a) * op(b) + beta * c`, where `op(x)` is `x` or its transpose.
///
/// Calls `matrixmultiply::sgemm` directly with strides (`kernel::sgemm`, its bounds-checked
/// wrapper) where the blocked kernel does not apply. nalgebra's `tr_mul` does not use the fast
/// GEMM (several times slower, decisions §7.2) and a transposed strided view passed to
/// nalgebra's `gemm` is unsound for dimensions <= 5 (nalgebra#1616), so every product in the
/// crate goes through here. With `beta == 0` the previous contents of `c` are never read, so
/// `c` may hold garbage: backward passes use that to write a gradient's first contribution
/// without zeroing the buffer first.
pub fn gemm(c: &mut Mat, alpha: f32, a: &Mat, ta: bool, b: &Mat, tb: bool, beta: f32) {
    let (m, k) = if ta {
        (a.ncols(), a.nrows())
    } else {
        (a.nrows(), a.ncols())
    };
    let (k2, n) = if tb {
        (b.ncols(), b.nrows())
    } else {
        (b.nrows(), b.ncols())
    };
    assert_eq!(k, k2, "gemm: inner dimensions differ");
    assert_eq!((c.nrows(), c.ncols()), (m, n), "gemm: output shape");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if beta == 0.0 {
            c.fill(0.0);
        } else {
            *c *= beta;
        }
        return;
    }
    if gemm_fast(c, alpha, a, ta, b, tb, beta, (m, k, n)) {
        return;
    }
    // Column-major: element (i, j) sits at i + j * nrows, so row stride 1, column stride nrows.
    let (rsa, csa) = if ta { (a.nrows(), 1) } else { (1, a.nrows()) };
    let (rsb, csb) = if tb { (b.nrows(), 1) } else { (1, b.nrows()) };
    let (rsc, csc) = (1, c.nrows());
    let (av, bv) = (a.as_slice(), b.as_slice());
    // matrixmultiply runs 2x faster on these skinny shapes when the long dimension is m (50 x
    // 2880 products), so solve the transposed problem C^T = B^T A^T when n > m: the same
    // memory, the strides swapped.
    if n > m {
        let cv = (c.as_mut_slice(), csc, rsc);
        super::kernel::sgemm((n, k, m), alpha, (bv, csb, rsb), (av, csa, rsa), beta, cv);
    } else {
        let cv = (c.as_mut_slice(), rsc, csc);
        super::kernel::sgemm((m, k, n), alpha, (av, rsa, csa), (bv, rsb, csb), beta, cv);
    }
}

/// `c[:, j] = alpha * a * b[:, j] + beta * c[:, j]` for the columns j in `cols` only (distinct),
/// the other columns of `c` untouched: `a` is m x k, `b` k x N, `c` m x N. The blocked kernel
/// reads and writes the listed columns in place (`kernel::try_gemm_cols`); elsewhere they are
/// gathered, multiplied by [`gemm`] and scattered back.
pub fn gemm_cols(c: &mut Mat, alpha: f32, a: &Mat, b: &Mat, cols: &[u32], beta: f32) {
    let (m, k) = a.shape();
    assert_eq!(b.nrows(), k, "gemm_cols: inner dimensions differ");
    assert_eq!(c.shape(), (m, b.ncols()), "gemm_cols: output shape");
    assert!(
        cols.iter().all(|&j| (j as usize) < b.ncols()),
        "gemm_cols: column out of range"
    );
    if cols.is_empty() || m == 0 {
        return;
    }
    let (av, bv) = (a.as_slice(), b.as_slice());
    if super::kernel::try_gemm_cols(m, k, cols, alpha, av, m, bv, k, beta, c.as_mut_slice(), m) {
        return;
    }
    thread_local! {
        static BUF: std::cell::RefCell<(Mat, Mat)> =
            std::cell::RefCell::new((Mat::zeros(0, 0), Mat::zeros(0, 0)));
    }
    BUF.with_borrow_mut(|(bg, cg)| {
        reshape(bg, k, cols.len(), false);
        reshape(cg, m, cols.len(), false);
        for (i, &j) in cols.iter().enumerate() {
            let j = j as usize;
            bg.as_mut_slice()[i * k..(i + 1) * k].copy_from_slice(&bv[j * k..(j + 1) * k]);
            cg.as_mut_slice()[i * m..(i + 1) * m]
                .copy_from_slice(&c.as_slice()[j * m..(j + 1) * m]);
        }
        gemm(cg, alpha, a, false, bg, false, beta);
        for (i, &j) in cols.iter().enumerate() {
            let j = j as usize;
            c.as_mut_slice()[j * m..(j + 1) * m]
                .copy_from_slice(&cg.as_slice()[i * m..(i + 1) * m]);
        }
    });
}

/// `c = alpha * a[:, cols] b[:, cols]^T + beta * c`: `a` is m x N, `b` n x N, `c` m x n, and the
/// inner dimension runs over the listed columns only. The blocked kernel reads them in place
/// (`kernel::try_gemm_inner_cols`, m <= 64); elsewhere they are gathered and [`gemm`] applies.
pub fn gemm_inner_cols(c: &mut Mat, alpha: f32, a: &Mat, b: &Mat, cols: &[u32], beta: f32) {
    let (m, n) = (a.nrows(), b.nrows());
    assert_eq!(
        a.ncols(),
        b.ncols(),
        "gemm_inner_cols: column counts differ"
    );
    assert_eq!(c.shape(), (m, n), "gemm_inner_cols: output shape");
    assert!(
        cols.iter().all(|&j| (j as usize) < a.ncols()),
        "gemm_inner_cols: column out of range"
    );
    let (av, bv) = (a.as_slice(), b.as_slice());
    if super::kernel::try_gemm_inner_cols(
        m,
        n,
        cols,
        alpha,
        av,
        m,
        bv,
        n,
        beta,
        c.as_mut_slice(),
        m,
    ) {
        return;
    }
    thread_local! {
        static BUF: std::cell::RefCell<(Mat, Mat)> =
            std::cell::RefCell::new((Mat::zeros(0, 0), Mat::zeros(0, 0)));
    }
    BUF.with_borrow_mut(|(ag, bg)| {
        reshape(ag, m, cols.len(), false);
        reshape(bg, n, cols.len(), false);
        for (i, &j) in cols.iter().enumerate() {
            let j = j as usize;
            ag.as_mut_slice()[i * m..(i + 1) * m].copy_from_slice(&av[j * m..(j + 1) * m]);
            bg.as_mut_slice()[i * n..(i + 1) * n].copy_from_slice(&bv[j * n..(j + 1) * n]);
        }
        gemm(c, alpha, ag, false, bg, true, beta);
    });
}

/// The register-blocked kernel of `kernel.rs` where it applies: it wants A's columns
/// contiguous, so a transposed A (the small weight matrix of an input gradient, W^T G) is
/// transposed into a per-thread buffer first (2,500 floats for a 50 x 50 layer).
#[allow(clippy::too_many_arguments)]
fn gemm_fast(
    c: &mut Mat,
    alpha: f32,
    a: &Mat,
    ta: bool,
    b: &Mat,
    tb: bool,
    beta: f32,
    (m, k, n): (usize, usize, usize),
) -> bool {
    use super::kernel::{suits, try_gemm};
    if !suits(m, k) {
        return false;
    }
    if m <= SMALL_ROWS && !ta && tb && n > m && small_rows_gradient(c, alpha, a, b, beta, (m, k, n))
    {
        return true;
    }
    // B's element (p, j): b[p + j nrows] as given, b[j + p nrows] transposed.
    let (rsb, csb) = if tb { (b.nrows(), 1) } else { (1, b.nrows()) };
    let ldc = c.nrows();
    let (bs, cs) = (b.as_slice(), c.as_mut_slice());
    let mut run = |av: &[f32]| try_gemm(m, k, n, alpha, av, m, bs, rsb, csb, beta, cs, ldc);
    if !ta {
        return run(a.as_slice());
    }
    if !kernel_transposes(m, k) {
        return false; // a large A: transposing it would cost what packing does
    }
    thread_local! {
        static AT: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    AT.with_borrow_mut(|at| {
        // a is k x m; at = a^T is m x k, column p holding row p of a.
        at.clear();
        at.resize(m * k, 0.0);
        let av = a.as_slice();
        for i in 0..m {
            for p in 0..k {
                at[i + p * m] = av[p + i * k];
            }
        }
        run(at)
    })
}

/// Whether `gemm` forms `a^T b` (`a` k x m) by transposing `a` into a buffer and running the
/// kernel on it: then [`gemm_tn`] can be handed that transpose, made once.
pub(crate) fn kernel_transposes(m: usize, k: usize) -> bool {
    super::kernel::suits(m, k) && m * k <= 1 << 16
}

/// `c = alpha a^T b + beta c`, with `at` holding `a^T` (m x k): what `gemm(c, alpha, a, true, b,
/// false, beta)` gives, bit for bit, but where that call would transpose `a` anew each time,
/// this one reads the caller's copy. Why: a linear layer's input gradient `W^T g` runs once per
/// step and pass, and transposing the 50 x 50 W each time was 1.6 % of a CommNet-MLP update;
/// the tape transposes each parameter once per forward pass instead.
pub fn gemm_tn(c: &mut Mat, alpha: f32, a: &Mat, at: &Mat, b: &Mat, beta: f32) {
    let (m, k) = (a.ncols(), a.nrows());
    assert_eq!(at.shape(), (m, k), "gemm_tn: at is not a's transpose");
    if kernel_transposes(m, k) {
        gemm(c, alpha, at, false, b, false, beta)
    } else {
        gemm(c, alpha, a, true, b, false, beta)
    }
}

/// Outputs with at most this many rows (an action head's 1-3) take [`small_rows_gradient`].
const SMALL_ROWS: usize = 4;

/// `c = alpha g x^T + beta c` with a 1-4 row output (a head's weight gradient, inner dimension
/// N), where the kernel's tiles would fill 1-4 of 16 lanes: solved as the transposed problem
/// `C^T = x g^T`, whose rows (x's 50) fill them, then transposed back. (A head's forward `W x`
/// stays on the kernel: per-column dot products were slower, tried.) Returns false when the
/// kernel does not take the transposed shape.
fn small_rows_gradient(
    c: &mut Mat,
    alpha: f32,
    a: &Mat,
    b: &Mat,
    beta: f32,
    (m, k, n): (usize, usize, usize),
) -> bool {
    use super::kernel::{suits, try_gemm};
    thread_local! {
        static TMP: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    // b is n x k; its column p (n floats) is the transposed problem's A column.
    if !suits(n, k) {
        return false;
    }
    TMP.with_borrow_mut(|t| {
        t.clear();
        t.resize(n * m, 0.0);
        let (av, bv) = (a.as_slice(), b.as_slice());
        if !try_gemm(n, k, m, 1.0, bv, n, av, m, 1, 0.0, t, n) {
            return false;
        }
        let cs = c.as_mut_slice();
        for j in 0..n {
            for i in 0..m {
                let v = alpha * t[j + i * n];
                let o = &mut cs[i + j * m];
                *o = if beta == 0.0 { v } else { v + beta * *o };
            }
        }
        true
    })
}

pub use super::kernel::flush_denormals;

/// tanh as a clamped 13/6 rational function (the coefficients of Eigen's fast tanh).
///
/// Max abs error about 3e-7 on [-10, 10], and 7x faster than libm's `tanhf` (decisions
/// §7.3), which would otherwise take 40% of a training step. Written with plain `a * b + c`:
/// `f32::mul_add` is a software call on the default target.
#[inline(always)]
pub fn fast_tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    let x = x.clamp(-CLAMP, CLAMP);
    if x.abs() < 4e-4 {
        return x;
    }
    const A1: f32 = 4.893_524_6e-3;
    const A3: f32 = 6.372_619_3e-4;
    const A5: f32 = 1.485_722_4e-5;
    const A7: f32 = 5.122_297e-8;
    const A9: f32 = -8.604_672e-11;
    const A11: f32 = 2.000_188e-13;
    const A13: f32 = -2.760_768_5e-16;
    const B0: f32 = 4.893_525e-3;
    const B2: f32 = 2.268_434_7e-3;
    const B4: f32 = 1.185_347_1e-4;
    const B6: f32 = 1.198_258_4e-6;
    let x2 = x * x;
    let mut p = x2 * A13 + A11;
    p = p * x2 + A9;
    p = p * x2 + A7;
    p = p * x2 + A5;
    p = p * x2 + A3;
    p = p * x2 + A1;
    p *= x;
    let mut q = x2 * B6 + B4;
    q = q * x2 + B2;
    q = q * x2 + B0;
    p / q
}

/// The logistic sigmoid through the same rational tanh: sigma(x) = (1 + tanh(x / 2)) / 2.
#[inline(always)]
pub fn fast_sigmoid(x: f32) -> f32 {
    0.5 * fast_tanh(0.5 * x) + 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_tanh_matches_libm() {
        let mut worst = 0.0f32;
        let mut x = -12.0f32;
        while x < 12.0 {
            worst = worst.max((fast_tanh(x) - x.tanh()).abs());
            x += 1e-3;
        }
        assert!(worst < 1e-6, "worst abs error {worst}");
        assert!((fast_sigmoid(0.3) - 1.0 / (1.0 + (-0.3f32).exp())).abs() < 1e-6);
    }

    fn naive(a: &Mat, ta: bool, b: &Mat, tb: bool) -> Mat {
        let a = if ta { a.transpose() } else { a.clone() };
        let b = if tb { b.transpose() } else { b.clone() };
        &a * &b
    }

    #[test]
    fn gemm_all_transposes_including_tiny_dims() {
        // Small dimensions (<= 5) are exactly where nalgebra's strided gemm is unsound.
        for &(m, k, n) in &[(2, 3, 4), (1, 7, 1), (5, 5, 5), (13, 2, 9), (50, 50, 31)] {
            for ta in [false, true] {
                for tb in [false, true] {
                    let a = if ta {
                        Mat::from_fn(k, m, |i, j| (i * 7 + j * 3) as f32 * 0.01 - 0.2)
                    } else {
                        Mat::from_fn(m, k, |i, j| (i * 7 + j * 3) as f32 * 0.01 - 0.2)
                    };
                    let b = if tb {
                        Mat::from_fn(n, k, |i, j| (i + 2 * j) as f32 * 0.02 - 0.1)
                    } else {
                        Mat::from_fn(k, n, |i, j| (i + 2 * j) as f32 * 0.02 - 0.1)
                    };
                    let want = naive(&a, ta, &b, tb);
                    let mut c = Mat::from_element(m, n, f32::NAN);
                    gemm(&mut c, 1.0, &a, ta, &b, tb, 0.0);
                    assert!(
                        (&c - &want).abs().max() < 1e-5,
                        "beta=0 m{m} k{k} n{n} ta{ta} tb{tb}"
                    );
                    gemm(&mut c, 2.0, &a, ta, &b, tb, 1.0);
                    assert!((&c - &want * 3.0).abs().max() < 1e-4);
                }
            }
        }
    }

    /// `gemm_tn` with a ready transpose gives `gemm`'s `a^T b` bit for bit, on the kernel's
    /// shapes (a hop's 50 x 50, the LSTM's 200 x 50, a head's 2 x 50) and past them (a large
    /// A that `gemm` hands to matrixmultiply), for beta 0 and 1.
    #[test]
    fn gemm_tn_equals_gemm_with_a_transposed() {
        for &(k, m, n) in &[(50, 50, 37), (200, 50, 61), (2, 50, 40), (300, 300, 9)] {
            let a = Mat::from_fn(k, m, |i, j| ((i * 7 + j * 3) % 13) as f32 * 0.07 - 0.4);
            let b = Mat::from_fn(k, n, |i, j| ((i + 5 * j) % 11) as f32 * 0.05 - 0.25);
            let at = a.transpose();
            for beta in [0.0, 1.0] {
                let c0 = Mat::from_fn(m, n, |i, j| (i as f32 - j as f32) * 0.01);
                let (mut want, mut got) = (c0.clone(), c0.clone());
                gemm(&mut want, 1.0, &a, true, &b, false, beta);
                gemm_tn(&mut got, 1.0, &a, &at, &b, beta);
                let same = want
                    .iter()
                    .zip(got.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits());
                assert!(same, "k{k} m{m} n{n} beta {beta}");
                let exact = naive(&a, true, &b, false) + &c0 * beta;
                assert!((&got - exact).amax() < 1e-3, "k{k} m{m} n{n} beta {beta}");
            }
        }
    }

    /// Outputs of 1-4 rows (the heads): `W x` on the kernel, and `g x^T`, which takes
    /// `small_rows_gradient` on the blocked kernel (as its transpose), with k below, at and
    /// above 16 lanes and a long inner dimension, alpha and beta as the tape uses them.
    #[test]
    fn gemm_small_row_outputs_match_a_naive_product() {
        for &(m, k, n) in &[
            (1, 50, 100),
            (2, 50, 37),
            (3, 17, 40),
            (4, 5, 9),
            (2, 1440, 50),
        ] {
            for tb in [false, true] {
                let a = Mat::from_fn(m, k, |i, j| ((i * 7 + j * 3) % 11) as f32 * 0.1 - 0.5);
                let b = if tb {
                    Mat::from_fn(n, k, |i, j| ((i + 2 * j) % 13) as f32 * 0.05 - 0.3)
                } else {
                    Mat::from_fn(k, n, |i, j| ((i + 2 * j) % 13) as f32 * 0.05 - 0.3)
                };
                let want = naive(&a, false, &b, tb);
                let tol = 1e-5 * (1.0 + want.abs().max());
                let mut c = Mat::from_element(m, n, f32::NAN);
                gemm(&mut c, 1.0, &a, false, &b, tb, 0.0);
                assert!((&c - &want).abs().max() < tol, "m{m} k{k} n{n} tb{tb}");
                gemm(&mut c, 2.0, &a, false, &b, tb, 1.0);
                assert!(
                    (&c - &want * 3.0).abs().max() < 3.0 * tol,
                    "beta = 1: m{m} k{k} n{n} tb{tb}"
                );
            }
        }
    }

    #[test]
    fn gemm_long_inner_dimension_both_ways_round() {
        // Long inner dimensions with more than 64 rows (the weight gradients of the LSTM's 200
        // gate rows), which go to matrixmultiply, with and without the swap to C^T = B^T A^T.
        for &(m, k, n) in &[(200, 600, 50), (65, 513, 64), (70, 1000, 3), (65, 600, 200)] {
            for ta in [false, true] {
                for tb in [false, true] {
                    let f = |i: usize, j: usize| ((i * 7 + j * 3) % 11) as f32 * 0.05 - 0.25;
                    let a = if ta {
                        Mat::from_fn(k, m, f)
                    } else {
                        Mat::from_fn(m, k, f)
                    };
                    let g = |i: usize, j: usize| ((i + 2 * j) % 13) as f32 * 0.04 - 0.2;
                    let b = if tb {
                        Mat::from_fn(n, k, g)
                    } else {
                        Mat::from_fn(k, n, g)
                    };
                    let want = naive(&a, ta, &b, tb);
                    let scale = want.abs().max().max(1.0);
                    let mut c = Mat::from_element(m, n, f32::NAN);
                    gemm(&mut c, 1.0, &a, ta, &b, tb, 0.0);
                    let err = (&c - &want).abs().max() / scale;
                    assert!(err < 1e-5, "beta=0 m{m} k{k} n{n} ta{ta} tb{tb}: {err}");
                    gemm(&mut c, 2.0, &a, ta, &b, tb, 0.5);
                    let err = (&c - &want * 2.5).abs().max() / scale;
                    assert!(err < 1e-5, "beta=0.5 m{m} k{k} n{n} ta{ta} tb{tb}: {err}");
                }
            }
        }
    }

    #[test]
    fn denormals_flush_to_zero() {
        flush_denormals();
        let tiny = std::hint::black_box(f32::MIN_POSITIVE);
        let x = std::hint::black_box(tiny) * std::hint::black_box(0.5f32);
        #[cfg(target_arch = "x86_64")]
        assert_eq!(x, 0.0, "a denormal result is flushed");
        let _ = x;
    }

    #[test]
    fn reshape_reuses_allocation() {
        let mut m = Mat::zeros(10, 10);
        let p = m.as_ptr();
        reshape(&mut m, 5, 4, true);
        assert_eq!(m.shape(), (5, 4));
        assert_eq!(m.as_ptr(), p);
        assert!(m.iter().all(|&v| v == 0.0));
        reshape(&mut m, 10, 10, false);
        assert_eq!(m.as_ptr(), p);
    }
}
