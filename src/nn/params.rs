//! Parameter storage: named matrices shared by every agent (and every hop unless unshared).

use super::tensor::Mat;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Index of a parameter in a [`Params`] set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ParamId(pub usize);

/// The model's parameters: one matrix per name. Biases are out x 1 columns.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Params {
    names: Vec<String>,
    values: Vec<Mat>,
}

impl Params {
    pub fn new() -> Self {
        Self::default()
    }

    /// Add a parameter drawn from N(0, std^2). The paper and the original code draw *every*
    /// parameter, biases included, from N(0, 0.2^2) (original-code §4.5, `--init_std 0.2`).
    pub fn add_normal(
        &mut self,
        name: &str,
        rows: usize,
        cols: usize,
        std: f32,
        rng: &mut impl Rng,
    ) -> ParamId {
        let normal = Normal::new(0.0f32, std.max(0.0)).unwrap_or_else(|_| unreachable_normal());
        let m = Mat::from_fn(
            rows,
            cols,
            |_, _| if std > 0.0 { normal.sample(rng) } else { 0.0 },
        );
        self.add(name, m)
    }

    /// Add a parameter with the given value.
    pub fn add(&mut self, name: &str, value: Mat) -> ParamId {
        debug_assert!(
            !self.names.iter().any(|n| n == name),
            "duplicate parameter {name}"
        );
        self.names.push(name.to_string());
        self.values.push(value);
        ParamId(self.values.len() - 1)
    }

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    pub fn get(&self, id: ParamId) -> &Mat {
        &self.values[id.0]
    }

    pub fn get_mut(&mut self, id: ParamId) -> &mut Mat {
        &mut self.values[id.0]
    }

    pub fn name(&self, id: ParamId) -> &str {
        &self.names[id.0]
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn values(&self) -> &[Mat] {
        &self.values
    }

    pub fn values_mut(&mut self) -> &mut [Mat] {
        &mut self.values
    }

    pub fn find(&self, name: &str) -> Option<ParamId> {
        self.names.iter().position(|n| n == name).map(ParamId)
    }

    /// Total number of scalars.
    pub fn n_scalars(&self) -> usize {
        self.values.iter().map(|m| m.len()).sum()
    }

    /// Zero matrices shaped like the parameters: gradient accumulators and optimiser state.
    pub fn zeros_like(&self) -> Vec<Mat> {
        self.values
            .iter()
            .map(|m| Mat::zeros(m.nrows(), m.ncols()))
            .collect()
    }
}

fn unreachable_normal() -> Normal<f32> {
    // Normal::new only fails for a negative or NaN std, which `max(0.0)` has ruled out except NaN.
    Normal::new(0.0, 0.0).expect("N(0, 0) is a valid distribution")
}
