//! How the simulator chooses what a VLM notices and how it *describes* it: in the map's tag
//! language, but in its own words — not a copy of the map's tags.
//!
//! **Salience** ([`salience`]) depends on a landmark's own tags alone: what the extraction
//! prompt asks for (names, brands, house numbers, signage categories) and what it excludes
//! (traffic signals, lamps, trees, benches, unnamed roads, land use and generic buildings).
//! Nothing map-wide enters it — in particular not how many map landmarks share the tags,
//! which a VLM cannot know and which the MSM expert's uniqueness weight rewards.
//!
//! **Description** ([`describe`]) follows a [`DescribeStyle`], each rule with its source
//! (docs/fidelity.md, row 24):
//! - *confusable categories and keys* — the paper's own example is an OSM `amenity=cafe`
//!   "Don Pedro Carnitas" annotated `amenity=restaurant` "Carnitas Don Pedro"; the same happens
//!   across keys (`shop=bakery` seen as `amenity=cafe`, `shop=chemist` as `amenity=pharmacy`);
//! - *guessed building types* — a VLM types a building the map only knows as `building=yes`;
//! - *names* — re-ordered and abbreviated (the paper's example), partial (a word left out),
//!   cased or without diacritics, a one-letter misreading ([`crate::noise::noisy_name`]), and
//!   the brand on the sign for the name;
//! - *few addresses* — house numbers are reported for some landmarks only;
//! - *tags the map lacks* — a guessed `cuisine` or `building:levels`;
//! - minor mistakes ([`crate::noise::minor_mistake`]) and hallucinations are added by the
//!   extractor at the rates of the paper's human evaluation.
//!
//! Styles are presets with their own parameters: `verbose` (the default, held out from the
//! shipped matcher's training), `terse` (the style the shipped matcher is trained on) and
//! `verbatim` (the former simulator: map tags copied, only names noisy — for ablations).

use crate::noise;
use loci_core::tags::is_category_key;
use loci_core::{TagBundle, ValueError};
use rand::Rng;
use rand::seq::IndexedRandom;

/// The parameters of one way of describing landmarks (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DescribeStyle {
    /// The preset's name.
    pub name: &'static str,
    /// Probability of surface noise in a name (order, abbreviation, case, diacritics, typo).
    pub p_name_noise: f64,
    /// Probability that a name of several words loses one.
    pub p_partial_name: f64,
    /// Probability that the brand is reported as the name (when the map has a brand).
    pub p_brand_for_name: f64,
    /// Probability that a mapped house number is reported.
    pub p_keep_housenumber: f64,
    /// Probability that each other non-category, non-name tag is reported.
    pub p_keep_other_tag: f64,
    /// Probability that a category is reported as a confusable one (same or another key).
    pub p_category_confusion: f64,
    /// Probability that a `building=yes` is reported with a guessed type.
    pub p_building_guess: f64,
    /// Probability of a tag the map lacks (a guessed `cuisine` or `building:levels`).
    pub p_extra_tag: f64,
}

/// A model that describes at length: more tags, typed buildings, guessed details. The
/// default style, and held out from the shipped matcher's training.
pub const VERBOSE: DescribeStyle = DescribeStyle {
    name: "verbose",
    p_name_noise: 0.25,
    p_partial_name: 0.10,
    p_brand_for_name: 0.20,
    p_keep_housenumber: 0.60,
    p_keep_other_tag: 0.45,
    p_category_confusion: 0.15,
    p_building_guess: 0.70,
    p_extra_tag: 0.40,
};

/// A model that answers briefly: the category and the name, few addresses, brands for
/// names. The style the shipped matcher is trained on.
pub const TERSE: DescribeStyle = DescribeStyle {
    name: "terse",
    p_name_noise: 0.35,
    p_partial_name: 0.20,
    p_brand_for_name: 0.60,
    p_keep_housenumber: 0.35,
    p_keep_other_tag: 0.15,
    p_category_confusion: 0.20,
    p_building_guess: 0.30,
    p_extra_tag: 0.05,
};

