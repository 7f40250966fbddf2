//! # loci-extractor-sim
//!
//! **A simulator of VLM landmark extraction**, for studies without a VLM. It implements
//! [`loci_core::Extractor`] by looking at the map around the *true* position (which only
//! simulated evaluation runs provide) and imitating how a VLM reads landmarks off a
//! panorama — including how it gets them wrong:
//!
//! * **Visibility** follows the paper's approximation: the observer sees the landmarks whose
//!   geometry intersects the square patch of `visibility_side_m` centred on it.
//! * **Selection** prefers what the extraction prompt asks for and what is distinctive:
//!   named or branded things, house numbers, street names (`highway` + `name`); it skips
//!   what the prompt excludes (traffic signals, lamps, hydrants, crossings, trees, benches,
//!   generic unnamed buildings, unnamed roads and land use). A landmark's weight is
//!   `(1 + 3·named + 1.5·house number) / log2(1 + N)`, N the number of map landmarks with the
//!   same tag bundle.
//! * **Counts**: the number of annotations per panorama is Poisson with mean
//!   `mean_annotations_per_panorama` (default 2.5, Chicago's 62,594 annotations over 25,479
//!   panoramas in the paper's dataset table; the table spans 0.4–3.7 across cities).
//! * **Errors** at the paper's human-evaluation rates (Table "Human evaluation", combined):
//!   80.9 % valid, 4.6 % valid with a minor tag mistake ([`noise::minor_mistake`]), 14.5 %
//!   invalid — a landmark that is not there, drawn from elsewhere in the map.
//! * **Reading noise**: names get [`noise::noisy_name`] with `p_name_noise`; a VLM sees
//!   the category and the name but not every OSM tag, so house numbers are kept with
//!   `p_keep_housenumber` and other non-category tags with `p_keep_other_tag`.
//!
//! Everything is deterministic per seed, panorama id and position.

pub mod noise;
pub mod pairs;

use loci_core::tags::is_category_key;
use loci_core::{
    Annotation, ComponentError, Extractor, LandmarkMap, Panorama, PointM, RectM, TagBundle,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson};
use std::collections::HashSet;
use std::sync::Arc;

/// Registry name of the simulated extractor.
pub const NAME: &str = "simulated";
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
    /// Probability that a name is read with noise (word order, abbreviation, case,
    /// diacritics, typo).
    pub p_name_noise: f64,
    /// Probability that a house number present in the map is reported.
    pub p_keep_housenumber: f64,
    /// Probability that each other non-category, non-name tag is reported.
    pub p_keep_other_tag: f64,
    /// Side of the square the observer sees, metres (the patch side).
    pub visibility_side_m: f64,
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
            p_name_noise: 0.3,
            p_keep_housenumber: 0.8,
            p_keep_other_tag: 0.5,
            visibility_side_m: loci_core::grid::DEFAULT_PATCH_SIDE_M,
            seed: 0,
        }
    }
}

/// Values whose landmarks the extraction prompt excludes unless they carry a name.
const EXCLUDED: [(&str, &[&str]); 7] = [
    (
        "highway",
        &[
            "traffic_signals",
            "street_lamp",
            "crossing",
            "stop",
            "give_way",
            "turning_circle",
            "speed_camera",
        ],
    ),
    ("natural", &["tree", "tree_row", "shrub", "scrub", "grass"]),
    ("emergency", &["fire_hydrant"]),
    ("man_made", &["street_lamp", "manhole", "utility_pole"]),
    ("power", &["pole", "tower", "line", "minor_line"]),
    (
        "amenity",
        &[
            "bench",
            "waste_basket",
            "bicycle_parking",
            "parking_space",
            "vending_machine",
            "recycling",
        ],
    ),
    (
        "barrier",
        &["bollard", "kerb", "fence", "wall", "gate", "hedge"],
    ),
];

