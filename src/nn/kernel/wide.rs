//! Elementwise loops compiled for AVX2 as well as baseline x86-64 ([`wide_fn!`]), chosen at run
//! time with the product kernel, bit-identical either way.

wide_fn! {
    /// Apply `f` elementwise, `out[i] = f(x[i])`, 8 lanes wide on AVX2, so that the rational
    /// tanh of `tensor::fast_tanh` does not run at SSE's 4 (a large share of a step).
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

/// Define a function whose body is compiled twice, for baseline x86-64 and for AVX2 + FMA, the
/// wide copy chosen at run time with the product kernel. Same operations in the same order, so
/// the same results: Rust does not contract `a * b + c` into a fused multiply-add on any
/// target, and `f32::mul_add` is one rounding either way; the gain is 8-lane vectorisation of
/// plain loops where baseline x86-64 has SSE2's 4.
///
/// The wide copy is the body itself as a nested `#[target_feature]` function, so that it is
/// optimised with AVX2 from the start (handing the body to a feature-enabled function as a
/// closure instead gave slower code, measured). Its one unsafe call, after `kernel()` has
/// detected the features, is written here, in the kernel module, and expands at the caller.
macro_rules! wide_fn {
    ($(#[$m:meta])* $vis:vis fn $name:ident ( $($arg:ident : $ty:ty),* $(,)? ) $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                fn wide8($($arg: $ty),*) $body
                if $crate::nn::kernel::kernel() == $crate::nn::kernel::Kernel::Avx2 {
                    // SAFETY: `kernel()` is `Avx2` only after AVX2 and FMA were detected on
                    // this CPU (`kernel::available()`), the features `wide8` is compiled for.
                    #[allow(unsafe_code)]
                    unsafe { wide8($($arg),*) };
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
