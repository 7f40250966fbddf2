//! Correspondence pairs made from any map with the simulator's noise model, for training
//! without a VLM teacher.
//!
//! * **Positive**: a landmark's bundle vs a simulated observation of it ([`crate::describe()`] in the
//!   simulator's description style, plus a minor tag mistake at the simulator's rate).
//! * **Hard negative**: a landmark of the same kind (same first category `key=value`) that
//!   is provably another instance — a clearly different name, a different brand, an
//!   incompatible house number, or `building:levels` differing by 3 or more — following the
//!   paper's rules for what is *not* a hard negative: small level differences, tags of
//!   different specificity and names that contain one another never make one.
//! * **Easy negative**: a landmark of another kind.
//!
//! The observation side is always a simulated observation, the map side a map bundle, as
//! in real data.

use crate::{SimOptions, describe, noise, salience};
use loci_core::pairs::{Difficulty, PairRecord};
use loci_core::tags::{housenumbers_compatible, is_category_key};
use loci_core::{LandmarkMap, RectM, TagBundle};
use loci_matcher_baseline::names;
use rand::{Rng, SeedableRng};
use std::collections::HashMap;

/// Options of [`generate_pairs`].
#[derive(Clone, Debug)]
pub struct GenOptions {
    /// Number of positives (each comes with one hard and one easy negative when one exists).
    pub positives: usize,
    /// Only landmarks whose anchor lies in this rectangle are used (a spatial split).
    pub region: Option<RectM>,
    /// Noise model of the observations.
    pub sim: SimOptions,
    /// Seed.
    pub seed: u64,
}

impl Default for GenOptions {
    fn default() -> Self {
        GenOptions {
            positives: 20_000,
            region: None,
            sim: SimOptions::default(),
            seed: 0,
        }
    }
}

/// The kind of a bundle: its first category tag (vocabulary order).
fn kind(b: &TagBundle) -> Option<(&'static str, &str)> {
    b.iter().find(|(k, _)| is_category_key(k))
}

/// True when `a` and `b` (same kind) are provably different instances (see the module docs).
pub fn is_hard_negative(a: &TagBundle, b: &TagBundle) -> bool {
    let name = |x: &TagBundle| x.get("name").map(names::normalize);
    let (na, nb) = (name(a), name(b));
    if let (Some(x), Some(y)) = (&na, &nb) {
        if x.contains(y.as_str()) || y.contains(x.as_str()) {
            return false; // one name contains the other: not a hard negative
        }
        if names::similarity(x, y) < 0.7 {
            return true;
        }
    }
    if let (Some(x), Some(y)) = (a.get("brand"), b.get("brand"))
        && names::normalize(x) != names::normalize(y)
    {
        return true;
    }
    if let (Some(x), Some(y)) = (a.get("addr:housenumber"), b.get("addr:housenumber"))
        && !housenumbers_compatible(x, y)
        && x != y
    {
        return true;
    }
    if let (Some(x), Some(y)) = (a.get("building:levels"), b.get("building:levels"))
        && let (Ok(x), Ok(y)) = (x.parse::<i32>(), y.parse::<i32>())
    {
        return (x - y).abs() >= 3;
    }
    false
}

fn to_map(tags: &[(String, String)]) -> std::collections::BTreeMap<String, String> {
    tags.iter().cloned().collect()
}