/// The selection weight of a bundle that occurs `n` times in the map (see the crate docs).
pub fn selection_weight(b: &TagBundle, n: usize) -> f64 {
    let named = b.get("name").is_some() || b.get("brand").is_some();
    let hn = b.get("addr:housenumber").is_some();
    if !named && !hn {
        let excluded = EXCLUDED
            .iter()
            .any(|(k, vs)| b.get(k).is_some_and(|v| vs.contains(&v)));
        let generic = b.get("highway").is_some()
            || b.get("landuse").is_some()
            || (b.get("building").is_some()
                && b.iter()
                    .all(|(k, _)| k.starts_with("building") || k == "roof:shape"));
        if excluded || generic {
            return 0.0;
        }
    }
    let base = 1.0 + 3.0 * f64::from(u8::from(named)) + 1.5 * f64::from(u8::from(hn));
    base / (1.0 + n as f64).log2()
}

/// What a VLM reports of a landmark's tags (see the crate docs): category tags and the name
/// always (the name with noise at `p_name_noise`), the house number at
/// `p_keep_housenumber`, every other tag at `p_keep_other_tag`. Minor tag mistakes are
/// applied separately ([`noise::minor_mistake`]).
pub fn report(b: &TagBundle, opts: &SimOptions, rng: &mut impl Rng) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (k, v) in b.iter() {
        let keep = if is_category_key(k) || k == "name" {
            true
        } else if k == "addr:housenumber" {
            rng.random::<f64>() < opts.p_keep_housenumber
        } else {
            rng.random::<f64>() < opts.p_keep_other_tag
        };
        if keep {
            let v = if k == "name" && rng.random::<f64>() < opts.p_name_noise {
                noise::noisy_name(v, rng)
            } else {
                v.to_owned()
            };
            out.push((k.to_owned(), v));
        }
    }
    out
}

/// The simulator (see the crate docs).
pub struct SimulatedExtractor {
    map: Arc<LandmarkMap>,
    opts: SimOptions,
    weights: Vec<f64>,
    cumulative: Vec<f64>,
}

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
            ("p_name_noise", opts.p_name_noise),
            ("p_keep_housenumber", opts.p_keep_housenumber),
            ("p_keep_other_tag", opts.p_keep_other_tag),
        ];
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
        let mut per_bundle = vec![0usize; map.bundles().len()];
        for l in map.landmarks() {
            per_bundle[l.bundle as usize] += 1;
        }
        let weights: Vec<f64> = map
            .landmarks()
            .iter()
            .map(|l| selection_weight(map.bundle_of(l), per_bundle[l.bundle as usize]))
            .collect();
        let mut acc = 0.0;
        let cumulative = weights
            .iter()
            .map(|w| {
                acc += w;
                acc
            })
            .collect();
        Ok(SimulatedExtractor {
            map,
            opts,
            weights,
            cumulative,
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

    fn sample_elsewhere(&self, visible: &HashSet<u32>, rng: &mut ChaCha8Rng) -> Option<usize> {
        let total = *self.cumulative.last()?;
        if total <= 0.0 {
            return None;
        }
        for _ in 0..32 {
            let u = rng.random::<f64>() * total;
            let i = self
                .cumulative
                .partition_point(|&c| c <= u)
                .min(self.cumulative.len() - 1);
            if !visible.contains(&(i as u32)) && self.weights[i] > 0.0 {
                return Some(i);
            }
        }
        None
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
        let visible: HashSet<u32> = visible_list.iter().copied().collect();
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
            let (landmark, minor) = if u < self.opts.p_invalid {
                match self.sample_elsewhere(&visible, &mut rng) {
                    Some(l) => (l, false),
                    None => continue,
                }
            } else {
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
            let mut tags = report(b, &self.opts, &mut rng);
            if minor {
                noise::minor_mistake(&mut tags, &mut rng);
            }
            let tags = TagBundle::pruned(tags);
            if !tags.is_empty() {
                out.push(Annotation {
                    tags,
                    confidence: None,
                });
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests;
