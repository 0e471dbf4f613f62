//! Optimisers and gradient clipping.

use super::params::Params;
use super::tensor::Mat;

/// An optimiser updates parameters in place from their gradients. Its state is a list of
/// parameter-shaped matrices plus a step counter, so a checkpoint can store and restore it and a
/// resumed run continues bit for bit.
pub trait Optimizer: Send {
    fn step(&mut self, params: &mut Params, grads: &[Mat]);
    /// State tensors, in a fixed order, for checkpoints.
    fn state(&self) -> Vec<&Mat>;
    /// Restore state saved by [`Optimizer::state`]; `false` if the shapes do not fit.
    fn load_state(&mut self, state: Vec<Mat>, steps: u64) -> bool;
    fn steps(&self) -> u64;
    fn learning_rate(&self) -> f32;
    fn set_learning_rate(&mut self, lr: f32);
}

/// RMSProp with Torch's `optim.rmsprop` semantics (original-code §5.4): no momentum, no centring,
/// `m <- a m + (1 - a) g^2` from m = 0, `theta <- theta - lr g / (sqrt(m) + eps)`.
/// Defaults match what the original code actually ran: decay 0.97 and eps 1e-8 (the documented
/// 1e-6 never reached the optimiser because of the `rmsprob_eps` typo, original-code §7.7).
#[derive(Clone, Debug)]
pub struct RmsProp {
    pub lr: f32,
    pub decay: f32,
    pub eps: f32,
    m: Vec<Mat>,
    steps: u64,
}

impl RmsProp {
    pub fn new(params: &Params, lr: f32, decay: f32, eps: f32) -> Self {
        Self {
            lr,
            decay,
            eps,
            m: params.zeros_like(),
            steps: 0,
        }
    }
}

/// Elements per parallel chunk of an elementwise optimiser step: the LSTM's 400k-element
/// embedding table splits into a few dozen, small tensors stay whole.
const STEP_CHUNK: usize = 1 << 14;

impl Optimizer for RmsProp {
    /// Elementwise, so split into chunks over the current rayon pool (the trainer's, when it
    /// calls from inside it): the same operations on every element, so the same bits.
    fn step(&mut self, params: &mut Params, grads: &[Mat]) {
        use rayon::prelude::*;
        let (a, lr, eps) = (self.decay, self.lr, self.eps);
        for ((p, g), m) in params.values_mut().iter_mut().zip(grads).zip(&mut self.m) {
            p.as_mut_slice()
                .par_chunks_mut(STEP_CHUNK)
                .zip(g.as_slice().par_chunks(STEP_CHUNK))
                .zip(m.as_mut_slice().par_chunks_mut(STEP_CHUNK))
                .for_each(|((p, g), m)| {
                    for ((p, &g), m) in p.iter_mut().zip(g).zip(m) {
                        *m = a * *m + (1.0 - a) * g * g;
                        *p -= lr * g / (m.sqrt() + eps);
                    }
                });
        }
        self.steps += 1;
    }

    fn state(&self) -> Vec<&Mat> {
        self.m.iter().collect()
    }

    fn load_state(&mut self, state: Vec<Mat>, steps: u64) -> bool {
        if state.len() != self.m.len()
            || state
                .iter()
                .zip(&self.m)
                .any(|(a, b)| a.shape() != b.shape())
        {
            return false;
        }
        self.m = state;
        self.steps = steps;
        true
    }

    fn steps(&self) -> u64 {
        self.steps
    }

    fn learning_rate(&self) -> f32 {
        self.lr
    }

    fn set_learning_rate(&mut self, lr: f32) {
        self.lr = lr;
    }
}

/// Adam with bias correction (Kingma & Ba); eps is added to sqrt(v_hat), as in the bAbI code
/// (original-code §5.8: beta1 0.9, beta2 0.99, eps 1e-6).
#[derive(Clone, Debug)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    m: Vec<Mat>,
    v: Vec<Mat>,
    steps: u64,
}

impl Adam {
    pub fn new(params: &Params, lr: f32, beta1: f32, beta2: f32, eps: f32) -> Self {
        Self {
            lr,
            beta1,
            beta2,
            eps,
            m: params.zeros_like(),
            v: params.zeros_like(),
            steps: 0,
        }
    }
}

impl Optimizer for Adam {
    fn step(&mut self, params: &mut Params, grads: &[Mat]) {
        self.steps += 1;
        let t = self.steps as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let c1 = 1.0 - b1.powi(t);
        let c2 = 1.0 - b2.powi(t);
        for (((p, g), m), v) in params
            .values_mut()
            .iter_mut()
            .zip(grads)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            let it = p
                .as_mut_slice()
                .iter_mut()
                .zip(g.as_slice())
                .zip(m.as_mut_slice())
                .zip(v.as_mut_slice());
            for (((p, &g), m), v) in it {
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *p -= self.lr * (*m / c1) / ((*v / c2).sqrt() + self.eps);
            }
        }
    }

    fn state(&self) -> Vec<&Mat> {
        self.m.iter().chain(&self.v).collect()
    }

    fn load_state(&mut self, state: Vec<Mat>, steps: u64) -> bool {
        let n = self.m.len();
        if state.len() != 2 * n
            || state
                .iter()
                .zip(self.m.iter().chain(&self.v))
                .any(|(a, b)| a.shape() != b.shape())
        {
            return false;
        }
        let mut it = state.into_iter();
        self.m = it.by_ref().take(n).collect();
        self.v = it.collect();
        self.steps = steps;
        true
    }

    fn steps(&self) -> u64 {
        self.steps
    }

    fn learning_rate(&self) -> f32 {
        self.lr
    }

    fn set_learning_rate(&mut self, lr: f32) {
        self.lr = lr;
    }
}

