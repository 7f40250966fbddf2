//! # loci-expert-bearing
//!
//! The far-field expert (`bearing`; docs/far-field.md): landmarks a panorama shows beyond the
//! observer's patch, each seen at a bearing (`range: far`, `bearing_deg`), as a likelihood
//! over overhead patches.
//!
//! For one far annotation a seen at bearing θ, its candidates are the map landmarks of a
//! [`FarClass`] (towers, peaks, castles, spires, …) that the configured matcher scores at or
//! above `threshold` — at most `max_candidates`, the best first — with weights w_j ∝ score
//! (Σ w_j = 1). At a patch centre p, landmark j lies at bearing β_j(p) and distance d_j(p):
//!
//! ```text
//! p(θ | p) = ε / 2π  +  (1 − ε) · Σ_j w_j · [d_j(p) ≤ R_j] · VM(θ − β_j(p); κ)
//! VM(Δ; κ) = exp(κ · (cos Δ − 1)) / (2π · I0(κ) · e^(−κ))
//! ```
//!
//! ε (`floor`) is the probability that the annotation is none of the candidates (a
//! hallucination, a landmark the map lacks or the matcher misses): a uniform bearing. The
//! annotation is landmark j with probability (1 − ε)·w_j, and then seen at its bearing with
//! von Mises noise of concentration κ (`kappa`; κ ≈ 1/σ² for a bearing error of σ radians) —
//! but only from within its class's range R_j ([`FarClass::max_range_m`]): from farther away
//! it could not have been seen, so that term is 0 and p(θ | p) integrates to less than 1 over
//! θ (the rest is the chance of seeing no such landmark at all). The far annotations of a
//! panorama are independent: their log-densities add. κ and ε are fit by
//! `loci fit-sigma --expert bearing` (maximum likelihood at the true positions of simulated
//! or replayed panoramas).
//!
//! Key design decision: **a dense kernel, no search structure.** Every candidate is evaluated
//! at every patch centre in one branch-free, vectorised pass (cos Δ from a dot product and a
//! reciprocal square root, the range as a mask), in parallel over chunks of patches, so the
//! cost is (candidates × patches) multiply-adds with no per-patch branches; near annotations
//! are the MSM expert's and are ignored here.

pub mod options;

pub use options::BearingExpertOptions;

use loci_core::farfield::{FarClass, far_class};
use loci_core::fastmath::{fast_exp, fast_ln};
use loci_core::{
    Annotation, ComponentError, Evidence, Expert, LandmarkMap, Matcher, Observation, PatchGrid,
    SightRange, TagBundle,
};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::Arc;

/// Registry name of the far-field expert.
pub const NAME: &str = loci_config::names::BEARING;

/// Default von Mises concentration κ: a bearing error of σ ≈ 8° (κ = 1/σ², σ in radians) —
/// what the VLM simulator's far reports are fit to (`loci fit-sigma --expert bearing`,
/// docs/far-field.md "Fitting κ and the floor").
pub const DEFAULT_KAPPA: f64 = 50.0;
/// Default probability ε that a far annotation is none of its candidates (docs/far-field.md).
pub const DEFAULT_FLOOR: f64 = 0.3;
/// Default matcher score a candidate needs (the learned matcher's probability).
pub const DEFAULT_THRESHOLD: f32 = 0.5;
/// Default most candidates per annotation (the best-scoring).
pub const DEFAULT_MAX_CANDIDATES: usize = 32;
/// Largest `max_candidates` accepted (each costs one pass over the patches).
pub const MAX_CANDIDATES_LIMIT: usize = 4096;

/// Patch centres per parallel work item.
const CHUNK: usize = 4096;

/// The expert's numeric options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BearingOptions {
    /// Von Mises concentration κ of the bearing error, in (0, 10⁵].
    pub kappa: f64,
    /// Probability ε in (0, 1) that an annotation is none of its candidates.
    pub floor: f64,
    /// Score a candidate needs, in (0, 1].
    pub threshold: f32,
    /// Most candidates per annotation, 1..=[`MAX_CANDIDATES_LIMIT`].
    pub max_candidates: usize,
}

