//! # loci-expert-msm
//!
//! The LOCI metric-semantic-map expert (paper §Approach C–D; docs/method.md "From scores to a
//! likelihood"). For one panorama:
//!
//! 0. only its near annotations count (`range: near`, the default: the paper assumes what a
//!    panorama shows stands in the observer's patch); far ones belong to the `bearing` expert;
//! 1. a [`Matcher`] scores every annotation against every unique tag bundle of the map
//!    (matrix C, annotations × bundles);
//! 2. each annotation gets the uniqueness weight 1 / log2(1 + max(1, N_i)), N_i the number of
//!    map landmarks (over the whole map) whose score with it is at or above the threshold;
//! 3. per patch, annotations are assigned to the patch's landmarks by maximum-weight
//!    assignment with one dummy column per annotation at the threshold ([`assign`]); kept
//!    matches are aggregated (weighted sum by default; max or weighted log-odds);
//! 4. the patch log-likelihood is eq. 5 with the reference's ½: −½·(1 − s_p / max_q s_q)² /
//!    σ_l² (see [`log_likelihood`]; docs/fidelity.md row 1). If every patch scores 0 the
//!    expert is uninformative.
//!
//! Key design decision: **sparse evaluation**. A landmark below the threshold can never win
//! against an annotation's dummy, so only patches holding a landmark that scores at or above
//! the threshold with some annotation can score above 0. Those are found from the hits
//! (bundle → landmarks → patches) and solved; every other patch shares the value of a zero
//! score. [`dense_patch_scores`] solves every patch with its full sub-matrix and is the
//! reference the tests compare against.

pub mod assign;
pub mod options;
pub mod plugin;
pub mod rows;
pub mod vetting;

pub use vetting::Vetting;

pub use options::MsmExpertOptions;
pub mod sigma;

use assign::assign_with_dummies;
use loci_core::{
    BundleMatch, ComponentError, Csr, Evidence, Expert, LandmarkMap, Matcher, Observation,
    PatchGrid, PatchLandmarks, TagBundle,
};
use std::sync::Arc;

/// Registry name of the MSM expert.
pub const NAME: &str = loci_config::names::MSM;
/// Hungarian matching threshold (paper §Approach Details: 0.8; the reference code uses 0.3).
pub const DEFAULT_THRESHOLD: f32 = 0.8;
/// σ_l of eq. 5 (paper §Approach Details: fit on Seattle, excluding true patches that
/// scored 0; 0.7370 with them).
pub const DEFAULT_SIGMA_L: f64 = 0.4673;

/// How kept matches of a patch are combined into its score (configurations write `sum`,
/// `max`, `log-odds`).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum Aggregation {
    /// Σ w_i · C_ij (the paper's choice).
    #[default]
    Sum,
    /// max w_i · C_ij.
    Max,
    /// Σ w_i · max(0, logit C_ij).
    #[serde(rename = "log-odds")]
    WeightedLogOdds,
}

impl std::str::FromStr for Aggregation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sum" => Ok(Aggregation::Sum),
            "max" => Ok(Aggregation::Max),
            "log-odds" => Ok(Aggregation::WeightedLogOdds),
            _ => Err(format!(
                "unknown aggregation {s:?}; known: sum, max, log-odds"
            )),
        }
    }
}

/// Options of the MSM expert.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MsmOptions {
    /// Matching threshold in (0, 1].
    pub threshold: f32,
    /// σ_l of eq. 5.
    pub sigma_l: f64,
    /// Patch-score aggregation.
    pub aggregation: Aggregation,
    /// Down-weighting of annotations not seen again over the last metres ([`vetting`]; off
    /// by default).
    pub vetting: Vetting,
}

impl Default for MsmOptions {
    fn default() -> Self {
        MsmOptions {
            threshold: DEFAULT_THRESHOLD,
            sigma_l: DEFAULT_SIGMA_L,
            aggregation: Aggregation::Sum,
            vetting: Vetting::default(),
        }
    }
}

