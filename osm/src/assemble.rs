//! Assembly of decoded OSM records into landmark inputs: coordinates resolved, rings
//! joined, holes assigned, tags pruned, geometry projected into the local frame.

use loci_core::tags::is_primary_key;
use loci_core::{
    GeoBox, Geometry, LandmarkInput, LatLon, LocalFrame, OsmKind, OsmRef, PointM, Polygon,
    TagBundle, geometry::ring_contains,
};

/// Raw tags of an element, as read.
pub type RawTags = Vec<(String, String)>;

/// A landmark-candidate node.
#[derive(Clone, Debug, PartialEq)]
pub struct RawNode {
    /// OSM id.
    pub id: i64,
    /// Position.
    pub position: LatLon,
    /// All tags as read.
    pub tags: RawTags,
}

/// A way: its node references and, for landmark candidates, its tags.
#[derive(Clone, Debug, PartialEq)]
pub struct RawWay {
    /// OSM id.
    pub id: i64,
    /// Node ids in order.
    pub refs: Vec<i64>,
    /// Tags as read (left empty for ways that are not landmark candidates).
    pub tags: RawTags,
}

/// A `type=multipolygon` relation that is a landmark candidate.
#[derive(Clone, Debug, PartialEq)]
pub struct RawRelation {
    /// OSM id.
    pub id: i64,
    /// Tags as read.
    pub tags: RawTags,
    /// Way members: (way id, is the role `inner`). Roles other than `inner` count as outer.
    pub way_members: Vec<(i64, bool)>,
}

/// Everything assembly needs from a file.
#[derive(Clone, Debug, Default)]
pub struct Records {
    /// Every node's coordinates, sorted by id after [`Records::finish`].
    pub coords: Vec<(i64, LatLon)>,
    /// Nodes carrying a primary key.
    pub nodes: Vec<RawNode>,
    /// Every way (relations need untagged member ways too), sorted by id after
    /// [`Records::finish`].
    pub ways: Vec<RawWay>,
    /// Multipolygon relations carrying a primary key.
    pub relations: Vec<RawRelation>,
    /// Bounding box from the file header, if any.
    pub header_bbox: Option<GeoBox>,
    /// Nodes read.
    pub node_count: usize,
    /// Relations read (of any type).
    pub relation_count: usize,
}

impl Records {
    /// Merges another block's records into this one.
    pub fn merge(&mut self, mut other: Records) {
        self.coords.append(&mut other.coords);
        self.nodes.append(&mut other.nodes);
        self.ways.append(&mut other.ways);
        self.relations.append(&mut other.relations);
        self.header_bbox = self.header_bbox.or(other.header_bbox);
        self.node_count += other.node_count;
        self.relation_count += other.relation_count;
    }

    /// Sorts lookup tables; call once after the last merge.
    pub fn finish(&mut self) {
        self.coords.sort_unstable_by_key(|c| c.0);
        self.ways.sort_unstable_by_key(|w| w.id);
        self.nodes.sort_unstable_by_key(|n| n.id);
        self.relations.sort_unstable_by_key(|r| r.id);
    }

    fn coord(&self, id: i64) -> Option<LatLon> {
        self.coords
            .binary_search_by_key(&id, |c| c.0)
            .ok()
            .map(|i| self.coords[i].1)
    }

    fn way(&self, id: i64) -> Option<&RawWay> {
        self.ways
            .binary_search_by_key(&id, |w| w.id)
            .ok()
            .map(|i| &self.ways[i])
    }

    /// Bounding box of all node coordinates.
    pub fn data_bbox(&self) -> Option<GeoBox> {
        let first = self.coords.first()?.1;
        let mut b = GeoBox {
            west_deg: first.lon_deg,
            south_deg: first.lat_deg,
            east_deg: first.lon_deg,
            north_deg: first.lat_deg,
        };
        for (_, p) in &self.coords {
            b.west_deg = b.west_deg.min(p.lon_deg);
            b.east_deg = b.east_deg.max(p.lon_deg);
            b.south_deg = b.south_deg.min(p.lat_deg);
            b.north_deg = b.north_deg.max(p.lat_deg);
        }
        Some(b)
    }
}

/// True when the raw tags hold one of the primary keys.
pub fn has_primary_key(tags: &[(String, String)]) -> bool {
    tags.iter().any(|(k, _)| is_primary_key(k))
}

