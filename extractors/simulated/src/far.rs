//! Far landmarks in the VLM simulator (docs/far-field.md "Simulation"): what a VLM would
//! report of the landmarks a panorama shows beyond the observer's patch, each at a bearing.
//!
//! The model, from each landmark's own tags and geometry and the observer's true pose only
//! (nothing map-wide):
//!
//! * **Who can be seen**: landmarks of a [`FarClass`] farther than half the patch side (nearer
//!   ones are near annotations) and within the class's range ([`FarClass::max_range_m`]).
//! * **Who is reported**: each independently with probability prominence(class) ·
//!   exp(−d / (`decay_fraction` · range)) ([`prominence`]: a peak or a castle is named more
//!   often than a chapel), the most probable `max_per_panorama` kept (a VLM lists a few).
//!   No terrain or buildings occlude: with no elevation model the decay stands for them on
//!   average (a stated optimism; docs/far-field.md "Assumptions").
//! * **How**: described in the VLM manner of the near annotations ([`crate::describe()`]), the
//!   name kept with probability `p_name` (a distant landmark rarely shows its name; a famous
//!   one is known by it), at the true bearing plus Normal(0, `bearing_sigma_deg`) noise.
//! * **Hallucinations**: Poisson(`mean_hallucinations`) far landmarks that are not there, a
//!   generic far class at a uniform bearing.
//!
//! Far reports draw from their own random stream, so the near annotations of a panorama are
//! the same with far reports on or off.

use crate::describe::describe;
use loci_core::farfield::{FarClass, bearing_deg, far_class};
use loci_core::{Annotation, LandmarkMap, PointM, TagBundle};
use rand::Rng;
use rand::seq::IndexedRandom;
use rand_distr::{Distribution, Normal, Poisson};

/// Options of the simulator's far reports (off by default: the paper's extraction reports
/// what stands in the patch).
#[derive(Clone, Debug, PartialEq)]
pub struct FarSimOptions {
    /// Whether far landmarks are reported.
    pub enabled: bool,
    /// σ of the bearing error, degrees (a 90° pinhole view read to ~5 % of its width, and
    /// which of the overlapping views: 8°).
    pub bearing_sigma_deg: f64,
    /// Most far reports per panorama.
    pub max_per_panorama: usize,
    /// Mean far hallucinations per panorama (Poisson).
    pub mean_hallucinations: f64,
    /// The report probability decays as exp(−d / (this · range)).
    pub decay_fraction: f64,
    /// Probability that a report keeps the landmark's name.
    pub p_name: f64,
}

impl Default for FarSimOptions {
    fn default() -> Self {
        FarSimOptions {
            enabled: false,
            bearing_sigma_deg: 8.0,
            max_per_panorama: 2,
            mean_hallucinations: 0.1,
            decay_fraction: 0.35,
            p_name: 0.3,
        }
    }
}

impl FarSimOptions {
    /// Checks the ranges; the message names the option.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            (
                "far_bearing_sigma_deg",
                self.bearing_sigma_deg >= 0.0 && self.bearing_sigma_deg <= 180.0,
            ),
            ("far_max_per_panorama", self.max_per_panorama <= 100),
            (
                "far_mean_hallucinations",
                self.mean_hallucinations >= 0.0 && self.mean_hallucinations <= 100.0,
            ),
            (
                "far_decay_fraction",
                self.decay_fraction > 0.0 && self.decay_fraction <= 100.0,
            ),
            ("far_p_name", (0.0..=1.0).contains(&self.p_name)),
        ];
        match checks.iter().find(|(_, ok)| !ok) {
            Some((name, _)) => Err(format!("{name} is out of range")),
            None => Ok(()),
        }
    }
}

/// How readily a VLM names a visible landmark of `class` at close range: what dominates a
/// skyline and is unlike its neighbours (a castle, a lighthouse, a tall tower) more than what
/// merely rises above roofs; a peak among peaks (a range of mountains) is rarely singled out.
pub fn prominence(class: FarClass) -> f64 {
    match class {
        FarClass::Castle | FarClass::Lighthouse => 0.5,
        FarClass::Peak => 0.15,
        FarClass::Tower | FarClass::Stadium => 0.4,
        FarClass::Chimney | FarClass::WaterTower => 0.3,
        FarClass::PlaceOfWorship => 0.25,
        FarClass::Monument => 0.2,
    }
}

/// What a far hallucination says: a generic far-visible kind.
const HALLUCINATED_FAR: [(&str, &str); 5] = [
    ("man_made", "tower"),
    ("amenity", "place_of_worship"),
    ("natural", "peak"),
    ("historic", "castle"),
    ("man_made", "chimney"),
];

/// The map's far-visible landmarks: (landmark, class, anchor).
pub(crate) fn candidates(map: &LandmarkMap) -> Vec<(u32, FarClass, PointM)> {
    map.landmarks()
        .iter()
        .enumerate()
        .filter_map(|(i, l)| {
            let class = far_class(map.bundle_of(l))?;
            Some((i as u32, class, l.geometry.anchor()?))
        })
        .collect()
}

impl crate::SimulatedExtractor {
    /// The far reports at `at` (see the module docs), appended to `out`.
    pub(crate) fn far_reports(&self, at: PointM, rng: &mut impl Rng, out: &mut Vec<Annotation>) {
        let (map, opts) = (&self.map, &self.opts.far);
        let near_radius_m = self.opts.visibility_side_m / 2.0;
        let noise = Normal::new(0.0, opts.bearing_sigma_deg).ok();
        let mut seen: Vec<(f64, u32, PointM)> = Vec::new();
        for &(l, class, p) in &self.far_candidates {
            let d = (p - at).norm();
            let range = class.max_range_m();
            if d <= near_radius_m || d > range {
                continue;
            }
            let prob = prominence(class) * (-d / (opts.decay_fraction * range)).exp();
            if rng.random::<f64>() < prob {
                seen.push((prob, l, p));
            }
        }
        seen.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        seen.truncate(opts.max_per_panorama);
        for (_, l, p) in seen {
            let b = map.bundle_of(&map.landmarks()[l as usize]);
            let mut tags = describe(b, &self.opts.style, rng);
            if rng.random::<f64>() >= opts.p_name {
                tags.retain(|(k, _)| k != "name");
            }
            let err = noise.map_or(0.0, |n| n.sample(rng));
            let tags = TagBundle::pruned(tags);
            if let Some(a) = Annotation::far(tags, None, bearing_deg(at, p) + err)
                && !a.tags.is_empty()
            {
                out.push(a);
            }
        }
        let n = if opts.mean_hallucinations > 0.0 {
            Poisson::new(opts.mean_hallucinations).map_or(0, |p| p.sample(rng) as usize)
        } else {
            0
        };
        for _ in 0..n {
            let Some(&(k, v)) = HALLUCINATED_FAR.choose(rng) else {
                break;
            };
            let bearing = rng.random::<f64>() * 360.0;
            if let Some(a) = Annotation::far(TagBundle::pruned([(k, v)]), None, bearing) {
                out.push(a);
            }
        }
    }
}