/// The map structure the expert needs, computed once.
///
/// Invariants: `landmark_bundle[l] < bundles`; the two CSRs are transposes of each other.
#[derive(Clone, Debug)]
pub struct MsmIndex {
    landmark_bundle: Vec<u32>,
    bundle_landmarks: Csr,
    /// Per bundle: its landmarks that lie in at least one patch (what N_i counts).
    bundle_in_patches: Vec<u32>,
    landmark_patches: Csr,
    patch_landmarks: Csr,
}

impl MsmIndex {
    /// From a map and its patch grid (exact landmark ↔ footprint intersection).
    pub fn from_map(map: &LandmarkMap, patches: &PatchGrid) -> MsmIndex {
        let members = PatchLandmarks::build(map, patches);
        let landmark_bundle = map.landmarks().iter().map(|l| l.bundle).collect();
        Self::from_parts(
            landmark_bundle,
            map.bundles().len(),
            members.by_patch,
            members.by_landmark,
        )
    }

    /// From explicit parts: each landmark's bundle index, the number of bundles, and the
    /// patch ↔ landmark lists (e.g. synthetic ones for benchmarks).
    pub fn from_parts(
        landmark_bundle: Vec<u32>,
        bundles: usize,
        patch_landmarks: Csr,
        landmark_patches: Csr,
    ) -> MsmIndex {
        let mut lists = vec![Vec::new(); bundles];
        for (l, &b) in landmark_bundle.iter().enumerate() {
            if let Some(v) = lists.get_mut(b as usize) {
                v.push(l as u32);
            }
        }
        let bundle_in_patches = lists
            .iter()
            .map(|ls| {
                ls.iter()
                    .filter(|&&l| !landmark_patches.get(l as usize).is_empty())
                    .count() as u32
            })
            .collect();
        MsmIndex {
            landmark_bundle,
            bundle_landmarks: Csr::from_lists(lists),
            bundle_in_patches,
            landmark_patches,
            patch_landmarks,
        }
    }

    /// Number of patches.
    pub fn patches(&self) -> usize {
        self.patch_landmarks.len()
    }

    /// Number of unique bundles.
    pub fn bundles(&self) -> usize {
        self.bundle_landmarks.len()
    }
}

/// Patch scores of one panorama: the patches that scored above 0 and their scores.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SparseScores {
    /// (patch, score > 0), ascending by patch.
    pub scores: Vec<(u32, f32)>,
    /// Uniqueness weight of each annotation.
    pub weights: Vec<f32>,
    /// N_i: map landmarks at or above the threshold for each annotation.
    pub matches_per_annotation: Vec<u32>,
}

impl SparseScores {
    /// The largest patch score (0 when none scored).
    pub fn max(&self) -> f32 {
        self.scores.iter().map(|s| s.1).fold(0.0, f32::max)
    }

    /// The score of `patch` (0 when it did not score).
    pub fn get(&self, patch: u32) -> f32 {
        self.scores
            .binary_search_by_key(&patch, |s| s.0)
            .map_or(0.0, |i| self.scores[i].1)
    }
}

fn aggregate(agg: Aggregation, acc: &mut f32, w: f32, c: f32) {
    match agg {
        Aggregation::Sum => *acc += w * c,
        Aggregation::Max => *acc = acc.max(w * c),
        Aggregation::WeightedLogOdds => {
            let c = c.min(1.0 - 1e-6);
            *acc += w * (c / (1.0 - c)).ln().max(0.0);
        }
    }
}

fn weight(n: u32) -> f32 {
    1.0 / (1.0 + n.max(1) as f32).log2()
}

