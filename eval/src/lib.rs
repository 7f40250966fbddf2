//! # loci-eval
//!
//! Everything between a map and the paper's tables: the road graph ([`roads`]), evaluation
//! paths with noisy odometry and their file format ([`paths`]), the per-step run loop over
//! many paths in parallel ([`runner`]), and the metrics with their CSV/JSON/SVG outputs
//! ([`metrics`]).
//!
//! Key design decision: **paths carry their own noisy odometry**. Noise is drawn once, when
//! the path set is made, from a stream seeded per path; every method evaluated on a path
//! file sees exactly the same odometry, so differences between methods are never noise.

pub mod compose;
pub mod error;
pub mod fusion;
pub mod localizer;
pub mod metrics;
pub mod observers;
pub mod paired;
pub mod paths;
pub mod plot;
pub mod roads;
pub mod runner;
pub mod share;
pub mod timing;

pub use error::EvalError;
pub use localizer::{LocalizeError, Localizer, ObserveExtras, Observed};
pub use metrics::{PathMetrics, StepRecord, Summary, summarize};
pub use paths::{EvalPath, PathSet, WalkOptions, WindowOptions};
pub use roads::RoadGraph;
pub use runner::{FilterFactory, FilterStart, Observers, TruthAccess, run_paths};
pub use timing::{STAGES, StageTimes, StepTiming};

#[cfg(test)]
mod tests;
