//! Principal component analysis of recorded vectors (paper Fig. 3 left/right, Fig. 4).
//!
//! The fit is `linfa-reduction`'s `Pca` (the crate the analysis is built on), reached only through
//! [`pca`], which first catches the inputs that crate mishandles (decisions §7.4): no
//! samples or no variance (all-silent messages at initialisation return an empty or NaN ratio),
//! and data of numerical rank <= k (its LOBPCG panics on rank-1 data). Those go to the exact
//! eigen-decomposition of the covariance ([`eigen_pca`], nalgebra's `SymmetricEigen`), which is
//! also the tests' oracle; a linfa panic or non-finite result falls back the same way and says so
//! in [`Projection::method`].
//!
//! Two further traps are avoided: linfa's `explained_variance` divides by the number of
//! components minus one instead of by n - 1, and its `explained_variance_ratio` is normalised over
//! the k components it computed only. Here every variance is sigma^2 / (n - 1) and the ratio is
//! over the total variance (the covariance trace), so "PC1 explains 43%" means what it says.

use linfa::DatasetBase;
use linfa::traits::Fit;
use linfa_reduction::Pca;
use nalgebra::{DMatrix, SymmetricEigen};
use ndarray::Array2;
use serde::{Deserialize, Serialize};

/// Row-major samples: `n` points of dimension `d`.
#[derive(Clone, Debug, PartialEq)]
pub struct Points {
    pub n: usize,
    pub d: usize,
    pub data: Vec<f64>,
}

impl Points {
    pub fn new(d: usize) -> Points {
        Points {
            n: 0,
            d,
            data: Vec::new(),
        }
    }

    pub fn from_rows<R: AsRef<[f32]>>(rows: &[R]) -> Points {
        let d = rows.first().map_or(0, |r| r.as_ref().len());
        let mut p = Points::new(d);
        for r in rows {
            p.push(r.as_ref());
        }
        p
    }

    /// Append one point; its length must be `d`.
    pub fn push(&mut self, row: &[f32]) {
        assert_eq!(row.len(), self.d, "point of the wrong dimension");
        self.data.extend(row.iter().map(|&x| x as f64));
        self.n += 1;
    }

    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.d..(i + 1) * self.d]
    }

    fn mean(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.d];
        for i in 0..self.n {
            for (a, x) in m.iter_mut().zip(self.row(i)) {
                *a += x;
            }
        }
        let n = self.n.max(1) as f64;
        m.iter_mut().for_each(|a| *a /= n);
        m
    }

    fn covariance(&self, mean: &[f64]) -> DMatrix<f64> {
        let d = self.d;
        let mut cov = DMatrix::<f64>::zeros(d, d);
        let mut c = vec![0.0; d];
        for i in 0..self.n {
            for ((ci, x), m) in c.iter_mut().zip(self.row(i)).zip(mean) {
                *ci = x - m;
            }
            for a in 0..d {
                let ca = c[a];
                if ca == 0.0 {
                    continue;
                }
                for b in a..d {
                    cov[(a, b)] += ca * c[b];
                }
            }
        }
        let denom = (self.n.max(2) - 1) as f64;
        for a in 0..d {
            for b in a..d {
                let v = cov[(a, b)] / denom;
                cov[(a, b)] = v;
                cov[(b, a)] = v;
            }
        }
        cov
    }
}

/// How a projection was computed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PcaMethod {
    /// `linfa-reduction`'s `Pca`.
    Linfa,
    /// The exact eigen-decomposition of the covariance (degenerate input, or linfa failed).
    Eigen,
    /// No sample or no variance: every coordinate is 0.
    NoVariance,
}

/// A fitted projection: enough to place new points on the same axes (the two-car probe does).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    pub samples: usize,
    pub dims: usize,
    /// Variance along each computed component, sigma_i^2 / (n - 1), in decreasing order.
    pub explained_variance: Vec<f64>,
    /// Each component's share of the *total* variance.
    pub explained_ratio: Vec<f64>,
    /// Trace of the covariance.
    pub total_variance: f64,
    pub method: PcaMethod,
    /// Why the method is not linfa, when it is not.
    pub note: Option<String>,
    pub mean: Vec<f32>,
    /// Unit axes, one per component (`dims` values each); the sign is fixed so that each axis's
    /// largest loading is positive, so runs and methods agree.
    pub axes: Vec<Vec<f32>>,
}

impl Projection {
    /// Coordinates of a point on the first three axes (missing axes give 0).
    pub fn project(&self, x: &[f32]) -> [f32; 3] {
        let mut out = [0.0f32; 3];
        if x.len() != self.dims {
            return out;
        }
        for (o, axis) in out.iter_mut().zip(&self.axes) {
            *o = axis
                .iter()
                .zip(x.iter().zip(&self.mean))
                .map(|(a, (xi, m))| (*a as f64) * (*xi as f64 - *m as f64))
                .sum::<f64>() as f32;
        }
        out
    }

