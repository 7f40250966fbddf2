//! # loci-matcher-baseline
//!
//! Two transparent matchers that implement [`loci_core::Matcher`], kept as ablations:
//!
//! * [`TagSimilarityMatcher`] (`"tag-similarity"`): normalised name similarity, agreement of
//!   category keys, and house-number compatibility, combined by a documented formula into
//!   [0, 1]. It stands in for the learned correspondence classifier.
//! * [`CoarseClassMatcher`] (`"coarse"`): looks only at category keys (amenity, shop,
//!   building, highway, landuse, leisure, natural, …; [`loci_core::tags::CATEGORY_KEYS`]) and
//!   never at names, brands, addresses or refs — the information a rasterized OSM map keeps
//!   (the paper's WAG+OSM argument).
//!
//! Key design decision: both are pure functions of the two tag bundles, so a score can be
//! explained by reading [`TagSimilarityMatcher::pair_score`] or [`coarse_score`].

pub mod names;

use loci_core::tags::{housenumbers_compatible, is_category_key};
use loci_core::traits::check_scores_len;
use loci_core::{ComponentError, Matcher, TagBundle};
use std::collections::HashMap;
use std::sync::RwLock;

/// Registry name of [`TagSimilarityMatcher`].
pub const TAG_SIMILARITY: &str = loci_config::names::TAG_SIMILARITY;
/// Registry name of [`CoarseClassMatcher`].
pub const COARSE: &str = loci_config::names::COARSE;

/// Values that VLMs and mappers use for the same kind of thing; a swap inside a group is a
/// "minor tag mistake", not a different landmark.
const RELATED_VALUES: [(&str, &[&str]); 9] = [
    (
        "amenity",
        &[
            "cafe",
            "restaurant",
            "fast_food",
            "bar",
            "pub",
            "biergarten",
            "ice_cream",
            "food_court",
        ],
    ),
    ("amenity", &["bank", "atm", "bureau_de_change"]),
    (
        "amenity",
        &["pharmacy", "doctors", "clinic", "hospital", "dentist"],
    ),
    (
        "amenity",
        &["school", "college", "university", "kindergarten"],
    ),
    (
        "amenity",
        &[
            "theatre",
            "cinema",
            "arts_centre",
            "events_venue",
            "nightclub",
        ],
    ),
    (
        "shop",
        &[
            "convenience",
            "supermarket",
            "kiosk",
            "general",
            "department_store",
            "mall",
        ],
    ),
    (
        "shop",
        &[
            "clothes",
            "fashion",
            "boutique",
            "shoes",
            "fashion_accessories",
        ],
    ),
    ("shop", &["bakery", "pastry", "confectionery", "chocolate"]),
    ("shop", &["hairdresser", "beauty", "cosmetics"]),
];

/// How two category values of the same key relate.
fn related(key: &str, a: &str, b: &str) -> bool {
    match key {
        // Any building value is a more or less specific statement of "a building", and any
        // road class names the same street.
        "building" | "highway" => true,
        _ => RELATED_VALUES
            .iter()
            .any(|(k, group)| *k == key && group.contains(&a) && group.contains(&b)),
    }
}

/// Category agreement factor of the tag-similarity formula: 1.0 when every category key the
/// two share has the same value, 0.85 when values differ but are related, 0.4 when any is
/// unrelated, 0.75 when they share no category key.
pub fn category_factor(a: &TagBundle, b: &TagBundle) -> f32 {
    let mut shared = 0;
    let mut factor = 1.0f32;
    for (k, va) in a.iter().filter(|(k, _)| is_category_key(k)) {
        if let Some(vb) = b.get(k) {
            shared += 1;
            if va != vb {
                factor = factor.min(if related(k, va, vb) { 0.85 } else { 0.4 });
            }
        }
    }
    if shared == 0 { 0.75 } else { factor }
}

/// The identifying name of a bundle: `name`, else `brand`, else `short_name`.
fn ident(b: &TagBundle) -> Option<&str> {
    b.get("name")
        .or_else(|| b.get("brand"))
        .or_else(|| b.get("short_name"))
}

