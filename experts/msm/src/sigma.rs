//! σ fitting for Gaussian score likelihoods (paper §Approach Details): the half-normal
//! maximum-likelihood estimate σ = √(mean r²) over labelled observations, where r is the
//! residual of the true patch — for the MSM expert r = 1 − s_true / max_q s_q.
//!
//! The fitted σ is the one of the Gaussian log p = −½·(r/σ)², whose maximum-likelihood σ² is
//! mean r²; eq. 5 uses it in that form, as the reference does (the paper typesets eq. 5
//! without the ½). The reference's samples are every positive and semi-positive patch of each
//! panorama — every patch whose footprint contains its position — and it drops panoramas whose
//! patch scores are constant (all zero: nothing to fit); `loci fit-sigma` does the same.

/// Both fits of the paper: over all informative observations, and excluding those whose
/// true patch scored 0 (r = 1), which otherwise "lead to a poor fit".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SigmaFit {
    /// σ over all informative observations.
    pub sigma_all: f64,
    /// σ excluding observations whose true patch scored 0.
    pub sigma_excluding_zero: f64,
    /// Observations used for `sigma_all`.
    pub n_all: usize,
    /// Observations used for `sigma_excluding_zero`.
    pub n_nonzero: usize,
}

/// Fits σ from residuals r ∈ [0, 1] of the true patches (`None` when no residual is given).
/// Residuals equal to 1 are the true patches that scored 0.
pub fn fit_sigma(residuals: &[f64]) -> Option<SigmaFit> {
    if residuals.is_empty() {
        return None;
    }
    let rms = |it: &mut dyn Iterator<Item = f64>| -> (f64, usize) {
        let (s, n) = it.fold((0.0, 0usize), |(s, n), r| (s + r * r, n + 1));
        (
            if n > 0 {
                (s / n as f64).sqrt()
            } else {
                f64::NAN
            },
            n,
        )
    };
    let (sigma_all, n_all) = rms(&mut residuals.iter().copied());
    let (sigma_excluding_zero, n_nonzero) =
        rms(&mut residuals.iter().copied().filter(|&r| r < 1.0));
    Some(SigmaFit {
        sigma_all,
        sigma_excluding_zero,
        n_all,
        n_nonzero,
    })
}

/// The residuals one observation contributes to the fit: r = 1 − s_p / max_q s_q for every
/// patch `p` in `containing` (the patches whose footprint contains the observer: its positive
/// and semi-positives), out of `patches` patches. An observation whose patch scores are
/// constant — all zero, or every patch scoring the same — contributes none.
pub fn residuals(scores: &crate::SparseScores, containing: &[u32], patches: usize) -> Vec<f64> {
    let max = scores.max();
    let constant = max <= 0.0
        || (scores.scores.len() == patches && scores.scores.iter().all(|&(_, s)| s == max));
    if constant {
        return Vec::new();
    }
    containing
        .iter()
        .map(|&p| 1.0 - f64::from(scores.get(p) / max))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SparseScores;

    fn row(scores: &[(u32, f32)]) -> SparseScores {
        SparseScores {
            scores: scores.to_vec(),
            ..Default::default()
        }
    }

    #[test]
    fn every_containing_patch_is_a_sample_and_constant_rows_are_dropped() {
        // Five patches. Row 1: the observer is in patches 1 and 2 (scores 2 and 1, max 4):
        // residuals 0.5 and 0.75. Row 2: in patch 3, which scored 0 → residual 1. Row 3: no
        // patch scored → dropped. Row 4: every patch scored the same → dropped.
        let r1 = residuals(&row(&[(0, 4.0), (1, 2.0), (2, 1.0)]), &[1, 2], 5);
        assert_eq!(r1, vec![0.5, 0.75]);
        let r2 = residuals(&row(&[(0, 2.0)]), &[3], 5);
        assert_eq!(r2, vec![1.0]);
        assert!(residuals(&row(&[]), &[0, 1], 5).is_empty());
        let flat: Vec<(u32, f32)> = (0..5).map(|p| (p, 0.7)).collect();
        assert!(residuals(&row(&flat), &[2], 5).is_empty());
        // The fit over these rows: all = √((0.25 + 0.5625 + 1)/3), excluding zero-scored
        // patches = √((0.25 + 0.5625)/2).
        let all: Vec<f64> = [r1, r2].concat();
        let f = fit_sigma(&all).unwrap();
        assert!((f.sigma_all - ((0.25 + 0.5625 + 1.0) / 3.0f64).sqrt()).abs() < 1e-12);
        assert!((f.sigma_excluding_zero - ((0.25 + 0.5625) / 2.0f64).sqrt()).abs() < 1e-12);
        assert_eq!((f.n_all, f.n_nonzero), (3, 2));
    }

    #[test]
    fn half_normal_mle_with_and_without_zero_scores() {
        let f = fit_sigma(&[0.0, 0.3, 0.4, 1.0]).unwrap();
        assert!((f.sigma_all - ((0.09 + 0.16 + 1.0) / 4.0f64).sqrt()).abs() < 1e-12);
        assert!((f.sigma_excluding_zero - ((0.09 + 0.16) / 3.0f64).sqrt()).abs() < 1e-12);
        assert_eq!((f.n_all, f.n_nonzero), (4, 3));
        assert!(fit_sigma(&[]).is_none());
    }
}
