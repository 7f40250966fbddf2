//! Landmarks a panorama can show from afar: the classes, how far each can be seen, and the
//! bearing from an observer to a landmark (docs/far-field.md).
//!
//! The paper assumes every annotated landmark stands in the observer's overhead patch. Some
//! landmarks are seen — and named by a VLM — from hundreds of metres to tens of kilometres
//! away: they rise above the street scene (peaks, towers, masts, chimneys, spires) or are what
//! a place is known for (castles, stadiums, named monuments and attractions). A far
//! annotation seen at a bearing in a north-aligned panorama constrains the observer to a
//! wedge pointing back from each map landmark it may be.
//!
//! Key design decision: **the class is a function of one landmark's own tags** (never of the
//! map around it), so the same rule can serve an expert (which may look at the whole map) and
//! the VLM simulator (which must not).

use crate::frame::PointM;
use crate::tags::TagBundle;

/// A class of landmark visible from afar.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FarClass {
    /// A named `natural=peak|hill|volcano` (or `ridge`): relief of tens to thousands of metres.
    Peak,
    /// `man_made=tower|mast` (communication, observation, bell towers): 20–300 m tall.
    Tower,
    /// `man_made=chimney`: industrial, 30–200 m.
    Chimney,
    /// `man_made=water_tower`: 20–50 m, built on high ground.
    WaterTower,
    /// `man_made=lighthouse`: made to be seen from afar.
    Lighthouse,
    /// `historic=castle|fort`: often on a hill above a town.
    Castle,
    /// `amenity=place_of_worship` or `building=church|cathedral|chapel|mosque|temple`: a spire or
    /// dome above the roofs.
    PlaceOfWorship,
    /// `leisure=stadium` or `building=stadium`: large, lit, named.
    Stadium,
    /// A named `historic=monument` or `tourism=attraction`: what a place is known for.
    Monument,
}

impl FarClass {
    /// Every class, in order.
    pub const ALL: [FarClass; 9] = [
        FarClass::Peak,
        FarClass::Tower,
        FarClass::Chimney,
        FarClass::WaterTower,
        FarClass::Lighthouse,
        FarClass::Castle,
        FarClass::PlaceOfWorship,
        FarClass::Stadium,
        FarClass::Monument,
    ];

    /// Its name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            FarClass::Peak => "peak",
            FarClass::Tower => "tower",
            FarClass::Chimney => "chimney",
            FarClass::WaterTower => "water_tower",
            FarClass::Lighthouse => "lighthouse",
            FarClass::Castle => "castle",
            FarClass::PlaceOfWorship => "place_of_worship",
            FarClass::Stadium => "stadium",
            FarClass::Monument => "monument",
        }
    }

    /// The farthest an observer at street level can see (and a VLM name) a landmark of this
    /// class, metres: a peak's relief shows over tens of kilometres (30 km: the far side of a
    /// county-sized area); a tall tower, mast or lighthouse ~10 km; a chimney or castle above
    /// a town ~6 km; a water tower ~4 km; a spire above the roofs ~2.5 km; a stadium ~2 km; a
    /// monument or attraction ~1 km. Beyond it the bearing expert gives a candidate no weight
    /// (docs/far-field.md "Model").
    pub fn max_range_m(self) -> f64 {
        match self {
            FarClass::Peak => 30_000.0,
            FarClass::Tower | FarClass::Lighthouse => 10_000.0,
            FarClass::Chimney | FarClass::Castle => 6_000.0,
            FarClass::WaterTower => 4_000.0,
            FarClass::PlaceOfWorship => 2_500.0,
            FarClass::Stadium => 2_000.0,
            FarClass::Monument => 1_000.0,
        }
    }
}