/// The tag-similarity matcher (see the crate docs and [`TagSimilarityMatcher::pair_score`]).
#[derive(Default)]
pub struct TagSimilarityMatcher {
    /// Normalised names, cached by raw name (map names repeat across panoramas).
    cache: RwLock<HashMap<String, String>>,
}

impl TagSimilarityMatcher {
    /// A matcher with an empty name cache.
    pub fn new() -> Self {
        Self::default()
    }

    fn normalized(&self, name: &str) -> String {
        if let Ok(c) = self.cache.read()
            && let Some(n) = c.get(name)
        {
            return n.clone();
        }
        let n = names::normalize(name);
        if let Ok(mut c) = self.cache.write() {
            c.insert(name.to_owned(), n.clone());
        }
        n
    }

    /// The score of one pair, in [0, 1]:
    ///
    /// * both named (`name`, else `brand`, else `short_name`): name similarity
    ///   ([`names::similarity`] of normalised names) × [`category_factor`]; names less than
    ///   0.6 similar give at most 0.3. Then house numbers, when both have one: compatible
    ///   adds 0.1 (capped at 1), incompatible halves the score;
    /// * neither named but both with house numbers: compatible gives 0.7 + 0.2 ×
    ///   category factor (×0.5 when both give an `addr:street` less than 0.8 similar),
    ///   incompatible gives 0.1;
    /// * only one named: 0.3 × category factor (an unnamed map object cannot confirm a
    ///   name);
    /// * otherwise (categories only): 0.6 × category factor, below any useful threshold:
    ///   generic objects carry no instance information.
    pub fn pair_score(&self, a: &TagBundle, b: &TagBundle) -> f32 {
        let cat = category_factor(a, b);
        let hn = match (a.get("addr:housenumber"), b.get("addr:housenumber")) {
            (Some(x), Some(y)) => Some(housenumbers_compatible(x, y)),
            _ => None,
        };
        match (ident(a), ident(b)) {
            (Some(na), Some(nb)) => {
                let sim = names::similarity(&self.normalized(na), &self.normalized(nb));
                if sim < 0.6 {
                    return 0.5 * sim;
                }
                let s = sim * cat;
                match hn {
                    Some(true) => (s + 0.1).min(1.0),
                    Some(false) => 0.5 * s,
                    None => s,
                }
            }
            (None, None) => match hn {
                Some(true) => {
                    let street_ok = match (a.get("addr:street"), b.get("addr:street")) {
                        (Some(x), Some(y)) => {
                            names::similarity(&self.normalized(x), &self.normalized(y)) >= 0.8
                        }
                        _ => true,
                    };
                    let s = 0.7 + 0.2 * cat;
                    if street_ok { s } else { 0.5 * s }
                }
                Some(false) => 0.1,
                None => 0.6 * cat,
            },
            _ => 0.3 * cat,
        }
    }
}

/// Fills the annotation × bundle matrix with a pairwise score function.
fn score_pairwise(
    name: &str,
    annotations: &[TagBundle],
    bundles: &[TagBundle],
    scores: &mut [f32],
    pair: impl Fn(&TagBundle, &TagBundle) -> f32,
) -> Result<(), ComponentError> {
    check_scores_len(name, annotations.len(), bundles.len(), scores)?;
    for (a, row) in annotations
        .iter()
        .zip(scores.chunks_mut(bundles.len().max(1)))
    {
        for (b, out) in bundles.iter().zip(row.iter_mut()) {
            *out = pair(a, b);
        }
    }
    Ok(())
}

impl Matcher for TagSimilarityMatcher {
    fn name(&self) -> &str {
        TAG_SIMILARITY
    }

    /// Every pair is scored on its own.
    fn rows_are_independent(&self) -> bool {
        true
    }

    fn score(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        score_pairwise(TAG_SIMILARITY, annotations, bundles, scores, |a, b| {
            self.pair_score(a, b)
        })
    }
}