/// What assembly kept and dropped.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AssemblyStats {
    /// Candidate elements (primary key present) by kind: nodes, ways, relations.
    pub candidates: [usize; 3],
    /// Elements outside the region.
    pub outside_region: usize,
    /// Elements whose pruned bundle was empty.
    pub empty_bundle: usize,
    /// Ways with at least one node reference missing from the file.
    pub ways_missing_nodes: usize,
    /// Ways with fewer than two resolvable coordinates.
    pub degenerate_ways: usize,
    /// Relations that produced no closed outer ring.
    pub relations_without_polygon: usize,
    /// Member rings that could not be closed (members missing from an extract, broken data).
    pub unclosed_rings: usize,
    /// Inner rings that lie in no outer ring.
    pub orphan_inner_rings: usize,
    /// Closed member rings dropped because a node is missing from the file.
    pub rings_missing_nodes: usize,
}

/// Assembles landmark inputs from `records` in `region`, projected with `frame`.
pub fn assemble(
    records: &Records,
    region: &GeoBox,
    frame: &LocalFrame,
) -> (Vec<LandmarkInput>, AssemblyStats) {
    let mut stats = AssemblyStats::default();
    let mut out = Vec::new();
    let mut keep = |osm: OsmRef, tags: &RawTags, geometry: Geometry, stats: &mut AssemblyStats| {
        let bundle = TagBundle::pruned(tags.iter().map(|(k, v)| (k.as_str(), v.as_str())));
        if bundle.is_empty() {
            stats.empty_bundle += 1;
        } else {
            out.push(LandmarkInput {
                osm,
                geometry,
                tags: bundle,
            });
        }
    };

    for n in &records.nodes {
        stats.candidates[0] += 1;
        if !region.contains(n.position) {
            stats.outside_region += 1;
            continue;
        }
        let osm = OsmRef {
            kind: OsmKind::Node,
            id: n.id,
        };
        keep(
            osm,
            &n.tags,
            Geometry::Point(frame.to_local(n.position)),
            &mut stats,
        );
    }

    for w in records.ways.iter().filter(|w| has_primary_key(&w.tags)) {
        stats.candidates[1] += 1;
        if let Some(geometry) = way_geometry(w, records, region, frame, &mut stats) {
            let osm = OsmRef {
                kind: OsmKind::Way,
                id: w.id,
            };
            keep(osm, &w.tags, geometry, &mut stats);
        }
    }

    for r in &records.relations {
        stats.candidates[2] += 1;
        if let Some(polygons) = relation_polygons(r, records, region, frame, &mut stats) {
            let osm = OsmRef {
                kind: OsmKind::Relation,
                id: r.id,
            };
            keep(osm, &r.tags, Geometry::Polygons(polygons), &mut stats);
        }
    }
    (out, stats)
}

/// The geometry of way `w` (a polygon when closed, else a polyline), or `None` — counted in
/// `stats` — when it has under two known nodes or lies outside `region`.
fn way_geometry(
    w: &RawWay,
    records: &Records,
    region: &GeoBox,
    frame: &LocalFrame,
    stats: &mut AssemblyStats,
) -> Option<Geometry> {
    let coords: Vec<LatLon> = w.refs.iter().filter_map(|&r| records.coord(r)).collect();
    if coords.len() < w.refs.len() {
        stats.ways_missing_nodes += 1;
    }
    if coords.len() < 2 {
        stats.degenerate_ways += 1;
        return None;
    }
    if !coords.iter().any(|&p| region.contains(p)) {
        stats.outside_region += 1;
        return None;
    }
    let mut pts: Vec<PointM> = coords.iter().map(|&p| frame.to_local(p)).collect();
    let closed = w.refs.len() >= 4 && w.refs.first() == w.refs.last() && pts.len() >= 4;
    let geometry = if closed {
        pts.pop();
        Geometry::Polygons(vec![Polygon {
            exterior: pts,
            holes: vec![],
        }])
    } else {
        Geometry::Polyline(pts)
    };
    Some(geometry)
}