/// The far class of a landmark with tags `b`, if any (its own tags only).
pub fn far_class(b: &TagBundle) -> Option<FarClass> {
    let named = b.get("name").is_some();
    let is = |k: &str, vs: &[&str]| b.get(k).is_some_and(|v| vs.contains(&v));
    if named && is("natural", &["peak", "hill", "volcano", "ridge"]) {
        return Some(FarClass::Peak);
    }
    if is("man_made", &["lighthouse"]) {
        return Some(FarClass::Lighthouse);
    }
    if is("man_made", &["tower", "mast"]) {
        return Some(FarClass::Tower);
    }
    if is("man_made", &["chimney"]) {
        return Some(FarClass::Chimney);
    }
    if is("man_made", &["water_tower"]) {
        return Some(FarClass::WaterTower);
    }
    if is("historic", &["castle", "fort"]) {
        return Some(FarClass::Castle);
    }
    if is("amenity", &["place_of_worship"])
        || is(
            "building",
            &["church", "cathedral", "chapel", "mosque", "temple"],
        )
    {
        return Some(FarClass::PlaceOfWorship);
    }
    if is("leisure", &["stadium"]) || is("building", &["stadium"]) {
        return Some(FarClass::Stadium);
    }
    if named && (is("historic", &["monument"]) || is("tourism", &["attraction"])) {
        return Some(FarClass::Monument);
    }
    None
}

/// How many of `map`'s landmarks are far-visible ([`far_class`] and a geometry to aim at),
/// per class name (classes with none left out).
pub fn class_counts(map: &crate::LandmarkMap) -> std::collections::BTreeMap<&'static str, usize> {
    let mut out = std::collections::BTreeMap::new();
    for l in map.landmarks() {
        if let (Some(c), Some(_)) = (far_class(map.bundle_of(l)), l.geometry.anchor()) {
            *out.entry(c.name()).or_insert(0) += 1;
        }
    }
    out
}

/// The bearing from `from` to `to`, degrees clockwise from north in [0, 360) (x east, y
/// north); 0 when the points coincide.
pub fn bearing_deg(from: PointM, to: PointM) -> f64 {
    let b = (to.x - from.x).atan2(to.y - from.y).to_degrees();
    if b < 0.0 { b + 360.0 } else { b }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bundle(pairs: &[(&str, &str)]) -> TagBundle {
        TagBundle::pruned(pairs.iter().copied())
    }

    #[test]
    fn classes_come_from_a_landmarks_own_tags() {
        let peak = bundle(&[("natural", "peak"), ("name", "Drei Schwestern")]);
        assert_eq!(far_class(&peak), Some(FarClass::Peak));
        assert_eq!(far_class(&bundle(&[("natural", "peak")])), None);
        assert_eq!(
            far_class(&bundle(&[("man_made", "mast")])),
            Some(FarClass::Tower)
        );
        assert_eq!(
            far_class(&bundle(&[("building", "church")])),
            Some(FarClass::PlaceOfWorship)
        );
        assert_eq!(
            far_class(&bundle(&[("historic", "castle"), ("name", "Gutenberg")])),
            Some(FarClass::Castle)
        );
        assert_eq!(far_class(&bundle(&[("amenity", "cafe")])), None);
        assert_eq!(far_class(&bundle(&[("historic", "monument")])), None);
        for c in FarClass::ALL {
            assert!(c.max_range_m() >= 1000.0, "{}", c.name());
        }
    }

    #[test]
    fn bearings_are_clockwise_from_north() {
        let o = PointM::new(0.0, 0.0);
        let b = |x, y| bearing_deg(o, PointM::new(x, y));
        assert!((b(0.0, 1.0) - 0.0).abs() < 1e-12);
        assert!((b(1.0, 0.0) - 90.0).abs() < 1e-12);
        assert!((b(0.0, -1.0) - 180.0).abs() < 1e-12);
        assert!((b(-1.0, 0.0) - 270.0).abs() < 1e-12);
        assert!((b(1.0, 1.0) - 45.0).abs() < 1e-12);
    }
}
