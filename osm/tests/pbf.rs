//! Builds maps from hand-made PBF files (written by `tests/fixtures/make_fixtures.py` with
//! pyosmium, an independent writer), through the real decoder.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use loci_core::{GeoBox, Geometry, LatLon, OsmKind};
use loci_osm::{BuildOptions, ExtentFrom, OsmError, build_map};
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

#[test]
fn the_extent_says_where_it_came_from_and_the_data_extent_is_reported() {
    let (_, tiny) = build_map(&fixture("tiny.osm.pbf"), &BuildOptions::default()).unwrap();
    assert_eq!(tiny.extent_from, ExtentFrom::Data);
    assert_eq!(tiny.assembly.outside_region, 0);
    // The header box covers node 100 only: the cafe, the building (and the bunker, counted
    // before its tags are pruned) fall outside the region.
    let (map, small) =
        build_map(&fixture("small-header.osm.pbf"), &BuildOptions::default()).unwrap();
    assert_eq!(small.extent_from, ExtentFrom::Header);
    assert!((small.extent.east_deg - 25.0004).abs() < 1e-9);
    assert_eq!(small.assembly.outside_region, 3);
    assert_eq!(map.landmarks().len(), 2);
    let data = small.data_extent.unwrap();
    assert!((data.east_deg - 25.004).abs() < 1e-9 && (data.north_deg - 60.004).abs() < 1e-9);
    // The data's box as --bbox keeps all four.
    let opts = BuildOptions {
        bbox: Some(data),
        ..BuildOptions::default()
    };
    let (map, all) = build_map(&fixture("small-header.osm.pbf"), &opts).unwrap();
    assert_eq!(all.extent_from, ExtentFrom::Bbox);
    assert_eq!(map.landmarks().len(), 4);
}

#[test]
fn an_extent_one_frame_cannot_hold_is_refused_with_its_size() {
    for (w, s, e, n) in [(-180.0, -90.0, 180.0, 90.0), (20.0, 50.0, 40.0, 60.0)] {
        let opts = BuildOptions {
            bbox: Some(GeoBox {
                west_deg: w,
                south_deg: s,
                east_deg: e,
                north_deg: n,
            }),
            ..BuildOptions::default()
        };
        let err = build_map(&fixture("tiny.osm.pbf"), &opts).err().unwrap();
        let msg = err.to_string();
        assert!(matches!(err, OsmError::ExtentTooLarge { .. }), "{msg}");
        assert!(
            msg.contains("from --bbox") && msg.contains("at most 1000 km a side"),
            "{msg}"
        );
    }
}
