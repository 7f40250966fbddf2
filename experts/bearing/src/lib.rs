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

pub mod fit;
pub mod options;
pub mod plugin;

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

/// Default von Mises concentration κ (a bearing error of σ ≈ 7.9°, κ = 1/σ² with σ in
/// radians) and floor ε: `loci fit-sigma --expert bearing --sim-far --seed 1000 --sim-seed
/// 1000 --simulate 4000` on Liechtenstein — the VLM simulator's far reports at calibration
/// positions, never the demo's (docs/far-field.md "Fitting κ and the floor"). A real VLM's
/// bearings are likely worse: refit on replayed annotations with positions.
pub const DEFAULT_KAPPA: f64 = 52.5;
/// Default probability ε that a far annotation is none of its candidates (see [`DEFAULT_KAPPA`]).
pub const DEFAULT_FLOOR: f64 = 0.14;
/// Default matcher score a candidate needs (the learned matcher's probability).
pub const DEFAULT_THRESHOLD: f32 = 0.5;
/// Default most candidates per annotation (the best-scoring).
pub const DEFAULT_MAX_CANDIDATES: usize = 32;
/// Largest `max_candidates` accepted (each costs one pass over the patches).
pub const MAX_CANDIDATES_LIMIT: usize = 4096;

/// Most patch centres per parallel work item (a chunk lies within one tile).
const CHUNK: usize = 4096;
/// Side of the square tiles the patch centres are grouped in, metres: a chunk's centres lie
/// close together, so a candidate's range and bearing can rule the whole chunk out.
const TILE_M: f64 = 2000.0;
/// A candidate is skipped on a chunk when its term is below this share of the floor density
/// (divided by the number of terms) at every centre of the chunk: the log-density there
/// changes by less than ln(1 + 1e-6) ≈ 1e-6 nats.
const SKIP_RELATIVE: f64 = 1e-6;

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
    /// Patch centres, map frame, metres, in tile order: `px[i]` is patch `order[i]`'s.
    px: Vec<f32>,
    py: Vec<f32>,
    order: Vec<u32>,
    /// Chunks of the tile order: (length, bounding box of its centres: min x, min y, max x,
    /// max y). A candidate whose range or bearing misses the box is skipped there.
    chunks: Vec<(usize, [f32; 4])>,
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
        let (order, chunks) = tiles(patches.centres());
        let c = patches.centres();
        let px: Vec<f32> = order.iter().map(|&i| c[i as usize].x as f32).collect();
        let py: Vec<f32> = order.iter().map(|&i| c[i as usize].y as f32).collect();
        let mut chunks_with_bounds = Vec::with_capacity(chunks.len());
        let mut at = 0;
        for n in chunks {
            chunks_with_bounds.push((n, bounds(&px[at..at + n], &py[at..at + n])));
            at += n;
        }
        let log_norm = -(2.0 * std::f64::consts::PI * bessel_i0_scaled(opts.kappa)).ln();
        Ok(BearingExpert {
            matcher,
            opts,
            candidates,
            bundles,
            of_bundle,
            px,
            py,
            order,
            chunks: chunks_with_bounds,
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

    /// One annotation's terms seen from `at` (its true position, for [`fit`]): (w_j, cos Δ_j)
    /// for each matched candidate within its class's range.
    pub fn terms_at(
        &self,
        bearing_deg: f32,
        weighted: &[Weighted],
        at: loci_core::PointM,
    ) -> Vec<(f64, f64)> {
        let theta = f64::from(bearing_deg).to_radians();
        weighted
            .iter()
            .filter_map(|w| {
                let c = self.candidates.get(w.candidate as usize)?;
                let (dx, dy) = (c.at_m.x - at.x, c.at_m.y - at.y);
                let d = dx.hypot(dy);
                if d > c.class.max_range_m() {
                    return None;
                }
                let cos = if d > 0.0 {
                    (theta.sin() * dx + theta.cos() * dy) / d
                } else {
                    1.0
                };
                Some((f64::from(w.weight), cos))
            })
            .collect()
    }

    /// Adds ln p(θ | p) of one annotation seen at `bearing_deg` with matched candidates
    /// `weighted` to every patch of `tiled_ll` — in the tile order of `px`/`py` (see the
    /// crate docs; terms below [`SKIP_RELATIVE`] of the floor on a whole chunk are skipped).
    fn add_log_density(&self, bearing_deg: f32, weighted: &[Weighted], tiled_ll: &mut [f32]) {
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
                    r,
                    r2: r * r,
                    scale: ((1.0 - self.opts.floor) * f64::from(w.weight) * self.log_norm.exp())
                        as f32,
                })
            })
            .collect();
        let dir = Dir { ux, uy, kappa };
        let skip_level = SKIP_RELATIVE * f64::from(uniform) / terms.len().max(1) as f64;
        let mut work = Vec::with_capacity(self.chunks.len());
        let (mut ll_rest, mut px_rest, mut py_rest) =
            (tiled_ll, self.px.as_slice(), self.py.as_slice());
        for (n, b) in &self.chunks {
            let (ll, l2) = ll_rest.split_at_mut((*n).min(ll_rest.len()));
            let (px, p2) = px_rest.split_at((*n).min(px_rest.len()));
            let (py, q2) = py_rest.split_at((*n).min(py_rest.len()));
            (ll_rest, px_rest, py_rest) = (l2, p2, q2);
            work.push((ll, px, py, b));
        }
        work.into_par_iter().for_each(|(ll, px, py, b)| {
            let mut acc = [0.0f32; CHUNK];
            let acc = &mut acc[..ll.len()];
            for t in &terms {
                if t.misses(b, theta, self.opts.kappa, skip_level) {
                    continue;
                }
                accumulate(dir, t, px, py, acc);
            }
            finish(uniform, acc, ll);
        });
    }
}

