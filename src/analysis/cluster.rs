//! Clusters of communication vectors (paper Fig. 3 left: "distinct clusters are also present").
//!
//! k-means is `linfa-clustering`'s (k-means++ initialisation, 10 restarts, seeded by the
//! analysis seed through `rand_xoshiro`, the rand 0.8 family linfa uses), with k given or chosen
//! by the mean silhouette (`linfa`'s `SilhouetteScore`) on a fixed subsample, since the
//! silhouette costs O(n^2). Inputs with fewer distinct points than k are caught first: linfa
//! would seed duplicate centroids there.

use super::pca::Points;
use linfa::DatasetBase;
use linfa::prelude::SilhouetteScore;
use linfa::traits::{Fit, Predict};
use linfa_clustering::KMeans;
use ndarray::{Array1, Array2};
use rand_xoshiro::Xoshiro256Plus;
use rand_xoshiro::rand_core::SeedableRng;
use serde::{Deserialize, Serialize};

/// How many clusters to fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum ClusterChoice {
    Fixed {
        k: usize,
    },
    /// The k in `min..=max` with the best mean silhouette.
    Auto {
        min: usize,
        max: usize,
    },
}

impl std::str::FromStr for ClusterChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "auto" {
            return Ok(ClusterChoice::Auto { min: 2, max: 8 });
        }
        match s.parse::<usize>() {
            Ok(k) if (1..=32).contains(&k) => Ok(ClusterChoice::Fixed { k }),
            _ => Err(format!(
                "`{s}` is not a cluster count: give `auto` or a number from 1 to 32"
            )),
        }
    }
}

impl std::fmt::Display for ClusterChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClusterChoice::Fixed { k } => write!(f, "{k}"),
            ClusterChoice::Auto { min, max } => write!(f, "auto ({min}..={max})"),
        }
    }
}

/// A fitted clustering.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Clustering {
    pub k: usize,
    /// Mean silhouette of every k tried (empty when k was given and is 1).
    pub silhouette: Vec<(usize, f64)>,
    /// Mean squared distance to the nearest centroid.
    pub inertia: f64,
    /// `k` centroids of the input dimension.
    pub centroids: Vec<Vec<f32>>,
    #[serde(skip)]
    pub labels: Vec<usize>,
}

impl Clustering {
    /// The nearest centroid of a new point (the probe's vectors are assigned this way).
    pub fn assign(&self, x: &[f32]) -> usize {
        let mut best = (0, f64::INFINITY);
        for (i, c) in self.centroids.iter().enumerate() {
            let d: f64 = c.iter().zip(x).map(|(a, b)| ((a - b) as f64).powi(2)).sum();
            if d < best.1 {
                best = (i, d);
            }
        }
        best.0
    }
}

/// Most points k-means is fitted on.
pub const FIT_CAP: usize = 6000;
/// Most points the silhouette is measured on.
pub const SILHOUETTE_CAP: usize = 1200;

fn to_array(points: &Points) -> Array2<f64> {
    Array2::from_shape_vec((points.n, points.d), points.data.clone())
        .expect("Points keeps n * d values")
}

/// Distinct points, up to `cap` (exact comparison after rounding to 1e-9).
fn distinct_points(points: &Points, cap: usize) -> usize {
    let mut seen: Vec<&[f64]> = Vec::new();
    for i in 0..points.n {
        let r = points.row(i);
        if !seen
            .iter()
            .any(|s| s.iter().zip(r).all(|(a, b)| (a - b).abs() < 1e-9))
        {
            seen.push(r);
            if seen.len() >= cap {
                break;
            }
        }
    }
    seen.len()
}

/// One k-means fit: a label per point, the centroids, and the inertia (mean squared distance).
type KFit = (Vec<usize>, Vec<Vec<f32>>, f64);

fn fit_k(points: &Points, k: usize, seed: u64) -> Result<KFit, String> {
    if k <= 1 {
        let c: Vec<f32> = (0..points.d)
            .map(|j| {
                ((0..points.n).map(|i| points.row(i)[j]).sum::<f64>() / points.n.max(1) as f64)
                    as f32
            })
            .collect();
        let cl = Clustering {
            k: 1,
            silhouette: vec![],
            inertia: 0.0,
            centroids: vec![c],
            labels: vec![],
        };
        let inertia = mean_sq_dist(points, &cl, &vec![0; points.n]);
        return Ok((vec![0; points.n], cl.centroids, inertia));
    }
    // Fit on at most FIT_CAP evenly spaced points (k-means over 30k x 50 with 10 restarts per k
    // would dominate the analysis), then label every point by its nearest centroid.
    let step = points.n.div_ceil(FIT_CAP).max(1);
    let mut sub = Points::new(points.d);
    for i in (0..points.n).step_by(step) {
        sub.data.extend_from_slice(points.row(i));
        sub.n += 1;
    }
    let arr = to_array(&sub);
    let ds = DatasetBase::from(arr.clone());
    let model = KMeans::params_with_rng(k, Xoshiro256Plus::seed_from_u64(seed))
        .n_runs(10)
        .max_n_iterations(300)
        .tolerance(1e-6)
        .fit(&ds)
        .map_err(|e| format!("k-means (k = {k}): {e}"))?;
    let centroids: Vec<Vec<f32>> = model
        .centroids()
        .rows()
        .into_iter()
        .map(|r| r.iter().map(|&x| x as f32).collect())
        .collect();
    let cl = Clustering {
        k,
        silhouette: vec![],
        inertia: 0.0,
        centroids: centroids.clone(),
        labels: vec![],
    };
    let labels: Vec<usize> = if step == 1 {
        let l: Array1<usize> = model.predict(&arr);
        l.to_vec()
    } else {
        (0..points.n)
            .map(|i| {
                let r: Vec<f32> = points.row(i).iter().map(|&x| x as f32).collect();
                cl.assign(&r)
            })
            .collect()
    };
    let inertia = mean_sq_dist(points, &cl, &labels);
    Ok((labels, centroids, inertia))
}

