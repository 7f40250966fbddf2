//! OSM-style tags, the 108-key vocabulary and tag bundles.
//!
//! A *tag bundle* is the set of `key=value` pairs that describes one landmark, pruned to the
//! classifier's key vocabulary ([`VOCABULARY`]) and sorted by key index. Map landmarks and
//! panorama annotations use the same type, so a matcher compares like with like.

use serde::{Deserialize, Serialize};

/// The 108 keys of the correspondence classifier's key vocabulary, in index order
/// (docs/method.md, "Landmarks from OpenStreetMap"). The index of a key is its position here;
/// tags with any other key are pruned on both the map side and the panorama side.
pub const VOCABULARY: [&str; 108] = [
    "access",
    "addr:housenumber",
    "addr:street",
    "advertising",
    "amenity",
    "architect",
    "architecture",
    "artwork",
    "artwork_type",
    "banner",
    "barrier",
    "beauty",
    "bicycle_parking",
    "brand",
    "brewery",
    "bridge",
    "bridge:structure",
    "bridge:type",
    "building",
    "building:architecture",
    "building:levels",
    "building:part",
    "building:use",
    "construction",
    "covered",
    "craft",
    "crane:type",
    "crossing",
    "crossing:barrier",
    "cuisine",
    "cycleway",
    "denomination",
    "description",
    "design",
    "drive_through",
    "embankment",
    "emergency",
    "entrance",
    "facade",
    "fence",
    "fence_type",
    "fenced",
    "fire_escape",
    "fire_hydrant:type",
    "footway",
    "garden:type",
    "handrail",
    "healthcare",
    "heritage",
    "highway",
    "historic",
    "industrial",
    "information",
    "inscription",
    "junction",
    "lamp_mount",
    "lamp_type",
    "landuse",
    "lanes",
    "leisure",
    "levels",
    "light_source",
    "man_made",
    "mast:type",
    "maxheight",
    "maxspeed",
    "memorial",
    "mural",
    "name",
    "natural",
    "office",
    "oneway",
    "operator",
    "outdoor_seating",
    "parking",
    "phone",
    "power",
    "public_transport",
    "railway",
    "recycling_type",
    "ref",
    "religion",
    "residential",
    "roof:shape",
    "service",
    "shelter",
    "shelter_type",
    "shop",
    "short_name",
    "social_facility",
    "sport",
    "station",
    "street_lamp",
    "style",
    "substation",
    "support",
    "theatre:type",
    "tourism",
    "tower:type",
    "traffic_calming",
    "traffic_sign",
    "tunnel",
    "type",
    "vending",
    "wall",
    "waste",
    "water",
    "waterway",
];

/// Keys that make an OSM element a landmark: an element is kept when it carries at least one
/// of them (docs/method.md). Some (`geological`, `military`) are not in [`VOCABULARY`]; such an
/// element is still a landmark candidate but is dropped if its pruned bundle ends up empty.
pub const PRIMARY_KEYS: [&str; 19] = [
    "amenity",
    "building",
    "craft",
    "emergency",
    "geological",
    "highway",
    "historic",
    "landuse",
    "leisure",
    "man_made",
    "military",
    "natural",
    "office",
    "power",
    "public_transport",
    "railway",
    "shop",
    "tourism",
    "waterway",
];

/// Category keys: what a rendered (rasterized) OSM map keeps of a landmark — its kind, never
/// its name, brand, address or reference. The primary keys that are in the vocabulary plus
/// `barrier` and `waterway`.
pub const CATEGORY_KEYS: [&str; 18] = [
    "amenity",
    "barrier",
    "building",
    "craft",
    "emergency",
    "highway",
    "historic",
    "landuse",
    "leisure",
    "man_made",
    "natural",
    "office",
    "power",
    "public_transport",
    "railway",
    "shop",
    "tourism",
    "waterway",
];

/// True when `key` is one of the [`CATEGORY_KEYS`].
pub fn is_category_key(key: &str) -> bool {
    CATEGORY_KEYS.contains(&key)
}

/// Parses a house number as an inclusive range: `"12"` → (12, 12), `"10-14"` → (10, 14).
/// Anything else (`"12A"`, `"12;14"`, empty) is `None` (docs/method.md, cross features).
pub fn parse_housenumber(s: &str) -> Option<(u64, u64)> {
    let s = s.trim();
    let num = |t: &str| -> Option<u64> {
        let t = t.trim();
        (!t.is_empty() && t.bytes().all(|b| b.is_ascii_digit())).then(|| t.parse().ok())?
    };
    match s.split_once('-') {
        Some((a, b)) => {
            let (a, b) = (num(a)?, num(b)?);
            Some((a.min(b), a.max(b)))
        }
        None => num(s).map(|n| (n, n)),
    }
}

/// House-number compatibility: true iff both parse (as numbers or ranges `a-b`) and the
/// ranges overlap (docs/method.md, the fourth cross feature).
pub fn housenumbers_compatible(a: &str, b: &str) -> bool {
    match (parse_housenumber(a), parse_housenumber(b)) {
        (Some((a0, a1)), Some((b0, b1))) => a0 <= b1 && b0 <= a1,
        _ => false,
    }
}

/// Index of `key` in [`VOCABULARY`], or `None` when the key is not in the vocabulary.
pub fn key_index(key: &str) -> Option<u8> {
    // The vocabulary is sorted bytewise, so a binary search is exact.
    VOCABULARY
        .binary_search(&key)
        .ok()
        .and_then(|i| u8::try_from(i).ok())
}