fn bundle_map(b: &TagBundle) -> std::collections::BTreeMap<String, String> {
    b.iter()
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// Generates pairs from `map` (see the module docs). Deterministic per seed.
pub fn generate_pairs(map: &LandmarkMap, opts: &GenOptions) -> Vec<PairRecord> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    let pool: Vec<(usize, f64)> = map
        .landmarks()
        .iter()
        .enumerate()
        .filter(|(_, l)| {
            opts.region
                .is_none_or(|r| l.geometry.anchor().is_some_and(|a| r.contains(a)))
        })
        .map(|(i, l)| (i, salience(map.bundle_of(l))))
        .filter(|(_, w)| *w > 0.0)
        .collect();
    if pool.is_empty() {
        return Vec::new();
    }
    let mut cum = Vec::with_capacity(pool.len());
    let mut acc = 0.0;
    for (_, w) in &pool {
        acc += w;
        cum.push(acc);
    }
    let mut by_kind: HashMap<(&str, &str), Vec<usize>> = HashMap::new();
    for &(i, _) in &pool {
        if let Some(k) = kind(map.bundle_of(&map.landmarks()[i])) {
            by_kind.entry(k).or_default().push(i);
        }
    }
    let p_minor = opts.sim.p_minor / (opts.sim.p_valid + opts.sim.p_minor).max(1e-12);
    let bundle = |i: usize| map.bundle_of(&map.landmarks()[i]);
    let osm = |i: usize| serde_json::Value::from(map.landmarks()[i].osm.to_string());
    let mut out = Vec::with_capacity(opts.positives * 3);
    for _ in 0..opts.positives {
        let u = rng.random::<f64>() * acc;
        let li = pool[cum.partition_point(|&c| c <= u).min(pool.len() - 1)].0;
        let lb = bundle(li);
        let mut obs = describe(lb, &opts.sim.style, &mut rng);
        if rng.random::<f64>() < p_minor {
            noise::minor_mistake(&mut obs, &mut rng);
        }
        let obs_bundle = TagBundle::pruned(obs.iter().map(|(k, v)| (k.as_str(), v.as_str())));
        if obs_bundle.is_empty() {
            continue;
        }
        let pano_tags = to_map(&obs);
        let record = |map_i: usize, label: u8, difficulty: Difficulty| {
            let mut extra = serde_json::Map::new();
            extra.insert("pano_osm".into(), osm(li));
            extra.insert("map_osm".into(), osm(map_i));
            PairRecord {
                pano_tags: pano_tags.clone(),
                map_tags: bundle_map(bundle(map_i)),
                label,
                difficulty,
                extra,
            }
        };
        out.push(record(li, 1, Difficulty::Positive));
        if let Some(group) = kind(lb).and_then(|k| by_kind.get(&k)) {
            for _ in 0..20 {
                let mi = group[rng.random_range(0..group.len())];
                if mi != li && bundle(mi) != lb && is_hard_negative(lb, bundle(mi)) {
                    out.push(record(mi, 0, Difficulty::Hard));
                    break;
                }
            }
        }
        for _ in 0..20 {
            let mi = pool[rng.random_range(0..pool.len())].0;
            if kind(bundle(mi)) != kind(lb) {
                out.push(record(mi, 0, Difficulty::Easy));
                break;
            }
        }
    }
    out
}

/// The west and east parts of `extent` split at `1 − east_fraction` of its width: a
/// spatially disjoint train/validation split.
pub fn split_west_east(extent: &RectM, east_fraction: f64) -> (RectM, RectM) {
    let x = extent.min.x + (1.0 - east_fraction.clamp(0.0, 1.0)) * extent.width_m();
    let west = RectM::new(extent.min, loci_core::PointM::new(x, extent.max.y));
    let east = RectM::new(loci_core::PointM::new(x, extent.min.y), extent.max);
    (west, east)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(pairs: &[(&str, &str)]) -> TagBundle {
        TagBundle::pruned(pairs.iter().copied())
    }

    #[test]
    fn hard_negative_rules_follow_the_paper() {
        let cafe = |n: &str| b(&[("amenity", "cafe"), ("name", n)]);
        assert!(is_hard_negative(&cafe("Fazer"), &cafe("Robert's Coffee")));
        assert!(
            !is_hard_negative(&cafe("Fazer"), &cafe("Fazer Café")),
            "substring"
        );
        let lv = |n: &str| b(&[("building", "apartments"), ("building:levels", n)]);
        assert!(
            !is_hard_negative(&lv("5"), &lv("6")),
            "small level difference"
        );
        assert!(is_hard_negative(&lv("2"), &lv("8")));
        let hn = |n: &str| b(&[("building", "yes"), ("addr:housenumber", n)]);
        assert!(is_hard_negative(&hn("12"), &hn("14")));
        assert!(!is_hard_negative(&hn("10-14"), &hn("12")));
        assert!(!is_hard_negative(
            &b(&[("building", "yes")]),
            &b(&[("building", "apartments")])
        ));
    }
}
