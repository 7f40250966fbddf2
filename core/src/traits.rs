//! The four core traits: [`Extractor`], [`Matcher`], [`Expert`] and [`Filter`].
//!
//! They are deliberately small and object-safe, `Send + Sync`, and speak only in plain data
//! (slices of `f32`, tag bundles, points in metres) so that the plugin ABI can mirror them
//! with `repr(C)` tables without changing their meaning.
//!
//! Data flow per panorama: `Extractor::extract` → annotations; `Matcher::score` → an
//! annotation × bundle score matrix; each `Expert::log_likelihood` → one log-likelihood per
//! overhead patch; the experts' patch log-likelihoods are summed (product of experts) and
//! mapped to cells by the maximum rule ([`crate::CellPatchMap::max_to_cells`]);
//! `Filter::update` consumes the cell log-likelihood; `Filter::predict` applies odometry.

use crate::error::{ComponentError, FilterError};
use crate::frame::{PointM, VectorM};
use crate::tags::TagBundle;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// How sure an extractor is of an annotation (the VLM schema's `high|medium|low`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Confidence {
    /// High confidence.
    High,
    /// Medium confidence.
    Medium,
    /// Low confidence.
    Low,
}

/// Where an annotated landmark stands relative to the observer (the annotation JSONL's
/// `range`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SightRange {
    /// Within the observer's overhead patch — the paper's assumption, and what the MSM
    /// expert consumes.
    #[default]
    Near,
    /// Seen from afar (a tower, a peak, a church spire beyond the patch), usually at a
    /// known bearing: what the far-field (`bearing`) expert consumes; the MSM expert ignores it.
    Far,
}

/// One landmark seen in a panorama, in the map's tag language.
///
/// Invariant: `bearing_deg`, when present, is finite and in [0, 360) ([`Annotation::far`]
/// and every reader normalise it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Annotation {
    /// Pruned tags (same vocabulary as the map).
    pub tags: TagBundle,
    /// The extractor's confidence, when it gives one.
    pub confidence: Option<Confidence>,
    /// Azimuth at which the landmark is seen, degrees clockwise from north in [0, 360), when
    /// the extractor knows it (the panorama is north-aligned).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bearing_deg: Option<f32>,
    /// Near (in the observer's patch) or far.
    #[serde(default)]
    pub range: SightRange,
}

impl Annotation {
    /// A near annotation without a bearing (what the paper's extraction gives).
    pub fn near(tags: TagBundle, confidence: Option<Confidence>) -> Annotation {
        Annotation {
            tags,
            confidence,
            bearing_deg: None,
            range: SightRange::Near,
        }
    }

    /// A far annotation seen at `bearing_deg` (normalised to [0, 360)); `None` when the
    /// bearing is not finite.
    pub fn far(
        tags: TagBundle,
        confidence: Option<Confidence>,
        bearing_deg: f64,
    ) -> Option<Annotation> {
        Some(Annotation {
            tags,
            confidence,
            bearing_deg: Some(normalize_bearing_deg(bearing_deg)?),
            range: SightRange::Far,
        })
    }

    /// Whether the MSM expert uses it (a near annotation).
    pub fn is_near(&self) -> bool {
        self.range == SightRange::Near
    }
}

/// `bearing_deg` wrapped to [0, 360) as `f32`; `None` when it is not finite.
pub fn normalize_bearing_deg(bearing_deg: f64) -> Option<f32> {
    if !bearing_deg.is_finite() {
        return None;
    }
    let b = bearing_deg.rem_euclid(360.0) as f32;
    // Rounding to f32 can give exactly 360 for values just below it.
    Some(if b >= 360.0 { 0.0 } else { b })
}

/// One panorama handed to an [`Extractor`] or an [`Expert`].
///
/// Invariant (the truth gate): `true_position_m` is `Some` only in the copy handed to a
/// component its registration declares a simulator (built-in: the VLM simulator, `wag-sim`,
/// `oracle`; a plugin only by its manifest). The evaluation loop builds that copy; every
/// other component — real extractors, the MSM and WAG experts, plugins that do not declare
/// themselves simulators, fusion rules — receives the id and the picture alone, so no
/// ground truth (neither the true pose nor a recorded GPS fix) can reach a method.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Panorama {
    /// Stable identifier (file stem or dataset id).
    pub id: String,
    /// Path of the equirectangular image, when the run has pictures (`--panorama-dir`).
    pub image_path: Option<PathBuf>,
    /// True position in the map frame, for simulators only (see the type's invariant).
    pub true_position_m: Option<PointM>,
}

