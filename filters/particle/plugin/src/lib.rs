//! # loci-plugin-particle
//!
//! The particle filter built as a plugin: `loci run … --filter plugin --filter-options
//! '{"library": "target/…/libloci_plugin_particle.so", "options": {"particles": 100000}}'`, or
//! by name from `LOCI_PLUGIN_PATH`. Options and their parsing live with the filter
//! (`loci_filter_particle::config`); each path's instance derives its seed from the path id
//! the host passes, so the plugin gives the built-in's steps exactly.

loci_plugin::export_filter!(
    loci_filter_particle::ParticleFilter,
    "particle-plugin",
    env!("CARGO_PKG_VERSION"),
    "Monte Carlo localization: particles, systematic resampling, the histogram filter's motion model"
);