impl Default for BearingOptions {
    fn default() -> Self {
        BearingOptions {
            kappa: DEFAULT_KAPPA,
            floor: DEFAULT_FLOOR,
            threshold: DEFAULT_THRESHOLD,
            max_candidates: DEFAULT_MAX_CANDIDATES,
        }
    }
}

impl BearingOptions {
    /// Checks every option's range; the message names the option.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.kappa > 0.0 && self.kappa <= 1e5) {
            return Err(format!("kappa must be in (0, 1e5], got {}", self.kappa));
        }
        if !(self.floor > 0.0 && self.floor < 1.0) {
            return Err(format!("floor must be in (0, 1), got {}", self.floor));
        }
        if !(self.threshold > 0.0 && self.threshold <= 1.0) {
            return Err(format!(
                "threshold must be in (0, 1], got {}",
                self.threshold
            ));
        }
        if !(1..=MAX_CANDIDATES_LIMIT).contains(&self.max_candidates) {
            return Err(format!(
                "max_candidates must be in 1..={MAX_CANDIDATES_LIMIT}, got {}",
                self.max_candidates
            ));
        }
        Ok(())
    }
}

/// I0(κ)·e^(−κ), the exponentially scaled modified Bessel function of order 0 (κ > 0):
/// its power series below 30, the asymptotic series above (relative error < 1e-12 both).
pub fn bessel_i0_scaled(kappa: f64) -> f64 {
    if kappa < 30.0 {
        let q = kappa * kappa / 4.0;
        let (mut term, mut sum, mut k) = (1.0f64, 1.0f64, 1.0f64);
        while term > sum * 1e-17 {
            term *= q / (k * k);
            sum += term;
            k += 1.0;
        }
        sum * (-kappa).exp()
    } else {
        // Σ_k ((2k−1)!!)² / (k! · (8κ)^k), truncated where the terms are negligible.
        let (mut term, mut sum) = (1.0f64, 1.0f64);
        for k in 1..12 {
            let odd = (2 * k - 1) as f64;
            term *= odd * odd / (k as f64 * 8.0 * kappa);
            sum += term;
        }
        sum / (2.0 * std::f64::consts::PI * kappa).sqrt()
    }
}

/// The von Mises density of a bearing residual `delta_rad` (radians⁻¹).
pub fn von_mises_density(delta_rad: f64, kappa: f64) -> f64 {
    (kappa * (delta_rad.cos() - 1.0)).exp() / (2.0 * std::f64::consts::PI * bessel_i0_scaled(kappa))
}

/// A far-visible map landmark.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Index into the map's landmarks.
    pub landmark: u32,
    /// Its class.
    pub class: FarClass,
    /// The point its bearing is taken to (the geometry's anchor), map frame, metres.
    pub at_m: loci_core::PointM,
}

/// One matched candidate of an annotation and its mixture weight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weighted {
    /// Index into [`BearingExpert::candidates`].
    pub candidate: u32,
    /// Its weight w_j (the annotation's weights sum to 1).
    pub weight: f32,
}

/// The far-field expert (see the crate docs).
pub struct BearingExpert {
    matcher: Arc<dyn Matcher>,
    opts: BearingOptions,
    candidates: Vec<Candidate>,
    /// The map's tag bundles (the slice every matcher of the run is prepared for: the
    /// learned matcher keeps one prepared map side, so scoring another slice would rebuild
    /// it), and the bundles that have candidates, each with its candidates.
    bundles: Arc<Vec<TagBundle>>,
    of_bundle: Vec<(u32, Vec<u32>)>,
    /// Patch centres, map frame, metres.
    px: Vec<f32>,
    py: Vec<f32>,
    /// ln of the von Mises normaliser 1 / (2π I0(κ) e^(−κ)).
    log_norm: f64,
}