/// The coarse-class score of one pair: over the annotation's category tags, the fraction
/// the map bundle repeats exactly, or 0 when the two give a shared category key different
/// values (or the annotation has no category tag). Names, brands, addresses and refs are
/// never read.
pub fn coarse_score(a: &TagBundle, b: &TagBundle) -> f32 {
    let mut n = 0u32;
    let mut agree = 0u32;
    for (k, va) in a.iter().filter(|(k, _)| is_category_key(k)) {
        n += 1;
        match b.get(k) {
            Some(vb) if vb == va => agree += 1,
            Some(_) => return 0.0,
            None => {}
        }
    }
    if n == 0 { 0.0 } else { agree as f32 / n as f32 }
}

/// The coarse-class matcher (see the crate docs and [`coarse_score`]).
#[derive(Default)]
pub struct CoarseClassMatcher;

impl Matcher for CoarseClassMatcher {
    fn name(&self) -> &str {
        COARSE
    }

    /// Every pair is scored on its own.
    fn rows_are_independent(&self) -> bool {
        true
    }

    fn score(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        score_pairwise(COARSE, annotations, bundles, scores, coarse_score)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(pairs: &[(&str, &str)]) -> TagBundle {
        TagBundle::pruned(pairs.iter().copied())
    }

    #[test]
    fn the_papers_carnitas_example_matches_and_different_instances_do_not() {
        let m = TagSimilarityMatcher::new();
        let pano = b(&[
            ("amenity", "restaurant"),
            ("name", "Carnitas Don Pedro"),
            ("cuisine", "mexican"),
        ]);
        let osm = b(&[
            ("name", "Don Pedro Carnitas"),
            ("amenity", "cafe"),
            ("addr:housenumber", "1113"),
            ("addr:street", "West 18th Street"),
        ]);
        assert!(
            m.pair_score(&pano, &osm) >= 0.8,
            "{}",
            m.pair_score(&pano, &osm)
        );
        let mcd = b(&[("amenity", "fast_food"), ("name", "McDonald's")]);
        let wendys = b(&[("amenity", "fast_food"), ("name", "Wendy's")]);
        assert!(m.pair_score(&mcd, &wendys) < 0.5);
        let farm = b(&[("landuse", "farmland"), ("name", "Old MacDonald's")]);
        assert!(m.pair_score(&mcd, &farm) < 0.8);
        // House numbers decide between otherwise identical unnamed buildings.
        let h12 = b(&[("building", "house"), ("addr:housenumber", "12")]);
        let h10_14 = b(&[("building", "yes"), ("addr:housenumber", "10-14")]);
        let h13 = b(&[("building", "house"), ("addr:housenumber", "13")]);
        assert!(m.pair_score(&h12, &h10_14) >= 0.8);
        assert!(m.pair_score(&h12, &h13) < 0.2);
        // Generic objects never reach the threshold.
        assert!(m.pair_score(&b(&[("amenity", "bench")]), &b(&[("amenity", "bench")])) < 0.8);
    }

    #[test]
    fn coarse_sees_only_categories() {
        let cafe_a = b(&[("amenity", "cafe"), ("name", "A")]);
        let cafe_b = b(&[("amenity", "cafe"), ("name", "B"), ("building", "yes")]);
        let bar = b(&[("amenity", "bar"), ("name", "A")]);
        assert_eq!(coarse_score(&cafe_a, &cafe_b), 1.0);
        assert_eq!(coarse_score(&cafe_a, &bar), 0.0);
        assert_eq!(coarse_score(&b(&[("name", "A")]), &cafe_a), 0.0);
        let m = CoarseClassMatcher;
        let mut out = vec![0.0; 2];
        m.score(std::slice::from_ref(&cafe_a), &[cafe_b, bar], &mut out)
            .unwrap();
        assert_eq!(out, vec![1.0, 0.0]);
        assert!(m.score(&[cafe_a], &[], &mut out).is_err());
    }
}