fn mean_sq_dist(points: &Points, cl: &Clustering, labels: &[usize]) -> f64 {
    let mut s = 0.0;
    for (i, &label) in labels.iter().enumerate().take(points.n) {
        let c = &cl.centroids[label];
        s += points
            .row(i)
            .iter()
            .zip(c)
            .map(|(a, b)| (a - *b as f64).powi(2))
            .sum::<f64>();
    }
    s / points.n.max(1) as f64
}

/// Mean silhouette of `labels` on at most `cap` evenly spaced points.
pub fn silhouette(points: &Points, labels: &[usize], cap: usize) -> Result<f64, String> {
    let step = points.n.div_ceil(cap.max(1)).max(1);
    let idx: Vec<usize> = (0..points.n).step_by(step).collect();
    let mut sub = Points::new(points.d);
    for &i in &idx {
        sub.data.extend_from_slice(points.row(i));
        sub.n += 1;
    }
    let targets = Array1::from_iter(idx.iter().map(|&i| labels[i]));
    let ds = DatasetBase::new(to_array(&sub), targets);
    ds.silhouette_score()
        .map_err(|e| format!("silhouette: {e}"))
}

/// Cluster `points` (rows) with k-means; `seed` fixes the restarts.
pub fn cluster(points: &Points, choice: ClusterChoice, seed: u64) -> Result<Clustering, String> {
    if points.n == 0 {
        return Err("no vectors to cluster".into());
    }
    let (lo, hi) = match choice {
        ClusterChoice::Fixed { k } => (k, k),
        ClusterChoice::Auto { min, max } => (min.max(1), max.max(min.max(1))),
    };
    let distinct = distinct_points(points, hi);
    let (lo, hi) = (lo.min(distinct), hi.min(distinct));
    let mut best: Option<(f64, usize, KFit)> = None;
    let mut scores = Vec::new();
    for k in lo..=hi {
        let (labels, centroids, inertia) = fit_k(points, k, seed)?;
        if lo == hi {
            if k > 1 {
                scores.push((k, silhouette(points, &labels, SILHOUETTE_CAP)?));
            }
            best = Some((0.0, k, (labels, centroids, inertia)));
            break;
        }
        let s = if k > 1 {
            silhouette(points, &labels, SILHOUETTE_CAP)?
        } else {
            0.0
        };
        scores.push((k, s));
        if best.as_ref().is_none_or(|b| s > b.0) {
            best = Some((s, k, (labels, centroids, inertia)));
        }
    }
    let (_, k, (labels, centroids, inertia)) = best.ok_or("no cluster count to try")?;
    Ok(Clustering {
        k,
        silhouette: scores,
        inertia,
        centroids,
        labels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn blobs(centres: &[[f32; 3]], per: usize, spread: f32, seed: u64) -> (Points, Vec<usize>) {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
        let mut p = Points::new(3);
        let mut truth = Vec::new();
        for i in 0..per {
            for (c, centre) in centres.iter().enumerate() {
                let row: Vec<f32> = centre
                    .iter()
                    .map(|x| x + spread * rng.random_range(-1.0f32..1.0))
                    .collect();
                p.push(&row);
                truth.push(c);
                let _ = i;
            }
        }
        (p, truth)
    }

    #[test]
    fn separable_blobs_are_recovered_and_k_is_chosen() {
        let centres = [
            [0.0, 0.0, 0.0],
            [5.0, 0.0, 0.0],
            [0.0, 5.0, 0.0],
            [0.0, 0.0, 5.0],
        ];
        let (p, truth) = blobs(&centres, 60, 0.5, 7);
        let cl = cluster(&p, ClusterChoice::Auto { min: 2, max: 7 }, 1).unwrap();
        assert_eq!(cl.k, 4, "silhouettes {:?}", cl.silhouette);
        // Same partition as the truth, up to renaming.
        for i in 0..p.n {
            for j in 0..p.n {
                assert_eq!(truth[i] == truth[j], cl.labels[i] == cl.labels[j]);
            }
        }
        let best = cl.silhouette.iter().find(|s| s.0 == 4).unwrap().1;
        assert!(best > 0.7, "{best}");
        assert_eq!(cl.assign(&[4.8, 0.1, 0.0]), cl.labels[1]);
        // Deterministic for a seed.
        let again = cluster(&p, ClusterChoice::Auto { min: 2, max: 7 }, 1).unwrap();
        assert_eq!(again.labels, cl.labels);
    }

    #[test]
    fn fewer_distinct_points_than_k() {
        let p = Points::from_rows(&vec![vec![0.0f32; 4]; 20]);
        let cl = cluster(&p, ClusterChoice::Fixed { k: 3 }, 0).unwrap();
        assert_eq!(cl.k, 1);
        assert!(cl.labels.iter().all(|&l| l == 0));
        let mut two = vec![vec![0.0f32; 2]; 10];
        two.extend(vec![vec![1.0f32, 1.0]; 10]);
        let cl = cluster(
            &Points::from_rows(&two),
            ClusterChoice::Auto { min: 2, max: 8 },
            0,
        )
        .unwrap();
        assert_eq!(cl.k, 2);
        assert_ne!(cl.labels[0], cl.labels[10]);
        assert!("0".parse::<ClusterChoice>().is_err());
        assert!(
            "many"
                .parse::<ClusterChoice>()
                .unwrap_err()
                .contains("auto")
        );
    }
}