/// The former simulator: the map's tags copied (category and name always, house numbers at
/// 0.8, other tags at 0.5), only names noisy. For ablations and exact-copy tests.
pub const VERBATIM: DescribeStyle = DescribeStyle {
    name: "verbatim",
    p_name_noise: 0.30,
    p_partial_name: 0.0,
    p_brand_for_name: 0.0,
    p_keep_housenumber: 0.80,
    p_keep_other_tag: 0.50,
    p_category_confusion: 0.0,
    p_building_guess: 0.0,
    p_extra_tag: 0.0,
};

/// Every preset, by name.
pub const STYLES: [DescribeStyle; 3] = [VERBOSE, TERSE, VERBATIM];

impl Default for DescribeStyle {
    fn default() -> Self {
        VERBOSE
    }
}

impl DescribeStyle {
    /// The preset `name`; an unknown name lists the known ones.
    pub fn by_name(name: &str) -> Result<DescribeStyle, ValueError> {
        STYLES
            .iter()
            .copied()
            .find(|s| s.name == name)
            .ok_or_else(|| ValueError::UnknownName {
                what: "description style",
                got: name.to_owned(),
                known: STYLES.map(|s| s.name).join(", "),
            })
    }

    /// Every probability in [0, 1]; the first that is not is named.
    pub fn validate(&self) -> Result<(), ValueError> {
        for (k, v) in [
            ("p_name_noise", self.p_name_noise),
            ("p_partial_name", self.p_partial_name),
            ("p_brand_for_name", self.p_brand_for_name),
            ("p_keep_housenumber", self.p_keep_housenumber),
            ("p_keep_other_tag", self.p_keep_other_tag),
            ("p_category_confusion", self.p_category_confusion),
            ("p_building_guess", self.p_building_guess),
            ("p_extra_tag", self.p_extra_tag),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(ValueError::out_of_range(k, v, "not a probability"));
            }
        }
        Ok(())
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

/// Keys of things that carry signs (the prompt's "branded locations").
const SIGNAGE_KEYS: [&str; 7] = [
    "amenity", "shop", "tourism", "leisure", "historic", "office", "craft",
];

/// How likely a VLM is to report a landmark it can see, from the landmark's own tags alone
/// (0: the prompt excludes it): `1 + 3·named + 1.5·house number + 1·signage category`.
pub fn salience(b: &TagBundle) -> f64 {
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
    let signage = SIGNAGE_KEYS.iter().any(|k| b.get(k).is_some());
    1.0 + 3.0 * f64::from(u8::from(named))
        + 1.5 * f64::from(u8::from(hn))
        + f64::from(u8::from(signage))
}

/// Categories a VLM confuses across keys (`key=value` groups).
const CROSS_KEY: [&[(&str, &str)]; 5] = [
    &[("shop", "bakery"), ("amenity", "cafe")],
    &[("shop", "chemist"), ("amenity", "pharmacy")],
    &[("amenity", "pub"), ("craft", "brewery")],
    &[("tourism", "museum"), ("amenity", "arts_centre")],
    &[("office", "company"), ("building", "commercial")],
];

/// Building types a VLM guesses for a `building=yes`.
const GUESSED_BUILDINGS: [&str; 6] = [
    "apartments",
    "house",
    "commercial",
    "retail",
    "residential",
    "office",
];

/// Cuisines a VLM guesses for an eatery whose map entry has none.
const GUESSED_CUISINES: [&str; 7] = [
    "pizza",
    "burger",
    "coffee_shop",
    "italian",
    "asian",
    "regional",
    "kebab",
];

fn confuse_category(tags: &mut [(String, String)], rng: &mut impl Rng) {
    for (k, v) in tags.iter_mut() {
        if !is_category_key(k) {
            continue;
        }
        if let Some(group) = noise::CONFUSABLE
            .iter()
            .find(|(ck, g)| ck == k && g.contains(&v.as_str()))
            .map(|(_, g)| *g)
        {
            let others: Vec<&&str> = group.iter().filter(|g| **g != v.as_str()).collect();
            if let Some(o) = others.choose(rng) {
                *v = (**o).to_owned();
            }
            return;
        }
        if let Some(group) = CROSS_KEY
            .iter()
            .find(|g| g.iter().any(|(gk, gv)| gk == k && gv == v))
        {
            let others: Vec<&(&str, &str)> = group
                .iter()
                .filter(|(gk, gv)| !(gk == k && gv == v))
                .collect();
            if let Some((nk, nv)) = others.choose(rng) {
                *k = (*nk).to_owned();
                *v = (*nv).to_owned();
            }
            return;
        }
    }
}

fn describe_name(
    name: &str,
    brand: Option<&str>,
    style: &DescribeStyle,
    rng: &mut impl Rng,
) -> String {
    if let Some(b) = brand
        && rng.random::<f64>() < style.p_brand_for_name
    {
        return b.to_owned();
    }
    let mut n = name.to_owned();
    let words: Vec<&str> = name.split_whitespace().collect();
    if words.len() >= 2 && rng.random::<f64>() < style.p_partial_name {
        let drop = rng.random_range(0..words.len());
        n = words
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != drop)
            .map(|(_, w)| *w)
            .collect::<Vec<_>>()
            .join(" ");
    }
    if rng.random::<f64>() < style.p_name_noise {
        n = noise::noisy_name(&n, rng);
    }
    n
}

