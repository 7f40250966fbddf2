//! The particle filter's options as a configuration names them (Lua `filter = { type =
//! "particle", … }`, `--filter particle` flags, the plugin's options): one serde type, used
//! by the registry and by the plugin, so both build the same filter for the same options.

use crate::{ParticleFilter, ParticleOptions, Prior};
use loci_config::{DEFAULT_PRIOR_SIGMA_M, PriorChoice};
use loci_core::{CellGrid, FilterError, PointM};
use serde::{Deserialize, Serialize};

/// Options of `filter = { type = "particle", … }`; each field's doc comment is its
/// documentation line (`loci plugin list`, the plugin's schema).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ParticleConfig {
    /// Number of particles N (100000; memory ≈ 60 bytes per particle per path in flight).
    pub particles: usize,
    /// Motion noise σ_n per axis, m/√m (paper §Approach D: 0.141, as the histogram filter).
    pub sigma_n_m_per_sqrt_m: f64,
    /// Initial belief: uniform over the grid (the paper) or start (Gaussian around each
    /// path's true start).
    pub prior: PriorChoice,
    /// σ of the start prior, metres (50).
    pub prior_sigma_m: f64,
    /// Systematic resampling when the effective sample size < this × N (0.5).
    pub resample_ess_fraction: f64,
    /// Roughening K: resampled particles jittered by K·extent·N^(-1/2) per axis (0 = off).
    pub roughening_k: f64,
    /// Share of particles re-drawn uniformly over the grid at each resampling, for recovery
    /// from a wrong mode (0 = off).
    pub uniform_fraction: f64,
    /// Seed of every draw; path p uses a stream derived from (seed, p) (0).
    pub seed: u64,
}

impl Default for ParticleConfig {
    fn default() -> Self {
        let d = ParticleOptions::default();
        ParticleConfig {
            particles: d.particles,
            sigma_n_m_per_sqrt_m: d.sigma_n_m_per_sqrt_m,
            prior: PriorChoice::Uniform,
            prior_sigma_m: DEFAULT_PRIOR_SIGMA_M,
            resample_ess_fraction: d.resample_ess_fraction,
            roughening_k: d.roughening_k,
            uniform_fraction: d.uniform_fraction,
            seed: d.seed,
        }
    }
}

/// The seed of path `path_id`'s filter: a SplitMix64 mix of both, so paths get independent
/// streams and a path's result does not depend on which other paths run.
pub fn path_seed(seed: u64, path_id: usize) -> u64 {
    crate::mix(seed ^ crate::mix(path_id as u64 ^ 0xA076_1D64_78BD_642F))
}

impl ParticleConfig {
    /// The filter of path `path_id` (whose true start is `start_m`) over `grid`.
    pub fn build(
        &self,
        grid: CellGrid,
        path_id: usize,
        start_m: Option<PointM>,
    ) -> Result<ParticleFilter, FilterError> {
        let opts = ParticleOptions {
            particles: self.particles,
            sigma_n_m_per_sqrt_m: self.sigma_n_m_per_sqrt_m,
            resample_ess_fraction: self.resample_ess_fraction,
            roughening_k: self.roughening_k,
            uniform_fraction: self.uniform_fraction,
            seed: path_seed(self.seed, path_id),
        };
        let prior = match (self.prior, start_m) {
            (PriorChoice::Uniform, _) => Prior::Uniform,
            (PriorChoice::Start, Some(c)) => Prior::Gaussian {
                centre_m: c,
                sigma_m: self.prior_sigma_m,
            },
            (PriorChoice::Start, None) => {
                return Err(FilterError::BadParameter {
                    name: "prior",
                    value: 0.0,
                    why: "the start prior needs the path's start, which this context does not give",
                });
            }
        };
        ParticleFilter::new(grid, opts, prior)
    }
}

/// The plugin face: `export_filter!(ParticleFilter, "particle", …)` in `loci-plugin-particle`.
impl loci_plugin::Configure for ParticleFilter {
    fn options_schema() -> Result<String, String> {
        loci_plugin::options_schema::<ParticleConfig>()
    }

    fn configure(config: &loci_plugin::PluginConfig) -> Result<Self, String> {
        let o: ParticleConfig = config.options()?;
        let grid = config.context.cell_grid()?;
        let start = config.context.path_start_m.map(|[x, y]| PointM::new(x, y));
        o.build(grid, config.context.path_id.unwrap_or(0), start)
            .map_err(|e| e.to_string())
    }
}