/// Plain SGD with the lever code's annealing (original-code §5.7): lr_s = lr A / (s - 1 + A) for the s-th
/// step, floored at 1e-5 lr. `anneal = 0` keeps the rate constant.
#[derive(Clone, Debug)]
pub struct Sgd {
    pub lr: f32,
    pub anneal: f32,
    steps: u64,
}

impl Sgd {
    pub fn new(lr: f32, anneal: f32) -> Self {
        Self {
            lr,
            anneal,
            steps: 0,
        }
    }

    /// The rate of the next step.
    pub fn current_rate(&self) -> f32 {
        if self.anneal <= 0.0 {
            return self.lr;
        }
        let a = self.anneal as f64;
        ((self.lr as f64 * a / (self.steps as f64 + a)) as f32).max(1e-5 * self.lr)
    }
}

impl Optimizer for Sgd {
    fn step(&mut self, params: &mut Params, grads: &[Mat]) {
        let lr = self.current_rate();
        for (p, g) in params.values_mut().iter_mut().zip(grads) {
            for (p, &g) in p.as_mut_slice().iter_mut().zip(g.as_slice()) {
                *p -= lr * g;
            }
        }
        self.steps += 1;
    }

    fn state(&self) -> Vec<&Mat> {
        Vec::new()
    }

    fn load_state(&mut self, state: Vec<Mat>, steps: u64) -> bool {
        self.steps = steps;
        state.is_empty()
    }

    fn steps(&self) -> u64 {
        self.steps
    }

    fn learning_rate(&self) -> f32 {
        self.lr
    }

    fn set_learning_rate(&mut self, lr: f32) {
        self.lr = lr;
    }
}

/// The global L2 norm of a gradient set.
pub fn global_norm(grads: &[Mat]) -> f32 {
    grads
        .iter()
        .flat_map(|g| g.iter())
        .map(|&x| (x as f64) * (x as f64))
        .sum::<f64>()
        .sqrt() as f32
}

/// Scale the gradients so their global norm is at most `max_norm` (`--max_grad_norm`,
/// original-code §5.4); returns the norm before clipping. `max_norm <= 0` disables clipping.
pub fn clip_global_norm(grads: &mut [Mat], max_norm: f32) -> f32 {
    let n = global_norm(grads);
    if max_norm > 0.0 && n > max_norm {
        let s = max_norm / n;
        for g in grads {
            *g *= s;
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_param(v: f32) -> Params {
        let mut p = Params::new();
        p.add("w", Mat::from_element(1, 1, v));
        p
    }

    #[test]
    fn rmsprop_matches_torch_formula() {
        let mut p = one_param(1.0);
        let mut o = RmsProp::new(&p, 0.1, 0.97, 1e-8);
        let g = vec![Mat::from_element(1, 1, 2.0)];
        o.step(&mut p, &g);
        // m = 0.03 * 4 = 0.12; theta = 1 - 0.1 * 2 / (sqrt(0.12) + 1e-8)
        let want = 1.0 - 0.1 * 2.0 / (0.12f32.sqrt() + 1e-8);
        assert!((p.get(crate::nn::ParamId(0))[(0, 0)] - want).abs() < 1e-6);
        o.step(&mut p, &g);
        let m2 = 0.97 * 0.12 + 0.03 * 4.0f32;
        let want2 = want - 0.1 * 2.0 / (m2.sqrt() + 1e-8);
        assert!((p.get(crate::nn::ParamId(0))[(0, 0)] - want2).abs() < 1e-6);
    }

    #[test]
    fn adam_first_step_is_lr_times_sign() {
        let mut p = one_param(0.5);
        let mut o = Adam::new(&p, 0.01, 0.9, 0.99, 1e-8);
        o.step(&mut p, &[Mat::from_element(1, 1, -3.0)]);
        // Bias correction makes the first step lr * g / |g|.
        assert!((p.get(crate::nn::ParamId(0))[(0, 0)] - 0.51).abs() < 1e-6);
    }

    #[test]
    fn clipping_scales_to_the_norm() {
        let mut g = vec![Mat::from_element(1, 2, 3.0), Mat::from_element(1, 1, 4.0)];
        // norm = sqrt(9 + 9 + 16) = sqrt(34)
        let n = clip_global_norm(&mut g, 1.0);
        assert!((n - 34f32.sqrt()).abs() < 1e-5);
        assert!((global_norm(&g) - 1.0).abs() < 1e-5);
        let n2 = clip_global_norm(&mut g, 0.0);
        assert!((n2 - 1.0).abs() < 1e-5, "disabled clipping leaves the norm");
    }
}