/// What a VLM in `style` reports of a landmark with tags `b` (see the module docs): the
/// category and the name always (in the style's manner), house numbers and other tags at the
/// style's rates, then a confusable category, a guessed building type or a tag the map lacks
/// at theirs. Minor mistakes are applied separately ([`noise::minor_mistake`]).
pub fn describe(b: &TagBundle, style: &DescribeStyle, rng: &mut impl Rng) -> Vec<(String, String)> {
    let brand = b.get("brand");
    let mut out = Vec::new();
    for (k, v) in b.iter() {
        let keep = if is_category_key(k) || k == "name" {
            true
        } else if k == "addr:housenumber" {
            rng.random::<f64>() < style.p_keep_housenumber
        } else {
            rng.random::<f64>() < style.p_keep_other_tag
        };
        if keep {
            let v = if k == "name" {
                describe_name(v, brand, style, rng)
            } else {
                v.to_owned()
            };
            out.push((k.to_owned(), v));
        }
    }
    if b.get("name").is_none()
        && let Some(br) = brand
        && rng.random::<f64>() < style.p_brand_for_name
    {
        out.push(("name".into(), br.to_owned()));
    }
    if rng.random::<f64>() < style.p_category_confusion {
        confuse_category(&mut out, rng);
    }
    if rng.random::<f64>() < style.p_building_guess
        && let Some((_, v)) = out.iter_mut().find(|(k, v)| k == "building" && v == "yes")
        && let Some(g) = GUESSED_BUILDINGS.choose(rng)
    {
        *v = (*g).to_owned();
    }
    if rng.random::<f64>() < style.p_extra_tag {
        let has = |out: &[(String, String)], key: &str| out.iter().any(|(k, _)| k == key);
        let eatery = out.iter().any(|(k, v)| {
            k == "amenity" && ["restaurant", "cafe", "fast_food"].contains(&v.as_str())
        });
        if eatery && !has(&out, "cuisine") {
            if let Some(c) = GUESSED_CUISINES.choose(rng) {
                out.push(("cuisine".into(), (*c).to_owned()));
            }
        } else if has(&out, "building") && !has(&out, "building:levels") {
            out.push((
                "building:levels".into(),
                rng.random_range(2..=6).to_string(),
            ));
        }
    }
    out
}

/// Generic categories a VLM reports when it hallucinates a landmark.
const HALLUCINATED: [(&str, &str); 10] = [
    ("amenity", "parking"),
    ("amenity", "restaurant"),
    ("amenity", "cafe"),
    ("amenity", "fast_food"),
    ("amenity", "bank"),
    ("shop", "convenience"),
    ("shop", "supermarket"),
    ("shop", "clothes"),
    ("tourism", "hotel"),
    ("office", "company"),
];

/// Words of the names a hallucinating VLM makes up.
const NAME_WORDS: [&str; 12] = [
    "Central", "City", "Corner", "Royal", "Star", "Golden", "Park", "Express", "Plaza", "Garden",
    "Station", "Market",
];