/// The tile order of `centres` (by [`TILE_M`] tile, then index) and its chunks' lengths (each
/// at most [`CHUNK`], within one tile).
fn tiles(centres: &[loci_core::PointM]) -> (Vec<u32>, Vec<usize>) {
    let (min_x, min_y) = centres
        .iter()
        .fold((f64::MAX, f64::MAX), |(x, y), c| (x.min(c.x), y.min(c.y)));
    let tile = |c: &loci_core::PointM| {
        (
            ((c.y - min_y) / TILE_M).floor() as i64,
            ((c.x - min_x) / TILE_M).floor() as i64,
        )
    };
    let mut order: Vec<u32> = (0..centres.len() as u32).collect();
    order.sort_by_key(|&i| (tile(&centres[i as usize]), i));
    let mut chunks = Vec::new();
    let mut start = 0;
    while start < order.len() {
        let t = tile(&centres[order[start] as usize]);
        let mut end = start + 1;
        while end < order.len() && end - start < CHUNK && tile(&centres[order[end] as usize]) == t {
            end += 1;
        }
        chunks.push(end - start);
        start = end;
    }
    (order, chunks)
}

/// The bounding box (min x, min y, max x, max y) of centres `xs`, `ys`.
fn bounds(xs: &[f32], ys: &[f32]) -> [f32; 4] {
    let (lo_x, hi_x) = xs
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    let (lo_y, hi_y) = ys
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    [lo_x, lo_y, hi_x, hi_y]
}

/// The smallest angle between `theta` and the bearings from the points of box `b` to (x, y)
/// (radians; 0 when (x, y) is in the box, whose bearings then cover the circle).
fn min_bearing_gap(b: &[f32; 4], x: f64, y: f64, theta: f64) -> f64 {
    let [lo_x, lo_y, hi_x, hi_y] = b.map(f64::from);
    if x >= lo_x && x <= hi_x && y >= lo_y && y <= hi_y {
        return 0.0;
    }
    // From outside, the bearings to the point form an arc shorter than π, spanned by the
    // corners' bearings.
    let wrap = |a: f64| {
        let a = a.rem_euclid(std::f64::consts::TAU);
        if a > std::f64::consts::PI {
            a - std::f64::consts::TAU
        } else {
            a
        }
    };
    let corners = [(lo_x, lo_y), (hi_x, lo_y), (lo_x, hi_y), (hi_x, hi_y)];
    let b0 = (x - corners[0].0).atan2(y - corners[0].1);
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for &(cx, cy) in &corners[1..] {
        let d = wrap((x - cx).atan2(y - cy) - b0);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    let d = wrap(theta - b0);
    if d >= lo && d <= hi {
        0.0
    } else {
        let circ = |e: f64| {
            let e = (d - e).abs();
            e.min(std::f64::consts::TAU - e)
        };
        circ(lo).min(circ(hi))
    }
}

/// One candidate's term of the mixture.
struct Term {
    x: f32,
    y: f32,
    r: f32,
    r2: f32,
    /// (1 − ε) · w_j · the von Mises normaliser.
    scale: f32,
}

impl Term {
    /// Whether the term adds nothing on box `b`: out of range of all of it, or below
    /// `skip_level` at every bearing the box sees the candidate at.
    fn misses(&self, b: &[f32; 4], theta: f64, kappa: f64, skip_level: f64) -> bool {
        let (x, y, r) = (self.x, self.y, self.r);
        if x + r < b[0] || y + r < b[1] || x - r > b[2] || y - r > b[3] {
            return true;
        }
        let gap = min_bearing_gap(b, f64::from(x), f64::from(y), theta);
        f64::from(self.scale) * (kappa * (gap.cos() - 1.0)).exp() < skip_level
    }
}

/// What every term of one annotation shares: the seen bearing's unit vector and κ.
#[derive(Clone, Copy)]
struct Dir {
    ux: f32,
    uy: f32,
    kappa: f32,
}

/// acc[i] += scale · [d ≤ R] · exp(κ (cos Δ − 1)) at the patch centres (px, py).
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn accumulate(k: Dir, t: &Term, px: &[f32], py: &[f32], acc: &mut [f32]) {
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
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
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
        let mut tiled = vec![0.0f32; self.px.len()];
        let mut informative = false;
        for ((_, a), w) in far.iter().zip(&matched) {
            let (Some(bearing), false) = (a.bearing_deg, w.is_empty()) else {
                continue;
            };
            self.add_log_density(bearing, w, &mut tiled);
            informative = true;
        }
        for (&p, &v) in self.order.iter().zip(&tiled) {
            if let Some(out) = patch_ll.get_mut(p as usize) {
                *out = v;
            }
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
