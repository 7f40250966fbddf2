//! # loci-bench
//!
//! `loci bench …`: benchmarks, one module each — `bearing` (the far-field expert per far
//! annotation), `filter` (one histogram-filter step),
//! `patches` (MSM patch scoring), `matcher` (the learned matcher), `views` (the VLM
//! extraction input), `ocr` (the OCR extractor), `wag` (the image expert), `serve` (a live
//! session's latency per message) and `step` (the whole per-panorama step at county scale, through `loci_run`'s composition and
//! `loci_eval`'s run loop). Each reports medians over repeats, as text or `--json`.
//!
//! Key design decision: **speed is measured here, never asserted in tests.** Every figure a
//! document quotes about speed comes from one of these commands, with its arguments.

mod bearing;
mod filter;
mod matcher;
mod ocr;
mod patches;
mod serve;
mod step;
mod views;
mod wag;

pub use bearing::BearingBenchArgs;
use clap::{Args, Subcommand};
pub use filter::FilterBenchArgs;
use loci_registry::RegistryError;
use loci_registry::error::BoxError;
pub use matcher::MatcherBenchArgs;
pub use ocr::OcrBenchArgs;
pub use patches::PatchBenchArgs;
pub use serve::ServeBenchArgs;
pub use step::StepBenchArgs;
pub use views::ViewsBenchArgs;
pub use wag::WagBenchArgs;

/// The benchmarks.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// Time one filter step: a non-integer shift in both axes, a Gaussian blur of σ = 1
    /// cell, adding a per-cell log-likelihood, log-sum-exp normalisation, and the mass
    /// within 100 m of a point.
    Filter(FilterBenchArgs),
    /// Time the MSM expert's patch scoring for one panorama from a given score matrix:
    /// uniqueness counts over the whole map, the sparse Hungarian step, aggregation and
    /// eq. 5 over all patches.
    Patches(PatchBenchArgs),
    /// Time the learned matcher: K annotations scored against B unique map bundles (tag
    /// sets drawn from the bundled Helsinki map, names varied to make B distinct bundles),
    /// cross features included; the one-time map-side preparation is reported separately.
    Matcher(MatcherBenchArgs),
    /// Time the extraction input: decoding a panorama, rendering the four pinhole views and
    /// encoding them as JPEG (what `loci extract` does per panorama before its request).
    Views(ViewsBenchArgs),
    /// Time the OCR extractor on one panorama, stage by stage: decoding, the four pinhole
    /// views, text detection (all views in one batch), orientation and recognition (batched);
    /// the one-time model loading is reported separately.
    Ocr(OcrBenchArgs),
    /// Time the WAG image expert for one panorama: cosine similarities against P patch
    /// embeddings of dimension D and eq. 6 (the encoder excluded).
    Wag(WagBenchArgs),
    /// Time the whole per-panorama step at county scale, stage by stage (extractor, each
    /// expert, fusion, patch → cell maximum, filter update, metrics, predict), on a composite
    /// of real maps (`loci map compose`'s default: Veluwe's 628 km² and 420k landmarks) or
    /// `--map`; setup, peak RSS and bytes per landmark, patch and cell reported separately.
    Step(Box<StepBenchArgs>),
    /// Time a live session (`loci serve`) per message kind — annotations (the MSM expert with
    /// the learned matcher, the filter update, the lost statistic, the estimate), odometry,
    /// estimate — p50/p95 along a random walk on `--map`.
    Serve(ServeBenchArgs),
    /// Time the far-field expert per far annotation on `--map`: matching it against the map's
    /// bundles, then the von Mises mixture over its candidates at every patch (the VLM
    /// simulator's far reports along random walks).
    Bearing(BearingBenchArgs),
}

/// The median of `v` (sorted in place); NaN for an empty slice.
pub(crate) fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Runs one benchmark and prints its report.
pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Filter(a) => filter::run(&a),
        BenchCommand::Patches(a) => patches::run(&a),
        BenchCommand::Matcher(a) => matcher::run(&a),
        BenchCommand::Views(a) => views::run(&a),
        BenchCommand::Ocr(a) => ocr::run(&a),
        BenchCommand::Wag(a) => wag::run(&a),
        BenchCommand::Step(a) => step::run(&a),
        BenchCommand::Serve(a) => serve::run(&a),
        BenchCommand::Bearing(a) => bearing::run(&a),
    }
}

/// The composite's targets (shared by `map compose` and `bench step`).
#[derive(Args, Clone, Debug)]
pub struct ComposeTargets {
    /// Target area of the extent, km² (Veluwe, the paper's largest environment: 628).
    #[arg(long, default_value_t = loci_eval::compose::ComposeOptions::default().target_km2)]
    pub target_km2: f64,
    /// Target number of landmarks (Veluwe: 420,000); a minimum, 0 for none.
    #[arg(long, default_value_t = loci_eval::compose::ComposeOptions::default().target_landmarks)]
    pub target_landmarks: usize,
    /// Target number of unique tag bundles (Veluwe: ≥ 120,000): more tiles of the source with
    /// the most named bundles per km² are added until it is reached; a minimum, 0 for none.
    #[arg(long, default_value_t = loci_eval::compose::ComposeOptions::default().target_bundles)]
    pub target_bundles: usize,
    /// The most landmarks the composite may have: a plan that needs more to reach the targets
    /// (e.g. 628 km² from 1.7 km² tiles: 3.4 million) is refused, naming the target that
    /// drives it.
    #[arg(long, default_value_t = loci_eval::compose::DEFAULT_MAX_LANDMARKS)]
    pub max_landmarks: usize,
}

impl ComposeTargets {
    /// The composition's options for these targets (the rest at their defaults).
    pub fn options(&self) -> loci_eval::compose::ComposeOptions {
        loci_eval::compose::ComposeOptions {
            target_km2: self.target_km2,
            target_landmarks: self.target_landmarks,
            target_bundles: self.target_bundles,
            max_landmarks: self.max_landmarks,
            ..Default::default()
        }
    }
}

/// Errors of a benchmark: bad arguments, or the failure of what it runs.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Arguments the benchmark refuses.
    #[error("{message}")]
    Invalid {
        /// What is wrong.
        message: String,
    },
    /// Setting up components (with what was being done).
    #[error(transparent)]
    Registry(#[from] RegistryError),
    /// Preparing or running the paths.
    #[error(transparent)]
    Run(#[from] loci_run::RunError),
    /// A component crate's own error.
    #[error(transparent)]
    Component(BoxError),
}

/// A refused argument.
pub(crate) fn invalid(message: String) -> BenchError {
    BenchError::Invalid { message }
}

/// A benchmark's result.
pub type Result<T, E = BenchError> = std::result::Result<T, E>;

/// Returns early with [`BenchError::Invalid`].
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::BenchError::Invalid { message: format!($($arg)*) })
    };
}
pub(crate) use bail;

loci_registry::boxed_errors!(
    BenchError::Component;
    std::io::Error,
    serde_json::Error,
    loci_core::MapFileError,
    loci_core::GridError,
    loci_core::FilterError,
    loci_core::ComponentError,
    loci_eval::EvalError,
    loci_osm::OsmError,
    loci_matcher_learned::model::ModelError,
    loci_extractor_ocr::OcrError,
    loci_extractor_ocr::extractor::ReadError,
    loci_extractor_vlm::pinhole::PanoramaError,
);
