//! # loci-matcher-learned
//!
//! The paper's distilled correspondence classifier (§Approach C; loci-facts.md
//! "Correspondence classifier"): the model in candle ([`model`]), seeded CPU training
//! ([`train`]), saved models and the [`saved::LearnedMatcher`] ([`saved`]). Its data side: the
//! correspondence-pair format written by the VLM teacher ([`pairs`]) and a generator that
//! makes pairs from any map with the simulator's noise model ([`generate`]), the value
//! encoders behind one small trait ([`encoder`]), the four cross features ([`features`]), and the classification metrics
//! ([`metrics`]).

pub mod encoder;
pub mod features;
pub mod generate;
pub mod metrics;
pub mod model;
pub mod pairs;
pub mod saved;
pub mod train;

#[cfg(test)]
mod testutil;