impl BearingExpert {
    /// The expert over `map`'s far-visible landmarks ([`far_class`]) for `patches`;
    /// `bundles` must be the map's bundles ([`LandmarkMap::bundles`], shared with the run's
    /// other matchers). Errors on options out of range or bundles that are not the map's.
    pub fn new(
        map: &LandmarkMap,
        patches: &PatchGrid,
        bundles: Arc<Vec<TagBundle>>,
        matcher: Arc<dyn Matcher>,
        opts: BearingOptions,
    ) -> Result<BearingExpert, ComponentError> {
        opts.validate().map_err(|m| ComponentError::new(NAME, m))?;
        if bundles.len() != map.bundles().len() {
            return Err(ComponentError::new(
                NAME,
                format!(
                    "{} bundles given for a map of {}",
                    bundles.len(),
                    map.bundles().len()
                ),
            ));
        }
        let mut candidates = Vec::new();
        let mut of_bundle: Vec<(u32, Vec<u32>)> = Vec::new();
        let mut slot: HashMap<u32, usize> = HashMap::new();
        for (i, l) in map.landmarks().iter().enumerate() {
            let b = map.bundle_of(l);
            let (Some(class), Some(at_m)) = (far_class(b), l.geometry.anchor()) else {
                continue;
            };
            let idx = candidates.len() as u32;
            candidates.push(Candidate {
                landmark: i as u32,
                class,
                at_m,
            });
            let s = *slot.entry(l.bundle).or_insert_with(|| {
                of_bundle.push((l.bundle, Vec::new()));
                of_bundle.len() - 1
            });
            of_bundle[s].1.push(idx);
        }
        let px = patches.centres().iter().map(|c| c.x as f32).collect();
        let py = patches.centres().iter().map(|c| c.y as f32).collect();
        let log_norm = -(2.0 * std::f64::consts::PI * bessel_i0_scaled(opts.kappa)).ln();
        Ok(BearingExpert {
            matcher,
            opts,
            candidates,
            bundles,
            of_bundle,
            px,
            py,
            log_norm,
        })
    }

    /// The far-visible landmarks of the map.
    pub fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    /// The options.
    pub fn options(&self) -> &BearingOptions {
        &self.opts
    }

    /// The far annotations of `annotations` that carry a bearing, with their indices.
    pub fn far_annotations(annotations: &[Annotation]) -> Vec<(usize, &Annotation)> {
        annotations
            .iter()
            .enumerate()
            .filter(|(_, a)| {
                a.range == SightRange::Far && a.bearing_deg.is_some() && !a.tags.is_empty()
            })
            .collect()
    }

    /// Each annotation's matched candidates and weights (empty when none scores at the
    /// threshold): the best `max_candidates` by score, ties by candidate index.
    pub fn matched(&self, tags: &[TagBundle]) -> Result<Vec<Vec<Weighted>>, ComponentError> {
        let b = self.bundles.len();
        if tags.is_empty() || self.of_bundle.is_empty() {
            return Ok(vec![Vec::new(); tags.len()]);
        }
        let mut scores = vec![0.0f32; tags.len() * b];
        self.matcher
            .score_at_least(tags, &self.bundles, self.opts.threshold, &mut scores)?;
        let mut out = Vec::with_capacity(tags.len());
        for row in scores.chunks_exact(b) {
            let mut hits: Vec<(f32, u32)> = Vec::new();
            for (bundle, cands) in &self.of_bundle {
                let score = row.get(*bundle as usize).copied().unwrap_or(0.0);
                if !score.is_finite() || !(0.0..=1.0).contains(&score) {
                    return Err(ComponentError::new(
                        NAME,
                        format!(
                            "matcher `{}` returned score {score}, not a probability",
                            self.matcher.name()
                        ),
                    ));
                }
                if score >= self.opts.threshold {
                    hits.extend(cands.iter().map(|&c| (score, c)));
                }
            }
            hits.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
            hits.truncate(self.opts.max_candidates);
            let total: f64 = hits.iter().map(|h| f64::from(h.0)).sum();
            out.push(
                hits.iter()
                    .map(|&(s, c)| Weighted {
                        candidate: c,
                        weight: (f64::from(s) / total) as f32,
                    })
                    .collect(),
            );
        }
        Ok(out)
    }

