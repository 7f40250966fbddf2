//! # loci-extractor-sim
//!
//! **A simulator of VLM landmark extraction**, for studies without a VLM. It implements
//! [`loci_core::Extractor`] by looking at the map around the *true* position (which only
//! simulated evaluation runs provide) and imitating how a VLM reads landmarks off a
//! panorama — including how it gets them wrong:
//!
//! * **Visibility** follows the paper's approximation: the observer sees the landmarks whose
//!   geometry intersects the square patch of `visibility_side_m` centred on it.
//! * **Selection** prefers what the extraction prompt asks for and what carries a sign —
//!   names, brands, house numbers, street names, shops and amenities — and skips what the
//!   prompt excludes ([`describe::salience`]). It reads each visible landmark's own tags
//!   only: nothing map-wide (such as how many landmarks share the tags) enters it.
//! * **Counts**: the number of annotations per panorama is Poisson with mean
//!   `mean_annotations_per_panorama` (default 2.5, Chicago's 62,594 annotations over 25,479
//!   panoramas in the paper's dataset table; the table spans 0.4–3.7 across cities).
//! * **Errors** at the paper's human-evaluation rates (Table "Human evaluation", combined):
//!   80.9 % valid, 4.6 % valid with a minor tag mistake ([`noise::minor_mistake`]), 14.5 %
//!   invalid — a landmark that is not there, made up without the map
//!   ([`describe::hallucinate`]: a generic category, or a seen category with an invented
//!   name).
//! * **Description**: a valid annotation describes the landmark in a VLM's manner, not with
//!   the map's tag strings ([`describe::describe`] in the configured [`DescribeStyle`]:
//!   confusable categories and keys, guessed building types, re-ordered, abbreviated, partial
//!   or branded names, few addresses, tags the map lacks).
//!
//! Everything is deterministic per seed, panorama id and position.

pub mod describe;
pub mod far;
pub mod noise;
pub mod options;
pub mod pairs;

pub use describe::{DescribeStyle, describe, salience};
pub use far::FarSimOptions;
pub use options::SimulatedOptions;

use loci_core::{
    Annotation, ComponentError, Extractor, LandmarkMap, Panorama, PointM, RectM, TagBundle,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson};
use std::sync::Arc;

/// Registry name of the simulated extractor.
pub const NAME: &str = loci_config::names::SIMULATED;
/// The largest mean number of annotations per panorama the simulator accepts (a panorama
/// shows dozens of landmarks at most; each annotation is drawn and scored per step).
pub const MAX_MEAN_ANNOTATIONS: f64 = 1000.0;

/// Options of the simulator; every rate has the documented default.
#[derive(Clone, Debug, PartialEq)]
pub struct SimOptions {
    /// Mean number of annotations per panorama (Poisson). Paper dataset table: Chicago 2.5.
    pub mean_annotations_per_panorama: f64,
    /// Share of valid annotations (paper human evaluation: 80.9 %).
    pub p_valid: f64,
    /// Share of valid annotations with a minor tag mistake (4.6 %).
    pub p_minor: f64,
    /// Share of invalid annotations: hallucinated or not present (14.5 %).
    pub p_invalid: f64,
    /// How valid annotations are described (default: [`describe::VERBOSE`]).
    pub style: DescribeStyle,
    /// Side of the square the observer sees, metres (the patch side).
    pub visibility_side_m: f64,
    /// Far landmarks seen beyond it ([`far`]; off by default).
    pub far: FarSimOptions,
    /// Seed.
    pub seed: u64,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            mean_annotations_per_panorama: 2.5,
            p_valid: 0.809,
            p_minor: 0.046,
            p_invalid: 0.145,
            style: DescribeStyle::default(),
            visibility_side_m: loci_core::grid::DEFAULT_PATCH_SIDE_M,
            far: FarSimOptions::default(),
            seed: 0,
        }
    }
}

/// The simulator (see the crate docs).
pub struct SimulatedExtractor {
    map: Arc<LandmarkMap>,
    opts: SimOptions,
    /// [`salience`] of every landmark (its own tags only).
    weights: Vec<f64>,
    /// The far-visible landmarks (class from their own tags), when far reports are on.
    far_candidates: Vec<(u32, loci_core::farfield::FarClass, PointM)>,
}

/// The ChaCha stream far reports draw from (the near annotations use stream 0).
const FAR_STREAM: u64 = 1;

/// SplitMix64, to turn ids and coordinates into well-spread seeds.
fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