/// A landmark that is not there (the human evaluation's "invalid"), made without the map: a
/// generic category, or a category the VLM saw (`seen`, a visible landmark's tags) with a
/// made-up name.
pub fn hallucinate(seen: Option<&TagBundle>, rng: &mut impl Rng) -> Vec<(String, String)> {
    let category = seen
        .filter(|_| rng.random::<bool>())
        .and_then(|b| b.iter().find(|(k, _)| is_category_key(k)))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .or_else(|| {
            HALLUCINATED
                .choose(rng)
                .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
        });
    let mut out: Vec<(String, String)> = category.into_iter().collect();
    if rng.random::<bool>() {
        let a = NAME_WORDS.choose(rng).copied().unwrap_or("City");
        let b = NAME_WORDS.choose(rng).copied().unwrap_or("Market");
        out.push(("name".into(), format!("{a} {b}")));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn b(pairs: &[(&str, &str)]) -> TagBundle {
        TagBundle::pruned(pairs.iter().copied())
    }

    #[test]
    fn salience_reads_the_landmarks_own_tags_only() {
        assert_eq!(salience(&b(&[("natural", "tree")])), 0.0);
        assert_eq!(salience(&b(&[("building", "yes")])), 0.0);
        assert_eq!(salience(&b(&[("highway", "residential")])), 0.0);
        let cafe = salience(&b(&[("amenity", "cafe")]));
        let named = salience(&b(&[("amenity", "cafe"), ("name", "Sävy")]));
        let street = salience(&b(&[("highway", "residential"), ("name", "Annankatu")]));
        assert_eq!((cafe, named, street), (2.0, 5.0, 4.0));
    }

    #[test]
    fn styles_describe_rather_than_copy_and_verbatim_copies() {
        let shop = b(&[
            ("amenity", "cafe"),
            ("name", "Don Pedro Carnitas"),
            ("brand", "Don Pedro"),
            ("addr:housenumber", "12"),
            ("building", "yes"),
            ("opening_hours", "Mo-Fr 08:00-18:00"),
        ]);
        let copied =
            |t: &[(String, String)]| t.iter().all(|(k, v)| shop.get(k).is_some_and(|m| m == v));
        for style in [VERBOSE, TERSE] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let (mut differs, mut restaurant, mut brand_name, mut typed) = (0, 0, 0, 0);
            for _ in 0..2000 {
                let t = describe(&shop, &style, &mut rng);
                differs += usize::from(!copied(&t));
                restaurant += usize::from(t.iter().any(|(k, v)| k == "amenity" && v != "cafe"));
                brand_name += usize::from(t.iter().any(|(k, v)| k == "name" && v == "Don Pedro"));
                typed += usize::from(t.iter().any(|(k, v)| k == "building" && v != "yes"));
            }
            // Each rule fires near its rate.
            let near = |n: usize, p: f64| ((n as f64 / 2000.0) - p).abs() < 0.05;
            assert!(
                near(restaurant, style.p_category_confusion),
                "{}: {restaurant}",
                style.name
            );
            assert!(
                near(brand_name, style.p_brand_for_name),
                "{}: {brand_name}",
                style.name
            );
            assert!(
                near(typed, style.p_building_guess),
                "{}: {typed}",
                style.name
            );
            assert!(differs > 1000, "{}: {differs}", style.name);
        }
        // Verbatim only drops tags and perturbs names.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for _ in 0..200 {
            let t = describe(&shop, &VERBATIM, &mut rng);
            assert!(
                t.iter()
                    .all(|(k, v)| k == "name" || shop.get(k) == Some(v.as_str())),
                "{t:?}"
            );
        }
        assert!(
            DescribeStyle::by_name("chatty")
                .unwrap_err()
                .to_string()
                .contains("verbose, terse, verbatim")
        );
    }

    #[test]
    fn hallucinations_need_no_map() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let seen = b(&[("shop", "bakery"), ("name", "Fazer")]);
        for _ in 0..100 {
            let t = hallucinate(Some(&seen), &mut rng);
            assert!(!t.is_empty());
            assert!(t.iter().all(|(k, v)| k != "name" || v != "Fazer"), "{t:?}");
        }
    }
}