impl Panorama {
    /// The true position, for a simulator named `component`: an error naming the panorama and
    /// the component when there is none (a real panorama), so that a simulator can never run
    /// on real data.
    pub fn true_position_for(&self, component: &str) -> Result<PointM, ComponentError> {
        self.true_position_m.ok_or_else(|| {
            ComponentError::new(
                component,
                format!(
                    "panorama {:?} has no true position; `{component}` is a simulator and only runs on simulated paths",
                    self.id
                ),
            )
        })
    }
}

/// Checks that an expert's output buffer has one entry per patch it scores.
pub fn check_patch_output(
    component: &str,
    patch_ll: &[f32],
    patches: usize,
) -> Result<(), ComponentError> {
    if patch_ll.len() != patches {
        return Err(ComponentError::new(
            component,
            format!("output has {} patches, expected {patches}", patch_ll.len()),
        ));
    }
    Ok(())
}

/// Turns a panorama into landmark annotations.
pub trait Extractor: Send + Sync {
    /// Registry name, e.g. `"simulated"` or `"openai-chat"`.
    fn name(&self) -> &str;
    /// Annotations seen in `panorama`; an empty list is a valid answer.
    fn extract(&self, panorama: &Panorama) -> Result<Vec<Annotation>, ComponentError>;
    /// Whether its annotations were made by a simulator although this extractor itself sees
    /// no truth — a replay of `loci simulate`'s file. A run then reports its observations as
    /// simulated (`summary.json`'s `evaluation`). Default: false.
    fn replays_simulation(&self) -> bool {
        false
    }
}

/// Scores annotations against map tag bundles.
pub trait Matcher: Send + Sync {
    /// Registry name.
    fn name(&self) -> &str;
    /// Fills `scores` (row-major, `annotations.len() × bundles.len()`) with the probability
    /// in [0, 1] that annotation `i` and bundle `j` describe the same physical landmark.
    /// Errors when `scores` has the wrong length.
    fn score(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        scores: &mut [f32],
    ) -> Result<(), ComponentError>;

    /// Like [`Matcher::score`], for consumers that use only scores at or above `threshold`
    /// (the MSM expert): every entry whose score is ≥ `threshold` must be exact; an entry
    /// whose score is provably below it may be written as 0 instead. The default scores
    /// everything; a matcher that can skip provably low pairs (the learned one) overrides it.
    fn score_at_least(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        threshold: f32,
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        let _ = threshold;
        self.score(annotations, bundles, scores)
    }

    /// Whether row `i` of [`Matcher::score_at_least`]'s output is a function of annotation
    /// `i`, the bundles and the threshold alone — bit for bit the same whatever other
    /// annotations share the call and whenever it is made. A consumer may then keep rows and
    /// reuse them for a later panorama with an identical annotation (the MSM expert does).
    /// The default is `false` (no promise: a matcher behind a plugin or a batched network may
    /// depend on its batch); a matcher that returns `true` must keep the promise (tested for
    /// the built-in ones).
    fn rows_are_independent(&self) -> bool {
        false
    }
}

/// Checks the length of a [`Matcher::score`] buffer: `annotations × bundles` entries, or an
/// error naming the matcher.
pub fn check_scores_len(
    matcher: &str,
    annotations: usize,
    bundles: usize,
    scores: &[f32],
) -> Result<(), ComponentError> {
    if scores.len() != annotations * bundles {
        return Err(ComponentError::new(
            matcher,
            format!(
                "score buffer has {} entries, expected {annotations} × {bundles}",
                scores.len()
            ),
        ));
    }
    Ok(())
}

/// The annotations of an earlier panorama of the same path, for experts that look back (the
/// MSM expert's vetting).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PastPanorama {
    /// Distance travelled since it was taken, metres: the sum of the odometry's lengths (the
    /// robot's own measurement, never the truth).
    pub metres_ago: f64,
    /// Its annotations.
    pub annotations: Vec<Annotation>,
}

/// How far back a run keeps past panoramas for [`Observation::history`], metres.
pub const HISTORY_M: f64 = 200.0;

/// What an expert observed for one panorama.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// The panorama.
    pub panorama: &'a Panorama,
    /// Its annotations (empty when no extractor runs).
    pub annotations: &'a [Annotation],
    /// The earlier panoramas of the same path within [`HISTORY_M`] travelled, most recent
    /// first (empty for a caller that keeps none).
    pub history: &'a [PastPanorama],
}

/// Whether an expert's output carries information.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Evidence {
    /// The log-likelihood buffer was filled.
    Informative,
    /// The expert has nothing to say for this panorama (e.g. every patch scored 0); the
    /// buffer content is unspecified and must be ignored (treated as uniform).
    Uninformative,
}

/// One annotation–bundle correspondence an expert used (for logging and inspection).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BundleMatch {
    /// Index into the observation's annotations.
    pub annotation: usize,
    /// Index into [`crate::LandmarkMap::bundles`].
    pub bundle: u32,
    /// The matcher's score, in [0, 1].
    pub score: f32,
}

