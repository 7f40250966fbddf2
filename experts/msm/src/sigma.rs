//! σ fitting for Gaussian score likelihoods (paper §Approach Details): the half-normal
//! maximum-likelihood estimate σ = √(mean r²) over labelled observations, where r is the
//! residual of the true patch — for the MSM expert r = 1 − s_true / max_q s_q.
//!
//! The fitted σ is used as-is in eq. 5, log p = −r² / σ², as the paper and the reference
//! do (a half-normal density would have 2σ² in the denominator).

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_normal_mle_with_and_without_zero_scores() {
        let f = fit_sigma(&[0.0, 0.3, 0.4, 1.0]).unwrap();
        assert!((f.sigma_all - ((0.09 + 0.16 + 1.0) / 4.0f64).sqrt()).abs() < 1e-12);
        assert!((f.sigma_excluding_zero - ((0.09 + 0.16) / 3.0f64).sqrt()).abs() < 1e-12);
        assert_eq!((f.n_all, f.n_nonzero), (4, 3));
        assert!(fit_sigma(&[]).is_none());
    }
}
