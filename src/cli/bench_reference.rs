//! The hand-fused nalgebra step against which the tape was chosen (decisions §7.1),
//! re-implemented here so that `commnet bench` measures the autodiff's ratio to it on the same
//! machine at the same moment (a VM's matmul rate can vary by 2x between runs, so a ratio to a
//! figure timed elsewhere, such as its 4.25 ms, says little).
//!
//! Exactly that network and layout: N = B J rows (agents as rows, so each feature column is
//! contiguous over agents), `h0 = tanh(x E + b_e)`, K = 2 times
//! `h = tanh(h H_k + mean_others(h) C_k + b_k)`, a 2-action head and a value head with the loss
//! REINFORCE-style `sum adv logsoftmax(logits)[a] + sum w (v - ret)^2` (the original scales both by
//! 1/N; here `adv` and `w` carry the scale, as in the tape version). Forward and backward are
//! written by hand on preallocated buffers, every product a direct `matrixmultiply::sgemm` (as
//! the original; through its bounds-checked wrapper `kernel::sgemm`), tanh the rational one. Its
//! gradients are checked against the tape's in
//! `tests::reference_gradients_match_the_tape`.

use commnet::nn::Mat;
use commnet::nn::kernel::sgemm;
use commnet::nn::tensor::fast_tanh;

/// `c = a^(T?) b^(T?) (+ c)` on column-major matrices through matrixmultiply.
pub(super) fn mm(c: &mut Mat, a: &Mat, ta: bool, b: &Mat, tb: bool, acc: bool) {
    let (m, k) = if ta {
        (a.ncols(), a.nrows())
    } else {
        a.shape()
    };
    let (k2, n) = if tb {
        (b.ncols(), b.nrows())
    } else {
        b.shape()
    };
    assert!(k == k2 && c.shape() == (m, n), "reference mm shapes");
    let (rsa, csa) = if ta { (a.nrows(), 1) } else { (1, a.nrows()) };
    let (rsb, csb) = if tb { (b.nrows(), 1) } else { (1, b.nrows()) };
    let beta = if acc { 1.0 } else { 0.0 };
    let (av, bv) = (a.as_slice(), b.as_slice());
    sgemm(
        (m, k, n),
        1.0,
        (av, rsa, csa),
        (bv, rsb, csb),
        beta,
        (c.as_mut_slice(), 1, m),
    );
}

/// Parameters in the original's orientation (input x output) and their gradients.
pub struct Reference {
    pub j: usize,
    pub x: Mat,
    pub actions: Vec<u32>,
    pub adv: Vec<f32>,
    pub ret: Vec<f32>,
    pub wb: Vec<f32>,
    /// e, be, h0, c0, b0, h1, c1, b1, wa, ba, wv, bv (biases as 1 x out rows).
    pub p: Vec<Mat>,
    pub g: Vec<Mat>,
    hs: Vec<Mat>,
    cs: Vec<Mat>,
    pre: Mat,
    dh: Mat,
    dpre: Mat,
    tmp: Mat,
    logits: Mat,
    dlogits: Mat,
    v: Mat,
    dv: Mat,
}

const K: usize = 2;

impl Reference {
    /// `p` in the tape's orientation (out x in, biases out x 1) is transposed into this one.
    pub fn new(
        x: Mat,
        j: usize,
        tape_params: &[Mat],
        actions: Vec<u32>,
        adv: Vec<f32>,
        ret: Vec<f32>,
        wb: Vec<f32>,
    ) -> Reference {
        let n = x.nrows();
        let d = tape_params[0].nrows();
        let p: Vec<Mat> = tape_params.iter().map(|m| m.transpose()).collect();
        let g = p.iter().map(|m| Mat::zeros(m.nrows(), m.ncols())).collect();
        Reference {
            j,
            x,
            actions,
            adv,
            ret,
            wb,
            p,
            g,
            hs: (0..=K).map(|_| Mat::zeros(n, d)).collect(),
            cs: (0..K).map(|_| Mat::zeros(n, d)).collect(),
            pre: Mat::zeros(n, d),
            dh: Mat::zeros(n, d),
            dpre: Mat::zeros(n, d),
            tmp: Mat::zeros(n, d),
            logits: Mat::zeros(n, 2),
            dlogits: Mat::zeros(n, 2),
            v: Mat::zeros(n, 1),
            dv: Mat::zeros(n, 1),
        }
    }

    /// The mean over the other J - 1 agents of each episode, per feature column (agents are
    /// consecutive rows, J per episode). Symmetric, so it is its own adjoint.
    fn mean_others(j: usize, src: &Mat, dst: &mut Mat, acc: bool) {
        let w = 1.0 / (j as f32 - 1.0);
        for (s, o) in src
            .as_slice()
            .chunks_exact(src.nrows())
            .zip(dst.as_mut_slice().chunks_exact_mut(src.nrows()))
        {
            for (se, oe) in s.chunks_exact(j).zip(o.chunks_exact_mut(j)) {
                let sum: f32 = se.iter().sum();
                for (oo, &ss) in oe.iter_mut().zip(se) {
                    let v = (sum - ss) * w;
                    if acc { *oo += v } else { *oo = v }
                }
            }
        }
    }