/// Checks a score matrix: every entry finite and in [0, 1].
fn validate(matcher: &str, scores: &[f32], bundles: usize) -> Result<(), ComponentError> {
    if let Some(i) = scores.iter().position(|s| !(0.0..=1.0).contains(s)) {
        return Err(ComponentError::new(
            NAME,
            format!(
                "matcher `{matcher}` returned {} for annotation {} × bundle {}; scores must be in [0, 1]",
                scores[i],
                i / bundles.max(1),
                i % bundles.max(1)
            ),
        ));
    }
    Ok(())
}

/// For each annotation, the bundles scoring at or above `t`, from one pass over the K × B
/// matrix (blocks of 16 are skipped with one comparison of their maximum).
fn hits(scores: &[f32], k: usize, b: usize, t: f32) -> Vec<Vec<u32>> {
    (0..k)
        .map(|i| {
            let row = &scores[i * b..(i + 1) * b];
            let mut out = Vec::new();
            let blocks = row.chunks_exact(16);
            let tail = blocks.remainder();
            for (bi, c) in blocks.enumerate() {
                let m = c.iter().fold(0.0f32, |a, &v| if v > a { v } else { a });
                if m >= t {
                    out.extend(
                        c.iter()
                            .enumerate()
                            .filter(|(_, v)| **v >= t)
                            .map(|(j, _)| (bi * 16 + j) as u32),
                    );
                }
            }
            let base = b - tail.len();
            out.extend(
                tail.iter()
                    .enumerate()
                    .filter(|(_, v)| **v >= t)
                    .map(|(j, _)| (base + j) as u32),
            );
            out
        })
        .collect()
}

/// Uniqueness counts (N_i) and weights from the hits. N_i counts the map landmarks at or
/// above the threshold that lie in some patch — the reference's city-wide matrix has a
/// column per patched landmark, so landmarks only in the map's margin do not count.
fn uniqueness(index: &MsmIndex, hits: &[Vec<u32>]) -> (Vec<u32>, Vec<f32>) {
    let counts: Vec<u32> = hits
        .iter()
        .map(|h| {
            h.iter()
                .map(|&j| {
                    index
                        .bundle_in_patches
                        .get(j as usize)
                        .copied()
                        .unwrap_or(0)
                })
                .sum()
        })
        .collect();
    let weights = counts.iter().map(|&n| weight(n)).collect();
    (counts, weights)
}

/// One panorama's scoring problem: the K × B score matrix and what weights it.
struct Problem<'a> {
    scores: &'a [f32],
    bundles: usize,
    index: &'a MsmIndex,
    weights: &'a [f32],
    opts: &'a MsmOptions,
}

impl Problem<'_> {
    /// C(i, landmark).
    fn score(&self, i: usize, landmark: u32) -> f32 {
        self.scores[i * self.bundles + self.index.landmark_bundle[landmark as usize] as usize]
    }

    /// Solves one patch: `rows` annotations against `cols` landmarks; returns the
    /// aggregated score of the kept matches.
    fn solve(&self, rows: &[usize], cols: &[u32], buf: &mut Vec<f64>) -> f32 {
        buf.clear();
        for &i in rows {
            buf.extend(cols.iter().map(|&l| f64::from(self.score(i, l))));
        }
        let a = assign_with_dummies(buf, rows.len(), cols.len(), f64::from(self.opts.threshold));
        let mut acc = 0.0f32;
        for (r, c) in a.iter().enumerate() {
            if let Some(c) = c {
                aggregate(
                    self.opts.aggregation,
                    &mut acc,
                    self.weights[rows[r]],
                    buf[r * cols.len() + c] as f32,
                );
            }
        }
        acc
    }
}

/// Sparse patch scores from a K × B score matrix (see the crate docs).
pub fn sparse_patch_scores(
    index: &MsmIndex,
    scores: &[f32],
    k: usize,
    opts: &MsmOptions,
) -> SparseScores {
    sparse_patch_scores_weighted(index, scores, k, opts, None)
}

