//! Shared test fixtures.

use loci_core::{
    GeoBox, Geometry, LandmarkInput, LandmarkMap, LatLon, LocalFrame, OsmKind, OsmRef, PointM,
    RectM, TagBundle,
};

/// A synthetic town: named shops and cafes with house numbers on a lattice.
pub fn town() -> LandmarkMap {
    let kinds = [
        ("amenity", "cafe"),
        ("shop", "bakery"),
        ("amenity", "restaurant"),
        ("shop", "books"),
    ];
    let words = [
        "Aalto", "Bertta", "Cilla", "Dora", "Eino", "Fanni", "Greta", "Hilla", "Iiro", "Jussi",
    ];
    let mut inputs = Vec::new();
    for i in 0..30 {
        for j in 0..20 {
            let id = (i * 20 + j) as i64;
            let (k, v) = kinds[(i + j) % kinds.len()];
            let name = format!("{} {}", words[i % 10], words[(j * 7 + i) % 10]);
            let hn = format!("{}", 1 + (i * 20 + j) % 97);
            inputs.push(LandmarkInput {
                osm: OsmRef {
                    kind: OsmKind::Node,
                    id,
                },
                geometry: Geometry::Point(PointM::new(i as f64 * 30.0, j as f64 * 30.0)),
                tags: TagBundle::pruned([
                    (k, v),
                    ("name", name.as_str()),
                    ("addr:housenumber", hn.as_str()),
                ]),
            });
        }
    }
    LandmarkMap::new(
        LocalFrame::new(LatLon::new(60.0, 25.0)),
        GeoBox {
            west_deg: 24.99,
            south_deg: 59.99,
            east_deg: 25.01,
            north_deg: 60.01,
        },
        RectM::new(PointM::new(0.0, 0.0), PointM::new(900.0, 600.0)),
        "town".into(),
        inputs,
    )
}