/// An observation model over overhead patches (one term of the product of experts).
pub trait Expert: Send + Sync {
    /// Registry name, e.g. `"msm"` or `"wag"`.
    fn name(&self) -> &str;
    /// A one-line description for logs and summaries (default: the name), e.g.
    /// `"msm(tag-similarity)"`.
    fn describe(&self) -> String {
        self.name().to_owned()
    }
    /// Number of patches this expert scores (the patch grid it was built for).
    fn patches(&self) -> usize;
    /// Writes the log-likelihood of `observation` at every patch into `patch_ll`
    /// (length [`Expert::patches`]); values are finite or −∞, defined up to a constant.
    fn log_likelihood(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError>;
    /// [`Expert::log_likelihood`] that also appends to `matches` the map bundles the
    /// observation's annotations matched, best first — what a viewer draws next to the
    /// annotations. The run calls it instead of `log_likelihood` only when a step logger is
    /// attached. Experts that match annotations (the MSM expert) override it so that one
    /// scoring pass gives both; the default adds no matches.
    fn observe(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
        matches: &mut Vec<BundleMatch>,
    ) -> Result<Evidence, ComponentError> {
        let _ = matches;
        self.log_likelihood(observation, patch_ll)
    }
}

/// Point estimates of a belief, metres in the map frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Probability-weighted mean (used for the final-error metric).
    pub mean_m: PointM,
    /// Centre of the most probable cell.
    pub mode_m: PointM,
}

/// A recursive Bayes filter over the map's [`crate::CellGrid`].
///
/// Invariant: between calls the belief is normalised (total mass 1 over the grid).
pub trait Filter: Send + Sync {
    /// Registry name, e.g. `"histogram"`.
    fn name(&self) -> &str;
    /// Motion update by the odometry displacement `odometry_m` (metres, east/north).
    /// Mass moved off the grid is lost and the rest renormalised; errors when none remains.
    fn predict(&mut self, odometry_m: VectorM) -> Result<(), FilterError>;
    /// Observation update with one log-likelihood per cell of the grid (finite or −∞,
    /// defined up to a constant). Errors on a NaN/+∞ value, a length mismatch, or when the
    /// likelihood is −∞ wherever the belief has mass.
    fn update(&mut self, cell_ll: &[f32]) -> Result<(), FilterError>;
    /// Mean and mode of the belief. Errors (a plugin's failure) stop the run; they never
    /// become numbers.
    fn estimate(&self) -> Result<Estimate, FilterError>;
    /// Probability mass of cells whose centre lies within `radius_m` of `point_m`, in
    /// [0, 1]; errors as for [`Filter::estimate`].
    fn mass_within(&self, point_m: PointM, radius_m: f64) -> Result<f64, FilterError>;
    /// [`Filter::mass_within`] for each of `radii_m` into `out` (over the common length);
    /// a filter that can take them in one pass overrides it (the particle filter), with
    /// each value what `mass_within` gives.
    fn masses_within(
        &self,
        point_m: PointM,
        radii_m: &[f64],
        out: &mut [f64],
    ) -> Result<(), FilterError> {
        for (o, &r) in out.iter_mut().zip(radii_m) {
            *o = self.mass_within(point_m, r)?;
        }
        Ok(())
    }
    /// The belief as one log-probability per cell (row-major over the grid) written into
    /// `out`, for logging and plots; `false` (the default) when the filter has none to give.
    fn log_belief(&self, out: &mut Vec<f32>) -> bool {
        let _ = out;
        false
    }
    /// Replaces the belief with `log_p`, one log-probability (up to a constant; −∞ allowed)
    /// per cell, row-major — a live localizer's reset to a region or a given belief. Errors
    /// as [`Filter::update`] does; the default says the filter cannot.
    fn set_log_belief(&mut self, log_p: &[f32]) -> Result<(), FilterError> {
        let _ = log_p;
        Err(FilterError::Component(ComponentError::new(
            self.name(),
            "this filter cannot be given a belief",
        )))
    }
    /// The filter's whole state as bytes, for a checkpoint: a filter built from the same
    /// configuration and given them by [`Filter::restore_state`] continues bit for bit as
    /// this one would. `None` (the default): the filter cannot be checkpointed.
    fn save_state(&self) -> Option<Vec<u8>> {
        None
    }
    /// Restores what [`Filter::save_state`] gave (errors on bytes of another filter, grid or
    /// format, naming what differs).
    fn restore_state(&mut self, state: &[u8]) -> Result<(), FilterError> {
        let _ = state;
        Err(FilterError::Component(ComponentError::new(
            self.name(),
            "this filter cannot be restored from a checkpoint",
        )))
    }
}