/// The polygons of multipolygon relation `r` (outer rings with the inner rings they hold as
/// holes), or `None` — counted in `stats` — when no outer ring closes or it lies outside
/// `region`.
fn relation_polygons(
    r: &RawRelation,
    records: &Records,
    region: &GeoBox,
    frame: &LocalFrame,
    stats: &mut AssemblyStats,
) -> Option<Vec<Polygon>> {
    let mut outer_chains = Vec::new();
    let mut inner_chains = Vec::new();
    for &(way_id, inner) in &r.way_members {
        if let Some(w) = records.way(way_id)
            && w.refs.len() >= 2
        {
            if inner {
                inner_chains.push(w.refs.clone());
            } else {
                outer_chains.push(w.refs.clone());
            }
        }
    }
    let (outer, u1) = join_rings(outer_chains);
    let (inner, u2) = join_rings(inner_chains);
    stats.unclosed_rings += u1 + u2;
    let resolve = |ring: &[i64]| -> Option<Vec<LatLon>> {
        // Drop the repeated closing vertex.
        ring[..ring.len() - 1]
            .iter()
            .map(|&id| records.coord(id))
            .collect()
    };
    let (n_outer, n_inner) = (outer.len(), inner.len());
    let outer: Vec<Vec<LatLon>> = outer.iter().filter_map(|r| resolve(r)).collect();
    let inner: Vec<Vec<LatLon>> = inner.iter().filter_map(|r| resolve(r)).collect();
    stats.rings_missing_nodes += n_outer - outer.len() + n_inner - inner.len();
    if outer.is_empty() {
        stats.relations_without_polygon += 1;
        return None;
    }
    if !outer.iter().flatten().any(|&p| region.contains(p)) {
        stats.outside_region += 1;
        return None;
    }
    let project =
        |ring: &Vec<LatLon>| -> Vec<PointM> { ring.iter().map(|&p| frame.to_local(p)).collect() };
    let mut polygons: Vec<Polygon> = outer
        .iter()
        .map(|ring| Polygon {
            exterior: project(ring),
            holes: vec![],
        })
        .collect();
    for ring in &inner {
        let hole = project(ring);
        match polygons
            .iter_mut()
            .find(|p| ring_contains(&p.exterior, hole[0]))
        {
            Some(p) => p.holes.push(hole),
            None => stats.orphan_inner_rings += 1,
        }
    }
    Some(polygons)
}

