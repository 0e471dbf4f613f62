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

/// The arithmetic the kernel promises for one element of C: one fused multiply-add chain
/// over the inner terms in order from +0, then `alpha * acc`, then `+ beta * old` fused
/// (skipped for beta = 0).
fn chain(terms: impl Iterator<Item = (f32, f32)>, alpha: f32, beta: f32, old: f32) -> f32 {
    let acc = terms.fold(0f32, |s, (x, y)| x.mul_add(y, s));
    let r = acc * alpha;
    if beta != 0.0 { old.mul_add(beta, r) } else { r }
}

/// The tail rows' dot product (`tail_dots`): 16 partial chains along k, the last block
/// zero-padded, reduced as a 16-lane tree (halves, quarters, pairs); then `alpha dot + beta old`
/// unfused.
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

/// The builds to test: every one this CPU has. On x86-64 that must include AVX2 + FMA (the
/// build the project runs), so a machine without them fails here instead of passing with
/// nothing tested, unless `COMMNET_KERNEL_ALLOW_SCALAR=1` says it is known to lack them (then
/// only the matrixmultiply fallback, tested below, is in use).
fn builds() -> &'static [Kernel] {
    let allow_scalar = std::env::var("COMMNET_KERNEL_ALLOW_SCALAR").is_ok_and(|v| v == "1");
    if cfg!(target_arch = "x86_64") && !allow_scalar {
        assert!(
            available().contains(&Kernel::Avx2),
            "this x86-64 CPU lacks AVX2 + FMA, so the kernel would go untested: set \
             COMMNET_KERNEL_ALLOW_SCALAR=1 to accept testing the fallback only"
        );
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

/// Every tile width and row-panel height, with remainders, both B orientations, and beta = 0
/// over garbage (NaN) as the backward passes use it: each element bit for bit the scalar
/// chain, or the 16-lane dot product for 1-4 rows over contiguous B columns, and close to the
/// product in
/// f64.
#[test]
fn the_kernel_gives_the_scalar_chain_bit_for_bit() {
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
/// and tile width.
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
/// in their order (blocking over columns and row panels reorders no sum).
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

/// The fallback every product takes where the kernel does not (and every product on a CPU
/// without AVX2): `sgemm`, matrixmultiply behind bounds checks, against a naive product in f64,
/// for column-major, row-major and transposed strides, beta = 0 over NaN and beta != 0.
#[test]
fn the_matrixmultiply_fallback_gives_the_naive_product() {
    for &(m, k, n) in &[
        (1, 1, 1),
        (3, 0, 4),
        (50, 50, 61),
        (2, 200, 7),
        (17, 3, 130),
    ] {
        let (a, b) = (data(m * k, 11), data(k * n, 12));
        // (rsa, csa): A column-major, or row-major (A^T stored column-major).
        for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
            let (rsa, csa) = if ta { (k, 1) } else { (1, m) };
            let (rsb, csb) = if tb { (n, 1) } else { (1, k) };
            for (alpha, beta) in [(1.0f32, 0.0f32), (0.5, -2.0)] {
                let old = data(m * n, 13);
                let mut c = if beta == 0.0 {
                    vec![f32::NAN; m * n]
                } else {
                    old.clone()
                };
                sgemm(
                    (m, k, n),
                    alpha,
                    (&a, rsa, csa),
                    (&b, rsb, csb),
                    beta,
                    (&mut c, 1, m),
                );
                for j in 0..n {
                    for i in 0..m {
                        let exact: f64 = (0..k)
                            .map(|p| a[i * rsa + p * csa] as f64 * b[p * rsb + j * csb] as f64)
                            .sum();
                        let o = if beta == 0.0 {
                            0.0
                        } else {
                            old[i + j * m] as f64
                        };
                        let want = alpha as f64 * exact + beta as f64 * o;
                        let got = c[i + j * m] as f64;
                        assert!(
                            (got - want).abs() <= 1e-4 * (1.0 + want.abs()),
                            "({m},{k},{n}) ta {ta} tb {tb} beta {beta} c[{i},{j}]: {got}, want {want}"
                        );
                    }
                }
            }
        }
    }
}

/// `sgemm` refuses a C whose strides would reach past its slice, rather than writing there.
#[test]
#[should_panic(expected = "sgemm: C too short")]
fn the_fallback_checks_its_bounds() {
    let (a, b) = (data(6, 1), data(6, 2));
    let mut c = vec![0.0; 8];
    sgemm((3, 2, 3), 1.0, (&a, 1, 3), (&b, 1, 2), 0.0, (&mut c, 1, 3));
}
