//! `loci bench …`: benchmarks, one module each — `filter` (one histogram-filter step),
//! `patches` (MSM patch scoring), `matcher` (the learned matcher), `views` (the VLM
//! extraction input), `ocr` (the OCR extractor), `wag` (the image expert). Each reports medians over repeats, as text or `--json`.

mod filter;
mod matcher;
mod ocr;
mod patches;
mod step;
mod views;
mod wag;

use anyhow::Result;
use clap::Subcommand;
pub use filter::FilterBenchArgs;
pub use matcher::MatcherBenchArgs;
pub use ocr::OcrBenchArgs;
pub use patches::PatchBenchArgs;
pub use step::StepBenchArgs;
pub use views::ViewsBenchArgs;
pub use wag::WagBenchArgs;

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

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Filter(a) => filter::run(&a),
        BenchCommand::Patches(a) => patches::run(&a),
        BenchCommand::Matcher(a) => matcher::run(&a),
        BenchCommand::Views(a) => views::run(&a),
        BenchCommand::Ocr(a) => ocr::run(&a),
        BenchCommand::Wag(a) => wag::run(&a),
        BenchCommand::Step(a) => step::run(&a),
    }
}