/// Joins node-id chains that share end points into closed rings (first id == last id, at
/// least four ids). Returns the rings and the number of chains left unclosed.
pub fn join_rings(mut chains: Vec<Vec<i64>>) -> (Vec<Vec<i64>>, usize) {
    let mut rings = Vec::new();
    let mut unclosed = 0;
    while let Some(mut cur) = chains.pop() {
        while let (Some(&first), Some(&last)) = (cur.first(), cur.last()) {
            if cur.len() >= 4 && first == last {
                rings.push(cur);
                break;
            }
            let found = chains.iter().position(|c| {
                let (a, b) = (c[0], c[c.len() - 1]);
                a == last || b == last || a == first || b == first
            });
            let Some(i) = found else {
                unclosed += 1;
                break;
            };
            let mut c = chains.swap_remove(i);
            let (a, b) = (c[0], c[c.len() - 1]);
            if a == last {
                cur.extend_from_slice(&c[1..]);
            } else if b == last {
                c.reverse();
                cur.extend_from_slice(&c[1..]);
            } else if b == first {
                c.extend_from_slice(&cur[1..]);
                cur = c;
            } else {
                c.reverse();
                c.extend_from_slice(&cur[1..]);
                cur = c;
            }
        }
    }
    (rings, unclosed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tags(pairs: &[(&str, &str)]) -> RawTags {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    /// A 5×5 lattice of nodes 0.001° apart around (60, 25); node id = 100 + 10·row + col.
    fn lattice() -> Vec<(i64, LatLon)> {
        let mut v = Vec::new();
        for r in 0..5 {
            for c in 0..5 {
                v.push((
                    100 + 10 * r + c,
                    LatLon::new(60.0 + 0.001 * r as f64, 25.0 + 0.001 * c as f64),
                ));
            }
        }
        v
    }

    fn region() -> GeoBox {
        GeoBox {
            west_deg: 24.999,
            south_deg: 59.999,
            east_deg: 25.0025,
            north_deg: 60.0025,
        }
    }

    #[test]
    fn join_rings_handles_reversed_and_split_members() {
        // Square 1-2-3-4 split into three chains, one reversed.
        let (rings, unclosed) = join_rings(vec![vec![1, 2], vec![4, 3, 2], vec![4, 1]]);
        assert_eq!(unclosed, 0);
        assert_eq!(rings.len(), 1);
        let r = &rings[0];
        assert_eq!(r.first(), r.last());
        let mut ids: Vec<i64> = r[..4].to_vec();
        ids.sort();
        assert_eq!(ids, vec![1, 2, 3, 4]);
        // An open chain stays unclosed.
        let (rings, unclosed) = join_rings(vec![vec![1, 2, 3]]);
        assert!(rings.is_empty());
        assert_eq!(unclosed, 1);
    }

    #[test]
    fn nodes_ways_and_multipolygons_assemble() {
        let mut rec = Records {
            coords: lattice(),
            ..Default::default()
        };
        rec.nodes.push(RawNode {
            id: 111,
            position: LatLon::new(60.001, 25.001),
            tags: tags(&[("amenity", "cafe"), ("name", "Kahvila"), ("wikidata", "Q1")]),
        });
        // A node outside the region.
        rec.nodes.push(RawNode {
            id: 144,
            position: LatLon::new(60.004, 25.004),
            tags: tags(&[("shop", "kiosk")]),
        });
        // A primary key outside the vocabulary and nothing else: empty bundle.
        rec.nodes.push(RawNode {
            id: 112,
            position: LatLon::new(60.001, 25.002),
            tags: tags(&[("military", "bunker")]),
        });
        rec.ways = vec![
            // Street along row 0, partly outside the region: kept (a vertex is inside).
            RawWay {
                id: 1,
                refs: vec![100, 101, 102, 103, 104],
                tags: tags(&[("highway", "residential"), ("name", "Katu")]),
            },
            // Closed building.
            RawWay {
                id: 2,
                refs: vec![110, 111, 121, 120, 110],
                tags: tags(&[("building", "yes")]),
            },
            // Closed but only three distinct nodes + closing = 4 refs: polygon (triangle).
            RawWay {
                id: 3,
                refs: vec![100, 101, 111, 100],
                tags: tags(&[("landuse", "grass")]),
            },
            // Untagged member ways of the multipolygon: outer ring in two pieces.
            RawWay {
                id: 10,
                refs: vec![100, 104, 144],
                tags: vec![],
            },
            RawWay {
                id: 11,
                refs: vec![100, 140, 144],
                tags: vec![],
            },
            RawWay {
                id: 12,
                refs: vec![111, 113, 133, 131, 111],
                tags: vec![],
            },
            // Missing node 999: incomplete way.
            RawWay {
                id: 4,
                refs: vec![120, 999, 122],
                tags: tags(&[("railway", "tram")]),
            },
        ];
        rec.relations.push(RawRelation {
            id: 50,
            tags: tags(&[("type", "multipolygon"), ("leisure", "park")]),
            way_members: vec![(10, false), (11, false), (12, true), (777, false)],
        });
        rec.finish();
        let frame = LocalFrame::new(LatLon::new(60.002, 25.002));
        let (out, stats) = assemble(&rec, &region(), &frame);
        let find = |kind: OsmKind, id: i64| {
            out.iter()
                .find(|l| l.osm == OsmRef { kind, id })
                .unwrap_or_else(|| panic!("{kind:?} {id} missing"))
        };
        assert_eq!(stats.candidates, [3, 4, 1]);
        assert_eq!(stats.outside_region, 1);
        assert_eq!(stats.empty_bundle, 1);
        assert_eq!(stats.ways_missing_nodes, 1);
        assert_eq!(out.len(), 6);

        let cafe = find(OsmKind::Node, 111);
        assert_eq!(cafe.tags.to_string(), "amenity=cafe; name=Kahvila");
        assert!(matches!(cafe.geometry, Geometry::Point(_)));
        assert!(
            matches!(find(OsmKind::Way, 1).geometry, Geometry::Polyline(ref v) if v.len() == 5)
        );
        match &find(OsmKind::Way, 2).geometry {
            Geometry::Polygons(p) => assert_eq!(p[0].exterior.len(), 4),
            g => panic!("building should be a polygon, got {g:?}"),
        }
        assert!(matches!(
            find(OsmKind::Way, 3).geometry,
            Geometry::Polygons(_)
        ));
        assert!(
            matches!(find(OsmKind::Way, 4).geometry, Geometry::Polyline(ref v) if v.len() == 2)
        );
        match &find(OsmKind::Relation, 50).geometry {
            Geometry::Polygons(p) => {
                assert_eq!(p.len(), 1);
                assert_eq!(p[0].exterior.len(), 4);
                assert_eq!(p[0].holes.len(), 1);
                assert_eq!(p[0].holes[0].len(), 4);
                // A point in the hole is not in the park; a point in the body is.
                let hole_pt = frame.to_local(LatLon::new(60.002, 25.002));
                let body_pt = frame.to_local(LatLon::new(60.0005, 25.0005));
                assert!(!p[0].contains(hole_pt));
                assert!(p[0].contains(body_pt));
            }
            g => panic!("relation should be polygons, got {g:?}"),
        }
    }
}
