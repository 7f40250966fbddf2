//! Fitting κ and the floor ε by maximum likelihood (`loci fit-sigma --expert bearing`): each
//! far annotation seen from a known (true) position contributes
//! ln(ε/2π + (1 − ε)·Σ_j w_j·VM(Δ_j; κ)) over its matched candidates j within range (the
//! expert's density at the truth, crate docs); the fit maximises their sum over a grid of κ
//! (log-spaced) and ε, then over a finer grid around the best point.

use crate::bessel_i0_scaled;

/// One annotation at its true position: (w_j, cos Δ_j) for each matched candidate in range.
pub type Sample = Vec<(f64, f64)>;

/// The fitted parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fit {
    /// κ of the von Mises bearing error.
    pub kappa: f64,
    /// ε, the probability of none of the candidates.
    pub floor: f64,
    /// Mean log density of the samples at the fit (nats per annotation).
    pub mean_log_density: f64,
    /// Samples fitted.
    pub annotations: usize,
}

/// Mean ln p over `samples` at (κ, ε).
pub fn mean_log_density(samples: &[Sample], kappa: f64, floor: f64) -> f64 {
    let norm = 1.0 / (2.0 * std::f64::consts::PI * bessel_i0_scaled(kappa));
    let uniform = floor / (2.0 * std::f64::consts::PI);
    let total: f64 = samples
        .iter()
        .map(|s| {
            let mix: f64 = s
                .iter()
                .map(|&(w, cos)| w * norm * (kappa * (cos - 1.0)).exp())
                .sum();
            (uniform + (1.0 - floor) * mix).ln()
        })
        .sum();
    total / samples.len() as f64
}

/// The maximum-likelihood (κ, ε) for `samples` (κ in [0.1, 10⁵], ε in [0.001, 0.999]);
/// `None` without samples.
pub fn fit(samples: &[Sample]) -> Option<Fit> {
    if samples.is_empty() {
        return None;
    }
    let best_on = |log_kappas: &[f64], floors: &[f64]| {
        let mut best = (f64::NEG_INFINITY, 0.0, 0.0);
        for &lk in log_kappas {
            for &f in floors {
                let v = mean_log_density(samples, 10f64.powf(lk), f);
                if v > best.0 {
                    best = (v, lk, f);
                }
            }
        }
        best
    };
    let range = |lo: f64, hi: f64, n: usize| -> Vec<f64> {
        (0..=n)
            .map(|i| lo + (hi - lo) * i as f64 / n as f64)
            .collect()
    };
    // Coarse: log10 κ in [−1, 5] by 0.05, ε in [0.01, 0.99] by 0.01.
    let (_, lk, f) = best_on(&range(-1.0, 5.0, 120), &range(0.01, 0.99, 98));
    // Fine: ten times finer around it.
    let (v, lk, f) = best_on(
        &range((lk - 0.05).max(-1.0), (lk + 0.05).min(5.0), 20),
        &range((f - 0.01).max(0.001), (f + 0.01).min(0.999), 20),
    );
    Some(Fit {
        kappa: 10f64.powf(lk),
        floor: f,
        mean_log_density: v,
        annotations: samples.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    #[test]
    fn recovers_the_bearing_noise_and_the_share_of_strays() {
        // 4000 annotations: 25 % strays (uniform bearing), the rest one candidate seen with a
        // Normal bearing error of 6° (κ ≈ 1/σ² = 91.2), a second candidate elsewhere.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let noise = Normal::new(0.0, 6f64.to_radians()).unwrap();
        let samples: Vec<Sample> = (0..4000)
            .map(|_| {
                let other = rng.random::<f64>() * std::f64::consts::TAU;
                let seen = if rng.random::<f64>() < 0.25 {
                    rng.random::<f64>() * std::f64::consts::TAU
                } else {
                    noise.sample(&mut rng)
                };
                vec![(0.5, seen.cos()), (0.5, (seen - other).cos())]
            })
            .collect();
        let f = fit(&samples).unwrap();
        assert!((f.kappa / 91.2 - 1.0).abs() < 0.15, "{f:?}");
        assert!((f.floor - 0.25).abs() < 0.04, "{f:?}");
        // The fit is at least as likely as the truth and as neighbours.
        let at = |k, e| mean_log_density(&samples, k, e);
        assert!(f.mean_log_density >= at(91.2, 0.25) - 1e-9);
        assert!(f.mean_log_density > at(f.kappa * 2.0, f.floor));
        assert!(f.mean_log_density > at(f.kappa, (f.floor + 0.1).min(0.99)));
        assert!(fit(&[]).is_none());
    }
}