/// [`sparse_patch_scores`] with each annotation's uniqueness weight multiplied by its entry
/// of `factors` (the vetting factors; length `k`, else ignored).
pub fn sparse_patch_scores_weighted(
    index: &MsmIndex,
    scores: &[f32],
    k: usize,
    opts: &MsmOptions,
    factors: Option<&[f32]>,
) -> SparseScores {
    let b = index.bundles();
    let t = opts.threshold;
    let hits = hits(scores, k, b, t);
    let (counts, mut weights) = uniqueness(index, &hits);
    if let Some(f) = factors.filter(|f| f.len() == weights.len()) {
        for (w, f) in weights.iter_mut().zip(f) {
            *w *= f;
        }
    }
    // (patch, landmark) pairs of every hit landmark.
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    for h in &hits {
        for &j in h {
            for &l in index.bundle_landmarks.get(j as usize) {
                for &p in index.landmark_patches.get(l as usize) {
                    pairs.push((p, l));
                }
            }
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    let problem = Problem {
        scores,
        bundles: b,
        index,
        weights: &weights,
        opts,
    };
    let mut out_scores = Vec::new();
    let mut rows: Vec<usize> = Vec::with_capacity(k);
    let mut cols: Vec<u32> = Vec::new();
    let mut buf: Vec<f64> = Vec::new();
    for group in pairs.chunk_by(|a, b| a.0 == b.0) {
        let p = group[0].0;
        cols.clear();
        cols.extend(group.iter().map(|x| x.1));
        rows.clear();
        rows.extend((0..k).filter(|&i| cols.iter().any(|&l| problem.score(i, l) >= t)));
        let s = if let [i] = rows[..] {
            // One annotation: its best landmark, as the solver would choose.
            let best = cols
                .iter()
                .map(|&l| problem.score(i, l))
                .fold(0.0f32, f32::max);
            let mut acc = 0.0;
            aggregate(opts.aggregation, &mut acc, weights[i], best);
            acc
        } else {
            problem.solve(&rows, &cols, &mut buf)
        };
        if s > 0.0 {
            out_scores.push((p, s));
        }
    }
    SparseScores {
        scores: out_scores,
        weights,
        matches_per_annotation: counts,
    }
}

/// Dense reference: every patch with a landmark is solved with all its landmarks and all
/// annotations. O(patches); for tests and verification only.
pub fn dense_patch_scores(
    index: &MsmIndex,
    scores: &[f32],
    k: usize,
    opts: &MsmOptions,
) -> SparseScores {
    let b = index.bundles();
    let (counts, weights) = uniqueness(index, &hits(scores, k, b, opts.threshold));
    let problem = Problem {
        scores,
        bundles: b,
        index,
        weights: &weights,
        opts,
    };
    let rows: Vec<usize> = (0..k).collect();
    let mut buf = Vec::new();
    let out_scores = (0..index.patches())
        .filter_map(|p| {
            let cols = index.patch_landmarks.get(p);
            if cols.is_empty() {
                return None;
            }
            let s = problem.solve(&rows, cols, &mut buf);
            (s > 0.0).then_some((p as u32, s))
        })
        .collect();
    SparseScores {
        scores: out_scores,
        weights,
        matches_per_annotation: counts,
    }
}

/// The σ_l accepted (eq. 5): at 0.01 a score difference of 1 is 5000 nats, far beyond any
/// useful sharpness but still finite in `f32`; at 100 the likelihood is flat to 5·10⁻⁵ nats.
pub const SIGMA_L_RANGE: std::ops::RangeInclusive<f64> = 0.01..=100.0;

/// Writes eq. 5 for `scores` into `patch_ll` (length = patches): log p = −½·(r/σ_l)² with
/// r = 1 − s_p / max_q s_q — the reference's form, the Gaussian whose maximum-likelihood σ is
/// the half-normal fit of [`sigma::fit_sigma`] (the paper typesets it without the ½, which
/// would count every observation twice). Returns [`Evidence::Uninformative`] when no patch
/// scored.
pub fn log_likelihood(scores: &SparseScores, sigma_l: f64, patch_ll: &mut [f32]) -> Evidence {
    let max = scores.max();
    if max <= 0.0 {
        return Evidence::Uninformative;
    }
    let k = (0.5 / (sigma_l * sigma_l)) as f32;
    patch_ll.fill(-k);
    for &(p, s) in &scores.scores {
        if let Some(o) = patch_ll.get_mut(p as usize) {
            let r = 1.0 - s / max;
            *o = -r * r * k;
        }
    }
    Evidence::Informative
}

/// The MSM expert (see the crate docs).
pub struct MsmExpert {
    index: Arc<MsmIndex>,
    bundles: Arc<Vec<TagBundle>>,
    matcher: Arc<dyn Matcher>,
    opts: MsmOptions,
    /// Rows kept across panoramas, when the matcher's rows are independent ([`rows`]).
    rows: Option<rows::RowCache>,
}

impl MsmExpert {
    /// An expert for `map` over `patches`, scoring with `matcher`.
    pub fn new(
        map: &LandmarkMap,
        patches: &PatchGrid,
        matcher: Arc<dyn Matcher>,
        opts: MsmOptions,
    ) -> Result<MsmExpert, ComponentError> {
        Self::with_index(
            Arc::new(MsmIndex::from_map(map, patches)),
            Arc::new(map.bundles().to_vec()),
            matcher,
            opts,
        )
    }

    /// An expert from a precomputed index (share one index between experts).
    pub fn with_index(
        index: Arc<MsmIndex>,
        bundles: Arc<Vec<TagBundle>>,
        matcher: Arc<dyn Matcher>,
        opts: MsmOptions,
    ) -> Result<MsmExpert, ComponentError> {
        if !(opts.threshold > 0.0 && opts.threshold <= 1.0) {
            return Err(ComponentError::new(
                NAME,
                format!("threshold must be in (0, 1], got {}", opts.threshold),
            ));
        }
        if !SIGMA_L_RANGE.contains(&opts.sigma_l) {
            return Err(ComponentError::new(
                NAME,
                format!(
                    "sigma_l = {} is outside [{}, {}] (eq. 5 is −½·(r/σ_l)² with r in [0, 1]: a σ_l below the range overflows the likelihood, one above it makes it flat; the paper's is 0.4673)",
                    loci_core::error::number(opts.sigma_l),
                    SIGMA_L_RANGE.start(),
                    SIGMA_L_RANGE.end()
                ),
            ));
        }
        opts.vetting
            .validate()
            .map_err(|m| ComponentError::new(NAME, m))?;
        if opts.aggregation == Aggregation::WeightedLogOdds && opts.threshold < 0.5 {
            return Err(ComponentError::new(
                NAME,
                "log-odds aggregation needs threshold >= 0.5 (kept matches must have positive log-odds)",
            ));
        }
        if bundles.len() != index.bundles() {
            return Err(ComponentError::new(
                NAME,
                format!(
                    "index has {} bundles but {} were given",
                    index.bundles(),
                    bundles.len()
                ),
            ));
        }
        let rows = matcher.rows_are_independent().then(rows::RowCache::default);
        Ok(MsmExpert {
            index,
            bundles,
            matcher,
            opts,
            rows,
        })
    }

    /// The options.
    pub fn options(&self) -> &MsmOptions {
        &self.opts
    }

    /// The matcher's name.
    pub fn matcher_name(&self) -> &str {
        self.matcher.name()
    }

    /// Annotation rows served from kept rows and rows the matcher computed so far ([`rows`]);
    /// `None` when the matcher's rows are not independent (nothing is kept).
    pub fn kept_row_counts(&self) -> Option<(u64, u64)> {
        self.rows.as_ref().map(rows::RowCache::counts)
    }

    fn check_output(&self, patch_ll: &[f32]) -> Result<(), ComponentError> {
        if patch_ll.len() != self.index.patches() {
            return Err(ComponentError::new(
                NAME,
                format!(
                    "output has {} patches, expected {}",
                    patch_ll.len(),
                    self.index.patches()
                ),
            ));
        }
        Ok(())
    }

    /// Patch scores of an observation: its near annotations (the paper's: in the observer's
    /// patch); far annotations, seen beyond the patch, and empty bundles are skipped.
    pub fn patch_scores(
        &self,
        observation: &Observation<'_>,
    ) -> Result<SparseScores, ComponentError> {
        self.patch_scores_with(observation, None)
    }

    /// [`MsmExpert::patch_scores`], appending to `matches` (when given) every pair that
    /// scored at least the threshold, with the annotation's index in `observation`.
    fn patch_scores_with(
        &self,
        observation: &Observation<'_>,
        matches: Option<&mut Vec<BundleMatch>>,
    ) -> Result<SparseScores, ComponentError> {
        let kept: Vec<usize> = (0..observation.annotations.len())
            .filter(|&i| {
                let a = &observation.annotations[i];
                a.is_near() && !a.tags.is_empty()
            })
            .collect();
        let anns: Vec<TagBundle> = kept
            .iter()
            .map(|&i| observation.annotations[i].tags.clone())
            .collect();
        let b = self.bundles.len();
        if anns.is_empty() || b == 0 {
            return Ok(SparseScores::default());
        }
        let mut scores = vec![0.0f32; anns.len() * b];
        let check = |s: &[f32]| validate(self.matcher.name(), s, b);
        match &self.rows {
            Some(rows) => rows.fill(
                self.matcher.as_ref(),
                &anns,
                &self.bundles,
                self.opts.threshold,
                &mut scores,
                check,
            )?,
            None => {
                self.matcher.score_at_least(
                    &anns,
                    &self.bundles,
                    self.opts.threshold,
                    &mut scores,
                )?;
                check(&scores)?;
            }
        }
        if let Some(out) = matches {
            let start = out.len();
            for (r, &annotation) in kept.iter().enumerate() {
                for (j, &score) in scores[r * b..(r + 1) * b].iter().enumerate() {
                    if score >= self.opts.threshold {
                        out.push(BundleMatch {
                            annotation,
                            bundle: j as u32,
                            score,
                        });
                    }
                }
            }
            out[start..].sort_by(|x, y| y.score.total_cmp(&x.score));
        }
        let factors = self.opts.vetting.is_on().then(|| {
            let near: Vec<&loci_core::Annotation> =
                kept.iter().map(|&i| &observation.annotations[i]).collect();
            self.opts.vetting.factors(&near, observation.history)
        });
        Ok(sparse_patch_scores_weighted(
            &self.index,
            &scores,
            anns.len(),
            &self.opts,
            factors.as_deref(),
        ))
    }
}

impl Expert for MsmExpert {
    fn name(&self) -> &str {
        NAME
    }

    fn describe(&self) -> String {
        format!("{NAME}({})", self.matcher.name())
    }

    fn patches(&self) -> usize {
        self.index.patches()
    }

    fn log_likelihood(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        self.check_output(patch_ll)?;
        let scores = self.patch_scores(observation)?;
        Ok(log_likelihood(&scores, self.opts.sigma_l, patch_ll))
    }

    /// [`Expert::log_likelihood`] plus every pair scoring at least the matching threshold
    /// (best first, original annotation indices), from the same score matrix.
    fn observe(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
        matches: &mut Vec<BundleMatch>,
    ) -> Result<Evidence, ComponentError> {
        self.check_output(patch_ll)?;
        let scores = self.patch_scores_with(observation, Some(matches))?;
        Ok(log_likelihood(&scores, self.opts.sigma_l, patch_ll))
    }
}

#[cfg(test)]
mod tests;
