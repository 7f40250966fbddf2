//! The built-in filters: histogram and particle — their options, flags and constructors.

use super::names;
use super::plugin_ref::{FilterKind, register_plugin_ref};
use crate::error::{Result, bail};
use crate::{Built, ComponentOptions, FilterStart, Registry, Spec};
use loci_core::{Filter, FilterError};
use loci_filter_histogram::{HistogramFilter, HistogramOptions, Prior};
use loci_filter_particle::ParticleConfig;
use loci_plugin::abi::Kind;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Registers every built-in filter.
pub(super) fn register(r: &mut Registry) {
    histogram(r);
    particle(r);
    plugin_ref(r);
}

/// The histogram filter.
fn histogram(r: &mut Registry) {
    r.register::<HistogramFilterOptions, _>(
        Spec {
            kind: Kind::Filter,
            name: loci_config::DEFAULT_FILTER,
            summary: "histogram Bayes filter over the cell grid",
            needs_annotations: false,
            simulator: false,
        },
        |o, ctx| Ok(Built::Filter(histogram_filter(&o, *ctx.grid))),
    );
}

/// The particle filter.
fn particle(r: &mut Registry) {
    r.register::<ParticleFilterOptions, _>(
        Spec {
            kind: Kind::Filter,
            name: names::PARTICLE,
            summary: "Monte Carlo localization: particles with the histogram filter's motion model and likelihood field",
            needs_annotations: false,
            simulator: false,
        },
        |o, ctx| Ok(Built::Filter(particle_filter(&o.0, *ctx.grid)?)),
    );
}

/// The `plugin` component of this kind.
fn plugin_ref(r: &mut Registry) {
    register_plugin_ref::<FilterKind>(r, "a filter plugin given by library path or name");
}

/// The initial belief.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PriorChoice {
    /// Uniform over the whole grid (the paper's setting).
    #[default]
    Uniform,
    /// Gaussian around each path's true start (tracking studies).
    Start,
}

/// Options of the histogram filter.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HistogramFilterOptions {
    /// Motion blur σ_n, m/√m.
    pub sigma_n_m_per_sqrt_m: f64,
    /// Initial belief.
    pub prior: PriorChoice,
    /// σ of the start prior, metres.
    pub prior_sigma_m: f64,
    /// Blur below this many cells is skipped.
    pub min_blur_cells: f64,
}

impl Default for HistogramFilterOptions {
    fn default() -> Self {
        let d = HistogramOptions::default();
        HistogramFilterOptions {
            sigma_n_m_per_sqrt_m: d.sigma_n_m_per_sqrt_m,
            prior: PriorChoice::Uniform,
            prior_sigma_m: loci_filter_histogram::DEFAULT_PRIOR_SIGMA_M,
            min_blur_cells: d.min_blur_cells,
        }
    }
}

impl ComponentOptions for HistogramFilterOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        (
            "sigma_n_m_per_sqrt_m",
            "motion blur σ_n, m/√m (paper §Approach D: 0.141; the reference code 0.05)",
        ),
        (
            "prior",
            "initial belief: uniform (the paper) or start (Gaussian around each path's true start)",
        ),
        ("prior_sigma_m", "σ of the start prior, metres (50)"),
        (
            "min_blur_cells",
            "blur below this many cells is skipped (the reference's 0.1)",
        ),
    ];
}

/// One histogram filter per path for `o` over `grid`.
pub fn histogram_filter(
    o: &HistogramFilterOptions,
    grid: loci_core::CellGrid,
) -> crate::FilterMaker {
    let opts = HistogramOptions {
        sigma_n_m_per_sqrt_m: o.sigma_n_m_per_sqrt_m,
        min_blur_cells: o.min_blur_cells,
    };
    let (prior, prior_sigma_m) = (o.prior, o.prior_sigma_m);
    Arc::new(
        move |p: &FilterStart| -> Result<Box<dyn Filter>, FilterError> {
            let prior = match (prior, p.start_m) {
                (PriorChoice::Uniform, _) => Prior::Uniform,
                (PriorChoice::Start, Some(centre_m)) => Prior::Gaussian {
                    centre_m,
                    sigma_m: prior_sigma_m,
                },
                (PriorChoice::Start, None) => {
                    return Err(FilterError::Component(loci_core::ComponentError::new(
                        loci_config::DEFAULT_FILTER,
                        format!(
                            "prior = start, but path {} came without its start pose",
                            p.path_id
                        ),
                    )));
                }
            };
            Ok(Box::new(HistogramFilter::new(grid, opts, prior)?))
        },
    )
}

/// Options of the particle filter (`loci_filter_particle::ParticleConfig`, shared with its
/// plugin).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ParticleFilterOptions(pub ParticleConfig);

impl ComponentOptions for ParticleFilterOptions {
    const DOCS: &'static [(&'static str, &'static str)] = loci_filter_particle::config::OPTION_DOCS;
}

/// One particle filter per path (seeded from the path id), after checking that the
/// particles of every path in flight fit in memory.
pub fn particle_filter(
    o: &ParticleConfig,
    grid: loci_core::CellGrid,
) -> Result<crate::FilterMaker> {
    if o.particles == 0 || o.particles > loci_filter_particle::MAX_PARTICLES {
        bail!(
            "filter.particles = {}: must be between 1 and {}",
            o.particles,
            loci_filter_particle::MAX_PARTICLES
        );
    }
    let in_flight = rayon::current_num_threads().max(1) as f64;
    let need = loci_filter_particle::bytes_for(o.particles, grid.len()) as f64 * in_flight;
    if let Some(avail) = crate::footprint::available_bytes()
        && need > 0.8 * avail
    {
        bail!(
            "filter.particles = {}: {} paths in flight need about {:.1} GB for their particles ({:.0} bytes per particle, {} cells), but {:.1} GB are available; use fewer particles or fewer threads (RAYON_NUM_THREADS)",
            o.particles,
            in_flight,
            need / 1e9,
            loci_filter_particle::bytes_for(o.particles, 0) as f64 / o.particles as f64,
            grid.len(),
            avail / 1e9
        );
    }
    let o = o.clone();
    // Options are checked once now, on a one-particle filter, so bad values fail before the
    // run starts.
    loci_filter_particle::ParticleConfig {
        particles: 1,
        prior: loci_filter_particle::config::PriorChoice::Uniform,
        ..o.clone()
    }
    .build(grid, 0, None)?;
    Ok(Arc::new(
        move |p: &FilterStart| -> Result<Box<dyn Filter>, FilterError> {
            Ok(Box::new(o.build(grid, p.path_id, p.start_m)?))
        },
    ))
}
