//! Statistics over training seeds: mean, standard deviation and a bootstrap interval.
//!
//! The paper reports "mean value along with standard deviation" over 5 runs (its Section 5.2);
//! the standard deviation here is the sample one (n - 1 in the denominator). The interval is a
//! percentile bootstrap of the mean over seeds: resample the seeds' values with replacement,
//! take each resample's mean, and report the 2.5th and 97.5th percentiles. Its random stream is
//! fixed ([`BOOTSTRAP_SEED`]), so the same records always give the same interval, byte for byte.

/// Resamples drawn for the bootstrap interval.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
/// Seed of the bootstrap's random stream.
pub const BOOTSTRAP_SEED: u64 = 0x5EED_2016;

pub fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// The sample standard deviation (`None` below two values).
pub fn std(xs: &[f64]) -> Option<f64> {
    if xs.len() < 2 {
        return None;
    }
    let m = mean(xs)?;
    let ss: f64 = xs.iter().map(|x| (x - m) * (x - m)).sum();
    Some((ss / (xs.len() - 1) as f64).sqrt())
}

/// SplitMix64: a small, well-mixed generator whose stream is defined here, so the interval does
/// not change with a random-number crate's version.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (Lemire's multiply-shift; the bias is below 2^-50 for the n used here).
    fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next()) * n as u128) >> 64) as usize
    }
}

/// The 95 % percentile-bootstrap interval of the mean of `xs` (`None` below two values, where
/// resampling can only return the one value).
pub fn bootstrap_ci95(xs: &[f64], resamples: usize, seed: u64) -> Option<(f64, f64)> {
    if xs.len() < 2 || resamples == 0 {
        return None;
    }
    let mut rng = SplitMix64(seed);
    let n = xs.len();
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| (0..n).map(|_| xs[rng.below(n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * resamples as f64).floor() as usize).min(resamples - 1)];
    Some((at(0.025), at(0.975)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sample_std() {
        assert_eq!(mean(&[]), None);
        assert_eq!(mean(&[1.0, 2.0, 6.0]), Some(3.0));
        assert_eq!(std(&[4.0]), None);
        // Deviations -2, -1, 3: squares sum 14, over n - 1 = 2.
        assert!((std(&[1.0, 2.0, 6.0]).unwrap() - 7f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn bootstrap_is_deterministic_inside_the_range_and_narrows_with_agreement() {
        let xs = [1.0, 3.35, 0.4, 1.65, 2.65];
        let a = bootstrap_ci95(&xs, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).unwrap();
        let b = bootstrap_ci95(&xs, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).unwrap();
        assert_eq!(a, b);
        let m = mean(&xs).unwrap();
        assert!(0.4 <= a.0 && a.0 < m && m < a.1 && a.1 <= 3.35, "{a:?}");
        let tight = bootstrap_ci95(&[2.0, 2.0, 2.0], 1000, 3).unwrap();
        assert_eq!(tight, (2.0, 2.0));
        assert_eq!(bootstrap_ci95(&[1.0], 1000, 3), None);
    }

    #[test]
    fn two_values_give_an_interval_between_them() {
        // Resamples of {0, 1} have means 0, 1/2 or 1 with chances 1/4, 1/2, 1/4.
        let (lo, hi) = bootstrap_ci95(&[0.0, 1.0], BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).unwrap();
        assert_eq!((lo, hi), (0.0, 1.0));
    }
}