    fn add_row_bias_tanh(pre: &mut Mat, b: &Mat, out: &mut Mat) {
        let n = pre.nrows();
        for (c, (pc, oc)) in pre
            .as_slice()
            .chunks_exact(n)
            .zip(out.as_mut_slice().chunks_exact_mut(n))
            .enumerate()
        {
            let bb = b[(0, c)];
            for (o, &v) in oc.iter_mut().zip(pc) {
                *o = fast_tanh(v + bb);
            }
        }
    }

    fn col_sums(m: &Mat, out: &mut Mat) {
        for (c, col) in m.as_slice().chunks_exact(m.nrows().max(1)).enumerate() {
            out[(0, c)] = col.iter().sum();
        }
    }

    /// One forward and backward pass; the loss is returned and the gradients left in `g`.
    pub fn step(&mut self) -> f32 {
        let p = &self.p;
        // Forward.
        mm(&mut self.pre, &self.x, false, &p[0], false, false);
        Self::add_row_bias_tanh(&mut self.pre, &p[1], &mut self.hs[0]);
        for k in 0..K {
            Self::mean_others(self.j, &self.hs[k], &mut self.cs[k], false);
            mm(
                &mut self.pre,
                &self.hs[k],
                false,
                &p[2 + 3 * k],
                false,
                false,
            );
            mm(
                &mut self.pre,
                &self.cs[k],
                false,
                &p[3 + 3 * k],
                false,
                true,
            );
            Self::add_row_bias_tanh(&mut self.pre, &p[4 + 3 * k], &mut self.hs[k + 1]);
        }
        let h = &self.hs[K];
        mm(&mut self.logits, h, false, &p[8], false, false);
        mm(&mut self.v, h, false, &p[10], false, false);
        let mut loss = 0.0f32;
        let rows = self.x.nrows();
        for r in 0..rows {
            let (l0, l1) = (
                self.logits[(r, 0)] + p[9][(0, 0)],
                self.logits[(r, 1)] + p[9][(0, 1)],
            );
            let mx = l0.max(l1);
            let lse = mx + ((l0 - mx).exp() + (l1 - mx).exp()).ln();
            let a = self.actions[r] as usize;
            let lp = if a == 0 { l0 } else { l1 } - lse;
            loss += lp * self.adv[r];
            for c in 0..2 {
                let pr = ((if c == 0 { l0 } else { l1 }) - lse).exp();
                let onehot = if c == a { 1.0 } else { 0.0 };
                self.dlogits[(r, c)] = self.adv[r] * (onehot - pr);
            }
            let e = self.v[(r, 0)] + p[11][(0, 0)] - self.ret[r];
            loss += self.wb[r] * e * e;
            self.dv[(r, 0)] = 2.0 * self.wb[r] * e;
        }
        // Backward.
        let g = &mut self.g;
        mm(&mut g[8], h, true, &self.dlogits, false, false);
        Self::col_sums(&self.dlogits, &mut g[9]);
        mm(&mut g[10], h, true, &self.dv, false, false);
        Self::col_sums(&self.dv, &mut g[11]);
        mm(&mut self.dh, &self.dlogits, false, &p[8], true, false);
        mm(&mut self.dh, &self.dv, false, &p[10], true, true);
        for k in (0..K).rev() {
            for ((o, &gg), &y) in self
                .dpre
                .as_mut_slice()
                .iter_mut()
                .zip(self.dh.as_slice())
                .zip(self.hs[k + 1].as_slice())
            {
                *o = gg * (1.0 - y * y);
            }
            mm(
                &mut g[2 + 3 * k],
                &self.hs[k],
                true,
                &self.dpre,
                false,
                false,
            );
            mm(
                &mut g[3 + 3 * k],
                &self.cs[k],
                true,
                &self.dpre,
                false,
                false,
            );
            Self::col_sums(&self.dpre, &mut g[4 + 3 * k]);
            mm(&mut self.dh, &self.dpre, false, &p[2 + 3 * k], true, false);
            mm(&mut self.tmp, &self.dpre, false, &p[3 + 3 * k], true, false);
            Self::mean_others(self.j, &self.tmp, &mut self.dh, true);
        }
        for ((o, &gg), &y) in self
            .dpre
            .as_mut_slice()
            .iter_mut()
            .zip(self.dh.as_slice())
            .zip(self.hs[0].as_slice())
        {
            *o = gg * (1.0 - y * y);
        }
        mm(&mut g[0], &self.x, true, &self.dpre, false, false);
        Self::col_sums(&self.dpre, &mut g[1]);
        loss
    }
}