    /// Adds ln p(θ | p) of one annotation seen at `bearing_deg` with matched candidates
    /// `weighted` to every patch of `patch_ll` (see the crate docs).
    pub fn add_log_density(&self, bearing_deg: f32, weighted: &[Weighted], patch_ll: &mut [f32]) {
        let theta = f64::from(bearing_deg).to_radians();
        // The unit vector of the bearing (x east, y north).
        let (ux, uy) = (theta.sin() as f32, theta.cos() as f32);
        let kappa = self.opts.kappa as f32;
        let uniform = (self.opts.floor / (2.0 * std::f64::consts::PI)) as f32;
        let terms: Vec<Term> = weighted
            .iter()
            .filter_map(|w| {
                let c = self.candidates.get(w.candidate as usize)?;
                let r = c.class.max_range_m() as f32;
                Some(Term {
                    x: c.at_m.x as f32,
                    y: c.at_m.y as f32,
                    r2: r * r,
                    scale: ((1.0 - self.opts.floor) * f64::from(w.weight) * self.log_norm.exp())
                        as f32,
                })
            })
            .collect();
        let kernel = Kernel {
            ux,
            uy,
            kappa,
            terms: &terms,
        };
        patch_ll
            .par_chunks_mut(CHUNK)
            .zip(self.px.par_chunks(CHUNK).zip(self.py.par_chunks(CHUNK)))
            .for_each(|(ll, (px, py))| {
                let mut acc = [0.0f32; CHUNK];
                let acc = &mut acc[..ll.len()];
                for t in kernel.terms {
                    accumulate(&kernel, t, px, py, acc);
                }
                finish(uniform, acc, ll);
            });
    }
}

/// One candidate's term of the mixture.
struct Term {
    x: f32,
    y: f32,
    r2: f32,
    /// (1 − ε) · w_j · the von Mises normaliser.
    scale: f32,
}

/// What every term of one annotation shares.
struct Kernel<'a> {
    ux: f32,
    uy: f32,
    kappa: f32,
    terms: &'a [Term],
}

/// acc[i] += scale · [d ≤ R] · exp(κ (cos Δ − 1)) at the patch centres (px, py).
#[inline(never)]
fn accumulate(k: &Kernel<'_>, t: &Term, px: &[f32], py: &[f32], acc: &mut [f32]) {
    let n = acc.len().min(px.len()).min(py.len());
    for ((a, &x), &y) in acc[..n].iter_mut().zip(&px[..n]).zip(&py[..n]) {
        let dx = t.x - x;
        let dy = t.y - y;
        let d2 = dx * dx + dy * dy;
        // cos Δ between the seen bearing and the bearing to the candidate; a candidate at the
        // patch centre itself (d = 0) counts as seen straight ahead.
        let inv = 1.0 / d2.max(1e-6).sqrt();
        let cos = if d2 > 0.0 {
            (k.ux * dx + k.uy * dy) * inv
        } else {
            1.0
        };
        let v = t.scale * fast_exp(k.kappa * (cos - 1.0));
        *a += if d2 <= t.r2 { v } else { 0.0 };
    }
}

/// ll[i] += ln(ε/2π + acc[i]).
#[inline(never)]
fn finish(uniform: f32, acc: &[f32], ll: &mut [f32]) {
    for (l, &a) in ll.iter_mut().zip(acc) {
        *l += fast_ln(uniform + a);
    }
}

impl Expert for BearingExpert {
    fn name(&self) -> &str {
        NAME
    }

    fn describe(&self) -> String {
        format!("{NAME}({})", self.matcher.name())
    }

    fn patches(&self) -> usize {
        self.px.len()
    }

    fn log_likelihood(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        loci_core::check_patch_output(NAME, patch_ll, self.px.len())?;
        let far = Self::far_annotations(observation.annotations);
        if far.is_empty() {
            return Ok(Evidence::Uninformative);
        }
        let tags: Vec<TagBundle> = far.iter().map(|(_, a)| a.tags.clone()).collect();
        let matched = self.matched(&tags)?;
        patch_ll.fill(0.0);
        let mut informative = false;
        for ((_, a), w) in far.iter().zip(&matched) {
            let (Some(bearing), false) = (a.bearing_deg, w.is_empty()) else {
                continue;
            };
            self.add_log_density(bearing, w, patch_ll);
            informative = true;
        }
        Ok(if informative {
            Evidence::Informative
        } else {
            Evidence::Uninformative
        })
    }
}

#[cfg(test)]
mod tests;