    /// "PC1 43%, PC2 12%" style label.
    pub fn ratio_label(&self) -> String {
        if self.method == PcaMethod::NoVariance {
            return "no variance".into();
        }
        self.explained_ratio
            .iter()
            .enumerate()
            .map(|(i, r)| format!("PC{} {:.0}%", i + 1, r * 100.0))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// The exact PCA: eigenvalues of the covariance in decreasing order and the matching unit
/// eigenvectors (all `d` of them). The oracle for [`pca`] and its fallback.
pub fn eigen_pca(points: &Points) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mean = points.mean();
    let cov = points.covariance(&mean);
    let eig = SymmetricEigen::new(cov);
    let mut order: Vec<usize> = (0..points.d).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let values = order.iter().map(|&i| eig.eigenvalues[i].max(0.0)).collect();
    let vectors = order
        .iter()
        .map(|&i| eig.eigenvectors.column(i).iter().copied().collect())
        .collect();
    (values, vectors)
}

fn fix_sign(axis: &mut [f64]) {
    let big = axis
        .iter()
        .copied()
        .max_by(|a, b| a.abs().total_cmp(&b.abs()))
        .unwrap_or(0.0);
    if big < 0.0 {
        axis.iter_mut().for_each(|a| *a = -*a);
    }
}

fn linfa_axes(points: &Points, k: usize) -> Result<Vec<Vec<f64>>, String> {
    let arr = Array2::from_shape_vec((points.n, points.d), points.data.clone())
        .map_err(|e| e.to_string())?;
    let ds = DatasetBase::from(arr);
    // linfa-linalg's LOBPCG panics ("NaN values in array") on ill-conditioned data; catch it
    // without letting the default hook print a backtrace over the user's terminal.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let fitted = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| Pca::params(k).fit(&ds)));
    std::panic::set_hook(hook);
    let fitted = fitted
        .map_err(|_| "linfa-reduction panicked (LOBPCG on ill-conditioned data)".to_string())?
        .map_err(|e| format!("linfa-reduction: {e}"))?;
    let comps = fitted.components();
    if comps.nrows() != k || comps.iter().any(|x| !x.is_finite()) {
        return Err("linfa-reduction returned no finite components".into());
    }
    Ok((0..k).map(|i| comps.row(i).to_vec()).collect())
}

/// Fit a `k`-component PCA (k is clamped to the dimension). Never panics.
pub fn pca(points: &Points, k: usize) -> Projection {
    let d = points.d;
    let k = k.min(d);
    let mean = points.mean();
    let mut proj = Projection {
        samples: points.n,
        dims: d,
        explained_variance: Vec::new(),
        explained_ratio: Vec::new(),
        total_variance: 0.0,
        method: PcaMethod::NoVariance,
        note: None,
        mean: mean.iter().map(|&m| m as f32).collect(),
        axes: Vec::new(),
    };
    if points.n < 2 || k == 0 {
        proj.note = Some(format!("{} sample(s): nothing to project", points.n));
        return proj;
    }
    let (values, vectors) = eigen_pca(points);
    let total: f64 = values.iter().sum();
    proj.total_variance = total;
    let scale = values.first().copied().unwrap_or(0.0);
    // NaN counts as no variance too.
    if total.is_nan() || total <= 1e-12 {
        proj.note = Some("no variance: every vector is the same".into());
        return proj;
    }
    let rank = values.iter().filter(|&&v| v > scale * 1e-9).count();
    let mut axes: Vec<Vec<f64>> = if rank <= k || points.n <= k + 1 {
        proj.method = PcaMethod::Eigen;
        proj.note = Some(format!(
            "numerical rank {rank} <= {k} components: exact eigen PCA (linfa's LOBPCG fails there)"
        ));
        vectors[..k].to_vec()
    } else {
        match linfa_axes(points, k) {
            Ok(a) => {
                proj.method = PcaMethod::Linfa;
                a
            }
            Err(e) => {
                proj.method = PcaMethod::Eigen;
                proj.note = Some(format!("{e}; exact eigen PCA used"));
                vectors[..k].to_vec()
            }
        }
    };
    for a in &mut axes {
        let norm = a.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 0.0 {
            a.iter_mut().for_each(|x| *x /= norm);
        }
        fix_sign(a);
    }
    // Variance along each axis, measured on the data (sigma^2 / (n - 1) for a true component).
    let n1 = (points.n - 1) as f64;
    proj.explained_variance = axes
        .iter()
        .map(|a| {
            (0..points.n)
                .map(|i| {
                    let s: f64 = points
                        .row(i)
                        .iter()
                        .zip(a)
                        .zip(&mean)
                        .map(|((x, ai), m)| (x - m) * ai)
                        .sum();
                    s * s
                })
                .sum::<f64>()
                / n1
        })
        .collect();
    proj.explained_ratio = proj.explained_variance.iter().map(|v| v / total).collect();
    proj.axes = axes
        .iter()
        .map(|a| a.iter().map(|&x| x as f32).collect())
        .collect();
    proj
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points spread along known orthogonal directions with known variances.
    fn stretched(n: usize) -> Points {
        // Along e1 +-3 and along (e2 + e3)/sqrt2 +-1, alternating so the mean is 0.
        let mut p = Points::new(4);
        for i in 0..n {
            let s = if i % 2 == 0 { 1.0 } else { -1.0 };
            let t = if (i / 2) % 2 == 0 { 1.0 } else { -1.0 };
            let r = std::f32::consts::FRAC_1_SQRT_2;
            p.push(&[3.0 * s, t * r, t * r, 0.0]);
        }
        p
    }

    #[test]
    fn hand_computed_case() {
        // Four points (3,r,r,0), (-3,r,r,0), (3,-r,-r,0), (-3,-r,-r,0): the covariance is
        // diag-block [[12, 0, 0], [0, 2/3, 2/3], [0, 2/3, 2/3]] (sums of squares / (n-1) = /3),
        // so PC1 = e1 with variance 12, PC2 = (e2+e3)/sqrt2 with variance 4/3, total 40/3.
        let p = stretched(4);
        let pr = pca(&p, 2);
        assert!((pr.total_variance - 40.0 / 3.0).abs() < 1e-6, "{pr:?}");
        assert!((pr.explained_variance[0] - 12.0).abs() < 1e-5);
        assert!((pr.explained_variance[1] - 4.0 / 3.0).abs() < 1e-5);
        assert!((pr.explained_ratio[0] - 0.9).abs() < 1e-6);
        assert!((pr.axes[0][0] - 1.0).abs() < 1e-5);
        let r = std::f32::consts::FRAC_1_SQRT_2;
        assert!((pr.axes[1][1] - r).abs() < 1e-5 && (pr.axes[1][2] - r).abs() < 1e-5);
        let c = pr.project(&[3.0, r, r, 0.0]);
        assert!((c[0] - 3.0).abs() < 1e-5 && (c[1] - 1.0).abs() < 1e-5 && c[2] == 0.0);
    }

    fn noisy(n: usize, d: usize, seed: u64) -> Points {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
        let mut p = Points::new(d);
        for _ in 0..n {
            let a: f32 = rng.random_range(-3.0..3.0);
            let b: f32 = rng.random_range(-1.0..1.0);
            let row: Vec<f32> = (0..d)
                .map(|j| {
                    a * (j as f32 * 0.3).cos()
                        + b * (j as f32 * 0.7).sin()
                        + 0.05 * rng.random_range(-1.0f32..1.0)
                })
                .collect();
            p.push(&row);
        }
        p
    }

    #[test]
    fn linfa_agrees_with_the_eigen_oracle() {
        let p = noisy(400, 12, 3);
        let pr = pca(&p, 3);
        assert_eq!(pr.method, PcaMethod::Linfa, "{:?}", pr.note);
        let (values, vectors) = eigen_pca(&p);
        let total: f64 = values.iter().sum();
        for i in 0..2 {
            let cos: f64 = pr.axes[i]
                .iter()
                .zip(&vectors[i])
                .map(|(a, b)| *a as f64 * b)
                .sum();
            assert!(cos.abs() > 0.9999, "axis {i}: |cos| {cos}");
            assert!((pr.explained_ratio[i] - values[i] / total).abs() < 1e-4);
        }
        let r: f64 = pr.explained_ratio.iter().sum();
        assert!(r < 1.0 && r > 0.95, "{r}");
    }

    #[test]
    fn degenerate_inputs_do_not_reach_linfa() {
        // All silent, as at initialisation.
        let zeros = Points::from_rows(&vec![vec![0.0f32; 5]; 30]);
        let pr = pca(&zeros, 2);
        assert_eq!(pr.method, PcaMethod::NoVariance);
        assert_eq!(pr.project(&[0.0; 5]), [0.0; 3]);
        // Rank one: linfa's LOBPCG panics here.
        let line: Vec<Vec<f32>> = (0..50)
            .map(|i| vec![i as f32, 2.0 * i as f32, 0.0, 1.0])
            .collect();
        let pr = pca(&Points::from_rows(&line), 2);
        assert_eq!(pr.method, PcaMethod::Eigen);
        assert!((pr.explained_ratio[0] - 1.0).abs() < 1e-9);
        // One sample, and no samples.
        assert_eq!(
            pca(&Points::from_rows(&[vec![1.0f32, 2.0]]), 2).method,
            PcaMethod::NoVariance
        );
        assert_eq!(pca(&Points::new(3), 2).method, PcaMethod::NoVariance);
        // Fewer samples than dimensions.
        let pr = pca(&noisy(6, 20, 1), 3);
        assert!(pr.explained_ratio.iter().all(|r| r.is_finite()));
    }
}
