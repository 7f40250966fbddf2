//! # loci-matcher-learned
//!
//! The paper's distilled correspondence classifier (§Approach C; docs/method.md
//! "Correspondence classifier"): the model in candle ([`model`]), seeded CPU training
//! ([`train`]), saved models and the [`saved::LearnedMatcher`] ([`saved`]); the value encoders
//! behind one small trait ([`encoder`]) and the four cross features ([`features`]). Its data
//! side: the correspondence-pair format written by the VLM teacher ([`pairs`], owned by
//! `loci-core`) and the classification metrics ([`metrics`]). Pairs generated from any map
//! with the simulator's noise model come from `loci_extractor_sim::pairs` (the simulator
//! owns the noise model; a matcher never depends on an extractor).
//!
//! Key design decision: inference ([`fast`]) folds BatchNorm into the head, splits its first
//! layer by input block so the map side is computed once per map, and evaluates exactly only
//! the pairs whose score can reach the matching threshold — the rest are skipped by an exact
//! upper bound from a low-rank split of the map descriptors.

pub mod encoder;
pub mod fast;
pub mod features;
pub mod metrics;
pub mod model;
pub mod options;
/// The correspondence-pair file format (owned by `loci-core`, re-exported here).
pub use loci_core::pairs;
pub use options::LearnedOptions;
pub mod saved;
pub mod train;

#[cfg(test)]
mod testutil;