impl SimulatedExtractor {
    /// A simulator over `map`. Errors when the rates do not sum to 1 or are out of range.
    pub fn new(
        map: Arc<LandmarkMap>,
        opts: SimOptions,
    ) -> Result<SimulatedExtractor, ComponentError> {
        let probs = [
            ("p_valid", opts.p_valid),
            ("p_minor", opts.p_minor),
            ("p_invalid", opts.p_invalid),
        ];
        opts.style
            .validate()
            .map_err(|m| ComponentError::new(NAME, format!("style {}: {m}", opts.style.name)))?;
        if let Some((k, v)) = probs.iter().find(|(_, v)| !(0.0..=1.0).contains(v)) {
            return Err(ComponentError::new(
                NAME,
                format!("{k} = {v} is not a probability"),
            ));
        }
        let sum = opts.p_valid + opts.p_minor + opts.p_invalid;
        if (sum - 1.0).abs() > 1e-6 {
            return Err(ComponentError::new(
                NAME,
                format!("p_valid + p_minor + p_invalid must be 1, got {sum}"),
            ));
        }
        if !(opts.mean_annotations_per_panorama >= 0.0
            && opts.mean_annotations_per_panorama <= MAX_MEAN_ANNOTATIONS)
        {
            return Err(ComponentError::new(
                NAME,
                format!(
                    "mean_annotations_per_panorama must be in 0..={MAX_MEAN_ANNOTATIONS}, got {} (the paper's Chicago panoramas average 2.5)",
                    opts.mean_annotations_per_panorama
                ),
            ));
        }
        if !(opts.visibility_side_m > 0.0 && opts.visibility_side_m.is_finite()) {
            return Err(ComponentError::new(NAME, "visibility_side_m must be > 0"));
        }
        opts.far
            .validate()
            .map_err(|m| ComponentError::new(NAME, m))?;
        let weights: Vec<f64> = map
            .landmarks()
            .iter()
            .map(|l| salience(map.bundle_of(l)))
            .collect();
        let far_candidates = if opts.far.enabled {
            far::candidates(&map)
        } else {
            Vec::new()
        };
        Ok(SimulatedExtractor {
            map,
            opts,
            weights,
            far_candidates,
        })
    }

    fn rng_for(&self, panorama: &Panorama, at: PointM) -> ChaCha8Rng {
        let mut h = mix(self.opts.seed);
        for b in panorama.id.bytes() {
            h = mix(h ^ u64::from(b));
        }
        h = mix(h ^ at.x.to_bits());
        h = mix(h ^ at.y.to_bits());
        ChaCha8Rng::seed_from_u64(h)
    }
}

impl Extractor for SimulatedExtractor {
    fn name(&self) -> &str {
        NAME
    }

    fn extract(&self, panorama: &Panorama) -> Result<Vec<Annotation>, ComponentError> {
        let at = panorama.true_position_m.ok_or_else(|| {
            ComponentError::new(
                NAME,
                format!(
                    "panorama {:?} has no true position; the simulator only runs on simulated paths",
                    panorama.id
                ),
            )
        })?;
        let mut rng = self.rng_for(panorama, at);
        let view = RectM::square(at, self.opts.visibility_side_m);
        let visible_list = self.map.landmarks_in(&view);
        let mut pool: Vec<(u32, f64)> = visible_list
            .iter()
            .map(|&l| (l, self.weights[l as usize]))
            .filter(|(_, w)| *w > 0.0)
            .collect();
        let n = if self.opts.mean_annotations_per_panorama > 0.0 {
            Poisson::new(self.opts.mean_annotations_per_panorama)
                .map(|p| p.sample(&mut rng) as usize)
                .unwrap_or(0)
        } else {
            0
        };
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let u = rng.random::<f64>();
            if u < self.opts.p_invalid {
                // Something that is not there, made up without the map.
                let seen = pool
                    .first()
                    .map(|&(l, _)| self.map.bundle_of(&self.map.landmarks()[l as usize]));
                let tags = TagBundle::pruned(describe::hallucinate(seen, &mut rng));
                if !tags.is_empty() {
                    out.push(Annotation::near(tags, None));
                }
                continue;
            }
            let (landmark, minor) = {
                let total: f64 = pool.iter().map(|p| p.1).sum();
                if total <= 0.0 {
                    continue;
                }
                let mut pick = rng.random::<f64>() * total;
                let mut idx = pool.len() - 1;
                for (i, p) in pool.iter().enumerate() {
                    if pick < p.1 {
                        idx = i;
                        break;
                    }
                    pick -= p.1;
                }
                let (l, _) = pool.swap_remove(idx);
                (l as usize, u < self.opts.p_invalid + self.opts.p_minor)
            };
            let b = self.map.bundle_of(&self.map.landmarks()[landmark]);
            let mut tags = describe(b, &self.opts.style, &mut rng);
            if minor {
                noise::minor_mistake(&mut tags, &mut rng);
            }
            let tags = TagBundle::pruned(tags);
            if !tags.is_empty() {
                out.push(Annotation::near(tags, None));
            }
        }
        if self.opts.far.enabled {
            // Their own stream: the near annotations are the same with far reports on or off.
            let mut far_rng = self.rng_for(panorama, at);
            far_rng.set_stream(FAR_STREAM);
            self.far_reports(at, &mut far_rng, &mut out);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests;
