//! The built-in filters: histogram and particle — their options, flags and constructors.

use super::names;
use super::plugin_ref::{FilterKind, register_plugin_ref};
use crate::error::{Result, bail};
use crate::{Built, ComponentOptions, FilterStart, Registry, Spec};
use loci_core::{Filter, FilterError};
use loci_filter_histogram::HistogramConfig;
use loci_filter_particle::ParticleConfig;
use loci_plugin::abi::Kind;
use std::sync::Arc;

/// Registers every built-in filter.
pub(super) fn register(r: &mut Registry) {
    histogram(r);
    particle(r);
    plugin_ref(r);
}

/// The histogram filter.
fn histogram(r: &mut Registry) {
    r.register::<HistogramConfig, _>(
        Spec {
            kind: Kind::Filter,
            name: loci_config::DEFAULT_FILTER,
            summary: "histogram Bayes filter over the cell grid",
            needs_annotations: false,
            simulator: false,
        },
        |o, ctx| Ok(Built::Filter(histogram_filter(&o, *ctx.grid)?)),
    );
}

/// The particle filter.
fn particle(r: &mut Registry) {
    r.register::<ParticleConfig, _>(
        Spec {
            kind: Kind::Filter,
            name: names::PARTICLE,
            summary: "Monte Carlo localization: particles with the histogram filter's motion model and likelihood field",
            needs_annotations: false,
            simulator: false,
        },
        |o, ctx| Ok(Built::Filter(particle_filter(&o, *ctx.grid)?)),
    );
}

/// The `plugin` component of this kind.
fn plugin_ref(r: &mut Registry) {
    register_plugin_ref::<FilterKind>(r, "a filter plugin given by library path or name");
}

impl ComponentOptions for HistogramConfig {}

/// One histogram filter per path for `o` over `grid`.
pub fn histogram_filter(
    o: &HistogramConfig,
    grid: loci_core::CellGrid,
) -> Result<crate::SharedFilterFactory> {
    // Three f32 planes of the grid (belief and two scratch planes) and a row-chunk plane
    // per filter, one filter per path in flight.
    let in_flight = rayon::current_num_threads().max(1) as f64;
    loci_core::memory::check(
        &format!(
            "the histogram filter over {} cells × {in_flight} paths in flight",
            grid.len()
        ),
        grid.len() as f64 * 16.0 * in_flight,
        "choose a larger grid.cell_size_m or fewer threads (RAYON_NUM_THREADS)",
    )?;
    let o = o.clone();
    Ok(Arc::new(
        move |p: &FilterStart| -> Result<Box<dyn Filter>, FilterError> {
            Ok(Box::new(o.build(grid, p.path_id, p.start_m)?))
        },
    ))
}

impl ComponentOptions for ParticleConfig {}

/// One particle filter per path (seeded from the path id), after checking that the
/// particles of every path in flight fit in memory.
pub fn particle_filter(
    o: &ParticleConfig,
    grid: loci_core::CellGrid,
) -> Result<crate::SharedFilterFactory> {
    if o.particles == 0 || o.particles > loci_filter_particle::MAX_PARTICLES {
        bail!(
            "filter.particles = {}: must be between 1 and {}",
            o.particles,
            loci_filter_particle::MAX_PARTICLES
        );
    }
    let in_flight = rayon::current_num_threads().max(1) as f64;
    let per_filter = loci_filter_particle::bytes_for(o.particles, grid.len()) as f64;
    loci_core::memory::check(
        &format!(
            "filter.particles = {}: {in_flight} paths in flight ({:.0} bytes per particle, {} cells)",
            o.particles,
            loci_filter_particle::bytes_for(o.particles, 0) as f64 / o.particles as f64,
            grid.len()
        ),
        per_filter * in_flight,
        "use fewer particles or fewer threads (RAYON_NUM_THREADS)",
    )?;
    let o = o.clone();
    // Options are checked once now, on a one-particle filter, so bad values fail before the
    // run starts.
    loci_filter_particle::ParticleConfig {
        particles: 1,
        prior: loci_config::PriorChoice::Uniform,
        ..o.clone()
    }
    .build(grid, 0, None)?;
    Ok(Arc::new(
        move |p: &FilterStart| -> Result<Box<dyn Filter>, FilterError> {
            Ok(Box::new(o.build(grid, p.path_id, p.start_m)?))
        },
    ))
}