/// True when `key` is one of the [`PRIMARY_KEYS`].
pub fn is_primary_key(key: &str) -> bool {
    PRIMARY_KEYS.contains(&key)
}

/// One `key=value` tag whose key is in the vocabulary.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Tag {
    /// Index of the key in [`VOCABULARY`] (0..108).
    pub key_index: u8,
    /// The value, as written in the source (not normalised).
    pub value: String,
}

impl Tag {
    /// The key as a string.
    pub fn key(&self) -> &'static str {
        VOCABULARY[usize::from(self.key_index)]
    }
}

/// A pruned, sorted set of tags describing one landmark or one panorama annotation.
///
/// Invariants: every key is in [`VOCABULARY`]; tags are sorted by key index; a key appears at
/// most once. Two bundles are equal exactly when they hold the same `key=value` pairs.
#[derive(Clone, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct TagBundle {
    tags: Vec<Tag>,
}

/// What [`TagBundle::from_pairs`] dropped while pruning.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PruneReport {
    /// Keys not in the vocabulary, in input order.
    pub dropped_keys: Vec<String>,
    /// Keys that appeared more than once (the first value is kept).
    pub duplicate_keys: Vec<String>,
}

impl TagBundle {
    /// Builds a bundle from raw `key=value` pairs, keeping only vocabulary keys. Empty values
    /// are dropped like unknown keys. Returns the bundle and what was pruned.
    pub fn from_pairs<K, V, I>(pairs: I) -> (TagBundle, PruneReport)
    where
        K: AsRef<str>,
        V: AsRef<str>,
        I: IntoIterator<Item = (K, V)>,
    {
        let mut report = PruneReport::default();
        let mut tags: Vec<Tag> = Vec::new();
        for (k, v) in pairs {
            let (k, v) = (k.as_ref(), v.as_ref());
            match key_index(k) {
                Some(key_index) if !v.is_empty() => {
                    if tags.iter().any(|t| t.key_index == key_index) {
                        report.duplicate_keys.push(k.to_owned());
                    } else {
                        tags.push(Tag {
                            key_index,
                            value: v.to_owned(),
                        });
                    }
                }
                _ => report.dropped_keys.push(k.to_owned()),
            }
        }
        tags.sort();
        (TagBundle { tags }, report)
    }

    /// Like [`TagBundle::from_pairs`] but discards the report.
    pub fn pruned<K, V, I>(pairs: I) -> TagBundle
    where
        K: AsRef<str>,
        V: AsRef<str>,
        I: IntoIterator<Item = (K, V)>,
    {
        Self::from_pairs(pairs).0
    }

    /// The tags, sorted by key index.
    pub fn tags(&self) -> &[Tag] {
        &self.tags
    }

    /// Number of tags.
    pub fn len(&self) -> usize {
        self.tags.len()
    }

    /// True when the bundle holds no tag.
    pub fn is_empty(&self) -> bool {
        self.tags.is_empty()
    }

    /// The value of `key`, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        let idx = key_index(key)?;
        self.tags
            .binary_search_by_key(&idx, |t| t.key_index)
            .ok()
            .map(|i| self.tags[i].value.as_str())
    }

    /// Iterates `(key, value)` pairs in key-index order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &str)> {
        self.tags.iter().map(|t| (t.key(), t.value.as_str()))
    }
}

impl std::fmt::Display for TagBundle {
    /// Formats as `k=v; k=v`, the line format of the teacher prompt.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, (k, v)) in self.iter().enumerate() {
            if i > 0 {
                f.write_str("; ")?;
            }
            write!(f, "{k}={v}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vocabulary_is_sorted_unique_and_has_108_keys() {
        assert_eq!(VOCABULARY.len(), 108);
        for w in VOCABULARY.windows(2) {
            assert!(w[0] < w[1], "{} !< {}", w[0], w[1]);
        }
        assert_eq!(key_index("access"), Some(0));
        assert_eq!(key_index("waterway"), Some(107));
        assert_eq!(key_index("name"), Some(68));
        assert_eq!(key_index("geological"), None);
    }

    #[test]
    fn pruning_keeps_vocabulary_keys_sorted_and_reports_the_rest() {
        let (b, report) = TagBundle::from_pairs([
            ("name", "Kamppi"),
            ("wikidata", "Q123"),
            ("amenity", "cafe"),
            ("amenity", "bar"),
            ("shop", ""),
        ]);
        assert_eq!(b.to_string(), "amenity=cafe; name=Kamppi");
        assert_eq!(b.get("name"), Some("Kamppi"));
        assert_eq!(b.get("shop"), None);
        assert_eq!(report.dropped_keys, vec!["wikidata", "shop"]);
        assert_eq!(report.duplicate_keys, vec!["amenity"]);
    }

    #[test]
    fn house_numbers_follow_the_cross_feature_rule() {
        assert!(housenumbers_compatible("12", "12"));
        assert!(housenumbers_compatible("10-14", "12"));
        assert!(housenumbers_compatible("14-10", "9-10"));
        assert!(!housenumbers_compatible("12", "13"));
        assert!(!housenumbers_compatible("12A", "12A"));
        assert!(!housenumbers_compatible("", "1"));
        assert!(CATEGORY_KEYS.iter().all(|k| key_index(k).is_some()));
        assert!(CATEGORY_KEYS.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn bundles_with_same_pairs_in_any_order_are_equal() {
        let a = TagBundle::pruned([("name", "X"), ("building", "yes")]);
        let b = TagBundle::pruned([("building", "yes"), ("name", "X")]);
        assert_eq!(a, b);
    }
}
