//! Builds maps from hand-made PBF files (written by `tests/fixtures/make_fixtures.py` with
//! pyosmium, an independent writer), through the real decoder.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use loci_core::{Geometry, LatLon, OsmKind};
use loci_osm::{BuildOptions, OsmError, build_map};
use std::path::Path;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

#[test]
fn tiny_pbf_gives_a_point_a_polyline_a_building_and_a_park_with_a_hole() {
    let (map, report) = build_map(&fixture("tiny.osm.pbf"), &BuildOptions::default()).unwrap();
    assert_eq!(
        (report.nodes_read, report.ways_read, report.relations_read),
        (25, 5, 1)
    );
    assert_eq!(
        report.assembly.empty_bundle, 1,
        "military=bunker has no vocabulary tag"
    );
    assert_eq!(map.landmarks().len(), 4);
    let find = |kind: OsmKind, id: i64| {
        map.landmarks()
            .iter()
            .find(|l| l.osm.kind == kind && l.osm.id == id)
            .unwrap()
    };
    let cafe = find(OsmKind::Node, 111);
    assert_eq!(
        map.bundle_of(cafe).to_string(),
        "amenity=cafe; name=Kahvila"
    );
    let Geometry::Point(p) = cafe.geometry else {
        panic!("cafe is a point")
    };
    let back = map.frame().to_geo(p);
    assert!((back.lat_deg - 60.001).abs() < 1e-9 && (back.lon_deg - 25.001).abs() < 1e-9);
    assert!(matches!(&find(OsmKind::Way, 1).geometry, Geometry::Polyline(v) if v.len() == 5));
    assert!(
        matches!(&find(OsmKind::Way, 2).geometry, Geometry::Polygons(p) if p[0].exterior.len() == 4)
    );
    let Geometry::Polygons(park) = &find(OsmKind::Relation, 50).geometry else {
        panic!("park is polygons")
    };
    assert_eq!(park.len(), 1);
    assert_eq!(park[0].holes.len(), 1);
    let hole_centre = map.frame().to_local(LatLon::new(60.002, 25.002));
    let body = map.frame().to_local(LatLon::new(60.0005, 25.0035));
    assert!(!park[0].contains(hole_centre) && park[0].contains(body));
}

#[test]
fn a_pbf_without_landmarks_is_an_error_naming_file_and_region() {
    let err = build_map(&fixture("no-landmarks.osm.pbf"), &BuildOptions::default())
        .err()
        .unwrap();
    assert!(matches!(err, OsmError::NoLandmarks { .. }));
    let msg = err.to_string();
    assert!(
        msg.contains("no-landmarks.osm.pbf") && msg.contains("no landmarks in region"),
        "{msg}"
    );
}
