//! The histogram filter's options as a configuration names them (Lua `filter = { type =
//! "histogram", … }`, the `--sigma-n-m-per-sqrt-m`/`--prior` flags): one serde type whose
//! doc comments are the documentation lines the registry, `loci plugin list` and the CLI's
//! help print.

use crate::{DEFAULT_MIN_BLUR_CELLS, HistogramFilter, HistogramOptions, Prior};
use loci_config::{DEFAULT_PRIOR_SIGMA_M, PriorChoice};
use loci_core::{CellGrid, ComponentError, FilterError, PointM};
use serde::{Deserialize, Serialize};

/// Options of `filter = { type = "histogram", … }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct HistogramConfig {
    /// Motion blur σ_n, m/√m (paper §Approach D: 0.141; the reference code 0.05).
    pub sigma_n_m_per_sqrt_m: f64,
    /// Initial belief: uniform (the paper) or start (Gaussian around each path's true
    /// start).
    pub prior: PriorChoice,
    /// σ of the start prior, metres (50).
    pub prior_sigma_m: f64,
    /// Blur below this many cells is skipped (the reference's 0.1).
    pub min_blur_cells: f64,
}

impl Default for HistogramConfig {
    fn default() -> Self {
        HistogramConfig {
            sigma_n_m_per_sqrt_m: crate::DEFAULT_SIGMA_N_M_PER_SQRT_M,
            prior: PriorChoice::Uniform,
            prior_sigma_m: DEFAULT_PRIOR_SIGMA_M,
            min_blur_cells: DEFAULT_MIN_BLUR_CELLS,
        }
    }
}

impl HistogramConfig {
    /// The filter of path `path_id` (whose true start is `start_m`, when known) over `grid`.
    ///
    /// # Errors
    /// `prior = start` without a start pose, or options the filter refuses.
    pub fn build(
        &self,
        grid: CellGrid,
        path_id: usize,
        start_m: Option<PointM>,
    ) -> Result<HistogramFilter, FilterError> {
        let opts = HistogramOptions {
            sigma_n_m_per_sqrt_m: self.sigma_n_m_per_sqrt_m,
            min_blur_cells: self.min_blur_cells,
        };
        let prior = match (self.prior, start_m) {
            (PriorChoice::Uniform, _) => Prior::Uniform,
            (PriorChoice::Start, Some(centre_m)) => Prior::Gaussian {
                centre_m,
                sigma_m: self.prior_sigma_m,
            },
            (PriorChoice::Start, None) => {
                return Err(FilterError::Component(ComponentError::new(
                    loci_config::DEFAULT_FILTER,
                    format!("prior = start, but path {path_id} came without its start pose"),
                )));
            }
        };
        HistogramFilter::new(grid, opts, prior)
    }
}
