//! Landmark maps (the paper's metric-semantic map M) and the versioned `.lmap` file format.
//!
//! A [`LandmarkMap`] holds landmarks in the local metric frame, the unique tag bundles they
//! use (scored once each by a matcher), the geographic and metric extent that patches and
//! cells cover, and an R-tree over landmark bounding boxes (rebuilt on load, never stored).
//!
//! File format (version 2): 8 bytes magic `LOCIMAP\0`, a little-endian `u32` format version
//! ([`MAP_FORMAT_VERSION`]), a little-endian `u64` payload length, a little-endian `u32`
//! CRC-32 (IEEE) of the payload, then the payload (bincode 1 of [`LandmarkMap`]'s
//! serialisable fields). Files are written to a temporary file beside the target and renamed
//! into place, so a failed write never leaves a partial map behind.
//!
//! A map file is untrusted input. Loading checks, in order: the magic, the version, the
//! announced length against the file's, the checksum, a decode bounded by the payload's
//! length, and then every decoded value (`validate`): the frame origin and geographic
//! extent are finite and on the globe, the metric extent is finite, non-empty and at most
//! [`MAX_EXTENT_SIDE_M`] a side, every vertex is finite and within [`MAX_COORDINATE_M`] of
//! the origin, every ring and chain has its minimum vertex count, every bundle is non-empty
//! with vocabulary keys in strictly increasing order, and every landmark's bundle index
//! exists. Version 1 files (no checksum) are still read, with the same value checks;
//! [`LandmarkMap::format_version`] tells the caller so it can suggest rebuilding.

use crate::error::MapFileError;
use crate::frame::{GeoBox, LatLon, LocalFrame, PointM};
use crate::geometry::{Geometry, GeometryKind, RectM};
use crate::tags::TagBundle;
use bincode::Options;
use rstar::{AABB, RTree, primitives::GeomWithData, primitives::Rectangle};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The magic bytes that open every `.lmap` file.
pub const MAP_MAGIC: [u8; 8] = *b"LOCIMAP\0";
/// The format version this build writes and reads.
pub const MAP_FORMAT_VERSION: u32 = 2;
/// The oldest format version this build still reads (version 1 has no checksum).
pub const MAP_OLDEST_READABLE_VERSION: u32 = 1;
/// The longest side a map's metric extent may have, metres (a continent; a county is ~30 km).
pub const MAX_EXTENT_SIDE_M: f64 = 5.0e6;
/// The farthest a vertex may lie from the frame origin along either axis, metres.
pub const MAX_COORDINATE_M: f64 = 1.0e7;

/// Which kind of OSM element a landmark came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum OsmKind {
    /// An OSM node.
    Node,
    /// An OSM way.
    Way,
    /// An OSM relation (type=multipolygon).
    Relation,
}

/// A reference to the OSM element a landmark came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct OsmRef {
    /// Element kind.
    pub kind: OsmKind,
    /// Element id (unique per kind in OSM).
    pub id: i64,
}

impl std::fmt::Display for OsmRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let k = match self.kind {
            OsmKind::Node => "node",
            OsmKind::Way => "way",
            OsmKind::Relation => "relation",
        };
        write!(f, "{k}/{}", self.id)
    }
}

/// One map landmark: geometry in the local frame plus the index of its tag bundle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    /// Source element.
    pub osm: OsmRef,
    /// Geometry in the map's local frame, metres.
    pub geometry: Geometry,
    /// Index into [`LandmarkMap::bundles`].
    pub bundle: u32,
}

/// A landmark before bundles are deduplicated: what a map builder produces.
#[derive(Clone, Debug, PartialEq)]
pub struct LandmarkInput {
    /// Source element.
    pub osm: OsmRef,
    /// Geometry in the local frame, metres.
    pub geometry: Geometry,
    /// Pruned, non-empty tag bundle.
    pub tags: TagBundle,
}

type IndexEntry = GeomWithData<Rectangle<[f64; 2]>, u32>;

#[derive(Serialize, Deserialize)]
struct Payload {
    frame: LocalFrame,
    extent_geo: GeoBox,
    extent_m: RectM,
    source: String,
    landmarks: Vec<Landmark>,
    bundles: Vec<TagBundle>,
}

/// A landmark map (see the module docs).
///
/// Invariants: every `Landmark::bundle` indexes `bundles`; `bundles` holds no duplicates and
/// no empty bundle; the R-tree indexes every landmark by its bounding box.
pub struct LandmarkMap {
    frame: LocalFrame,
    extent_geo: GeoBox,
    extent_m: RectM,
    source: String,
    landmarks: Vec<Landmark>,
    bundles: Vec<TagBundle>,
    index: RTree<IndexEntry>,
    format_version: u32,
}

/// Counts of a map, the figures of the paper's dataset table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MapCounts {
    /// Number of landmarks.
    pub landmarks: usize,
    /// Number of distinct pruned tag bundles.
    pub unique_tag_bundles: usize,
    /// Landmarks with point geometry.
    pub points: usize,
    /// Landmarks with polyline geometry.
    pub polylines: usize,
    /// Landmarks with polygon geometry.
    pub polygons: usize,
    /// Area of the metric extent, km².
    pub area_km2: f64,
}

impl LandmarkMap {
    /// Builds a map from landmarks, deduplicating their bundles. Landmarks with an empty
    /// bundle or a geometry without vertices are skipped (the builder should not produce
    /// them). `extent_m` is the metric area that patches and cells will cover.
    pub fn new(
        frame: LocalFrame,
        extent_geo: GeoBox,
        extent_m: RectM,
        source: String,
        inputs: Vec<LandmarkInput>,
    ) -> LandmarkMap {
        let mut ids: HashMap<TagBundle, u32> = HashMap::new();
        let mut bundles = Vec::new();
        let mut landmarks = Vec::with_capacity(inputs.len());
        for li in inputs {
            if li.tags.is_empty() || li.geometry.bounding_box().is_none() {
                continue;
            }
            let next = bundles.len() as u32;
            let bundle = *ids.entry(li.tags.clone()).or_insert_with(|| {
                bundles.push(li.tags);
                next
            });
            landmarks.push(Landmark {
                osm: li.osm,
                geometry: li.geometry,
                bundle,
            });
        }
        Self::from_parts(Payload {
            frame,
            extent_geo,
            extent_m,
            source,
            landmarks,
            bundles,
        })
    }

    fn from_parts(p: Payload) -> LandmarkMap {
        let entries: Vec<IndexEntry> = p
            .landmarks
            .iter()
            .enumerate()
            .filter_map(|(i, l)| {
                let b = l.geometry.bounding_box()?;
                Some(GeomWithData::new(
                    Rectangle::from_corners([b.min.x, b.min.y], [b.max.x, b.max.y]),
                    i as u32,
                ))
            })
            .collect();
        LandmarkMap {
            frame: p.frame,
            extent_geo: p.extent_geo,
            extent_m: p.extent_m,
            source: p.source,
            landmarks: p.landmarks,
            bundles: p.bundles,
            index: RTree::bulk_load(entries),
            format_version: MAP_FORMAT_VERSION,
        }
    }

    /// The format version of the file this map was loaded from ([`MAP_FORMAT_VERSION`] for
    /// a map built in memory). Older than the current version means the file has no
    /// checksum: callers should suggest rebuilding it.
    pub fn format_version(&self) -> u32 {
        self.format_version
    }

    /// The local metric frame of all geometry.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// The geographic extent (the overhead-imagery area) the map was built for.
    pub fn extent_geo(&self) -> GeoBox {
        self.extent_geo
    }

    /// The metric extent covered by patches and cells, metres.
    pub fn extent_m(&self) -> RectM {
        self.extent_m
    }

    /// Where the map came from (the source file name).
    pub fn source(&self) -> &str {
        &self.source
    }

    /// All landmarks.
    pub fn landmarks(&self) -> &[Landmark] {
        &self.landmarks
    }

    /// All distinct tag bundles; `Landmark::bundle` indexes this slice.
    pub fn bundles(&self) -> &[TagBundle] {
        &self.bundles
    }

    /// The bundle of landmark `i`.
    pub fn bundle_of(&self, landmark: &Landmark) -> &TagBundle {
        &self.bundles[landmark.bundle as usize]
    }

    /// Indices of landmarks whose bounding box intersects `rect` (a superset of the exact
    /// intersection; combine with [`Geometry::intersects_rect`]).
    pub fn candidates_in(&self, rect: &RectM) -> impl Iterator<Item = u32> + '_ {
        let env = AABB::from_corners([rect.min.x, rect.min.y], [rect.max.x, rect.max.y]);
        self.index
            .locate_in_envelope_intersecting(&env)
            .map(|e| e.data)
    }

    /// Indices of landmarks whose geometry exactly intersects `rect`, ascending.
    pub fn landmarks_in(&self, rect: &RectM) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .candidates_in(rect)
            .filter(|&i| self.landmarks[i as usize].geometry.intersects_rect(rect))
            .collect();
        v.sort_unstable();
        v
    }

    /// Counts for the paper's dataset table.
    pub fn counts(&self) -> MapCounts {
        let mut c = MapCounts {
            landmarks: self.landmarks.len(),
            unique_tag_bundles: self.bundles.len(),
            points: 0,
            polylines: 0,
            polygons: 0,
            area_km2: self.extent_m.area_m2() / 1e6,
        };
        for l in &self.landmarks {
            match l.geometry.kind() {
                GeometryKind::Point => c.points += 1,
                GeometryKind::Polyline => c.polylines += 1,
                GeometryKind::Polygon => c.polygons += 1,
            }
        }
        c
    }

    /// True when `point` lies inside the metric extent.
    pub fn contains(&self, point: PointM) -> bool {
        self.extent_m.contains(point)
    }

    /// Writes the map to `path` atomically (temporary file in the same directory, then
    /// rename). On error nothing is left at `path` that was not there before.
    pub fn save(&self, path: &Path) -> Result<(), MapFileError> {
        let payload = PayloadRef {
            frame: &self.frame,
            extent_geo: &self.extent_geo,
            extent_m: &self.extent_m,
            source: &self.source,
            landmarks: &self.landmarks,
            bundles: &self.bundles,
        };
        let body = bincode::serialize(&payload).map_err(|e| MapFileError::Encode {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        crate::io::write_atomically(path, |w| {
            w.write_all(&MAP_MAGIC)?;
            w.write_all(&MAP_FORMAT_VERSION.to_le_bytes())?;
            w.write_all(&(body.len() as u64).to_le_bytes())?;
            w.write_all(&crc32fast::hash(&body).to_le_bytes())?;
            w.write_all(&body)
        })
        .map_err(|source| MapFileError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// Reads a map written by [`LandmarkMap::save`] (this version or
    /// [`MAP_OLDEST_READABLE_VERSION`] onwards).
    ///
    /// Errors: the file cannot be read; it does not start with the magic; its version is
    /// unknown; it is truncated or padded; the checksum does not match; the payload does not
    /// decode; a decoded value breaks an invariant (see the module docs).
    pub fn load(path: &Path) -> Result<LandmarkMap, MapFileError> {
        let io_err = |source| MapFileError::Io {
            path: path.to_owned(),
            source,
        };
        let mut f = std::fs::File::open(path).map_err(io_err)?;
        let mut bytes = Vec::new();
        f.read_to_end(&mut bytes).map_err(io_err)?;
        Self::from_bytes(&bytes).map_err(|e| e.at(path))
    }

    /// Decodes the bytes of a `.lmap` file (what [`LandmarkMap::load`] reads), with every
    /// check of the module docs. The error's path is empty; `load` fills it in.
    pub fn from_bytes(bytes: &[u8]) -> Result<LandmarkMap, MapFileError> {
        let here = PathBuf::new;
        if bytes.len() < 12 || bytes[..8] != MAP_MAGIC {
            return Err(MapFileError::NotAMap { path: here() });
        }
        let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if !(MAP_OLDEST_READABLE_VERSION..=MAP_FORMAT_VERSION).contains(&version) {
            return Err(MapFileError::UnsupportedVersion {
                path: here(),
                found: version,
                supported: MAP_FORMAT_VERSION,
            });
        }
        let header_len = if version >= 2 { 24 } else { 20 };
        if bytes.len() < header_len {
            return Err(MapFileError::Truncated {
                path: here(),
                expected: header_len as u64,
                found: bytes.len() as u64,
            });
        }
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&bytes[12..20]);
        let len = u64::from_le_bytes(len_bytes);
        let body = &bytes[header_len..];
        if body.len() as u64 != len {
            return Err(MapFileError::Truncated {
                path: here(),
                expected: len,
                found: body.len() as u64,
            });
        }
        if version >= 2 {
            let stored = u32::from_le_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
            let actual = crc32fast::hash(body);
            if stored != actual {
                return Err(MapFileError::Checksum {
                    path: here(),
                    stored,
                    actual,
                });
            }
        }
        // Bounded by the payload: no length prefix inside it can ask for more than exists.
        let p: Payload = bincode::options()
            .with_fixint_encoding()
            .with_limit(len)
            .deserialize(body)
            .map_err(|e| MapFileError::Decode {
                path: here(),
                message: e.to_string(),
            })?;
        validate(&p).map_err(|message| MapFileError::Decode {
            path: here(),
            message,
        })?;
        let mut map = Self::from_parts(p);
        map.format_version = version;
        Ok(map)
    }
}

fn finite_point(p: &PointM) -> bool {
    p.x.is_finite()
        && p.y.is_finite()
        && p.x.abs() <= MAX_COORDINATE_M
        && p.y.abs() <= MAX_COORDINATE_M
}

/// Checks every decoded value of a payload (the list in the module docs); the message names
/// the first value that breaks a rule, with the landmark's index and OSM id.
fn validate(p: &Payload) -> Result<(), String> {
    let o: LatLon = p.frame.into();
    if !(o.lat_deg.is_finite() && o.lon_deg.is_finite())
        || o.lat_deg.abs() > 90.0
        || o.lon_deg.abs() > 180.0
    {
        return Err(format!(
            "frame origin ({}, {}) is not a latitude/longitude on the globe",
            o.lat_deg, o.lon_deg
        ));
    }
    let g = &p.extent_geo;
    let on_globe = [g.west_deg, g.east_deg].iter().all(|v| v.abs() <= 180.0)
        && [g.south_deg, g.north_deg].iter().all(|v| v.abs() <= 90.0);
    if !on_globe || g.west_deg > g.east_deg || g.south_deg > g.north_deg {
        return Err(format!(
            "geographic extent (west {}, south {}, east {}, north {}) is not a box on the globe",
            g.west_deg, g.south_deg, g.east_deg, g.north_deg
        ));
    }
    let e = &p.extent_m;
    let sides = [e.max.x - e.min.x, e.max.y - e.min.y];
    if !(finite_point(&e.min) && finite_point(&e.max))
        || sides.iter().any(|s| !(*s > 0.0 && *s <= MAX_EXTENT_SIDE_M))
    {
        return Err(format!(
            "metric extent ({}, {})..({}, {}) m is not a finite, non-empty box of at most {} m a side",
            e.min.x,
            e.min.y,
            e.max.x,
            e.max.y,
            crate::error::number(MAX_EXTENT_SIDE_M)
        ));
    }
    for (i, b) in p.bundles.iter().enumerate() {
        if b.is_empty() {
            return Err(format!("tag bundle {i} is empty"));
        }
        let mut last: Option<u8> = None;
        for t in b.tags() {
            if usize::from(t.key_index) >= crate::tags::VOCABULARY.len() {
                return Err(format!(
                    "tag bundle {i} has key index {} (the vocabulary has {} keys)",
                    t.key_index,
                    crate::tags::VOCABULARY.len()
                ));
            }
            if last.is_some_and(|k| k >= t.key_index) {
                return Err(format!(
                    "tag bundle {i} has its keys out of order or repeated (`{}`)",
                    t.key()
                ));
            }
            last = Some(t.key_index);
        }
    }
    for (i, l) in p.landmarks.iter().enumerate() {
        if l.bundle as usize >= p.bundles.len() {
            return Err(format!(
                "landmark {i} ({}) refers to bundle {} but the map has {} bundles",
                l.osm,
                l.bundle,
                p.bundles.len()
            ));
        }
        let bad = |what: &str| Err(format!("landmark {i} ({}): {what}", l.osm));
        match &l.geometry {
            Geometry::Point(q) => {
                if !finite_point(q) {
                    return bad("point is not finite or lies too far from the origin");
                }
            }
            Geometry::Polyline(v) => {
                if v.len() < 2 {
                    return bad("polyline has fewer than 2 vertices");
                }
                if !v.iter().all(finite_point) {
                    return bad("polyline vertex is not finite or lies too far from the origin");
                }
            }
            Geometry::Polygons(ps) => {
                if ps.is_empty() {
                    return bad("polygon list is empty");
                }
                for ring in ps
                    .iter()
                    .flat_map(|q| std::iter::once(&q.exterior).chain(&q.holes))
                {
                    if ring.len() < 3 {
                        return bad("polygon ring has fewer than 3 vertices");
                    }
                    if !ring.iter().all(finite_point) {
                        return bad("polygon vertex is not finite or lies too far from the origin");
                    }
                }
            }
        }
    }
    Ok(())
}

/// The format version and (from version 2) the payload CRC-32 stored in a `.lmap` file's
/// header, read without loading the map (24 bytes); `None` when the file is not a map.
pub fn read_header_checksum(path: &Path) -> std::io::Result<Option<(u32, Option<u32>)>> {
    let mut f = std::fs::File::open(path)?;
    let mut h = [0u8; 24];
    let mut n = 0;
    while n < h.len() {
        match f.read(&mut h[n..])? {
            0 => break,
            k => n += k,
        }
    }
    if n < 20 || h[..8] != MAP_MAGIC {
        return Ok(None);
    }
    let version = u32::from_le_bytes([h[8], h[9], h[10], h[11]]);
    let crc = (version >= 2 && n == 24).then(|| u32::from_le_bytes([h[20], h[21], h[22], h[23]]));
    Ok(Some((version, crc)))
}

#[derive(Serialize)]
struct PayloadRef<'a> {
    frame: &'a LocalFrame,
    extent_geo: &'a GeoBox,
    extent_m: &'a RectM,
    source: &'a String,
    landmarks: &'a Vec<Landmark>,
    bundles: &'a Vec<TagBundle>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny_map() -> LandmarkMap {
        let frame = LocalFrame::new(LatLon::new(60.0, 25.0));
        let t = |pairs: &[(&str, &str)]| TagBundle::pruned(pairs.iter().copied());
        LandmarkMap::new(
            frame,
            GeoBox {
                west_deg: 24.99,
                south_deg: 59.99,
                east_deg: 25.01,
                north_deg: 60.01,
            },
            RectM::new(PointM::new(-500.0, -1000.0), PointM::new(500.0, 1000.0)),
            "test".into(),
            vec![
                LandmarkInput {
                    osm: OsmRef {
                        kind: OsmKind::Node,
                        id: 1,
                    },
                    geometry: Geometry::Point(PointM::new(10.0, 10.0)),
                    tags: t(&[("amenity", "cafe"), ("name", "A")]),
                },
                LandmarkInput {
                    osm: OsmRef {
                        kind: OsmKind::Node,
                        id: 2,
                    },
                    geometry: Geometry::Point(PointM::new(300.0, 10.0)),
                    tags: t(&[("name", "A"), ("amenity", "cafe")]),
                },
                LandmarkInput {
                    osm: OsmRef {
                        kind: OsmKind::Way,
                        id: 3,
                    },
                    geometry: Geometry::Polyline(vec![
                        PointM::new(-400.0, 0.0),
                        PointM::new(400.0, 0.0),
                    ]),
                    tags: t(&[("highway", "residential")]),
                },
            ],
        )
    }

    #[test]
    fn bundles_are_deduplicated_and_counted() {
        let m = tiny_map();
        let c = m.counts();
        assert_eq!(c.landmarks, 3);
        assert_eq!(c.unique_tag_bundles, 2);
        assert_eq!((c.points, c.polylines, c.polygons), (2, 1, 0));
        assert!((c.area_km2 - 2.0).abs() < 1e-12);
        assert_eq!(
            m.landmarks_in(&RectM::square(PointM::new(0.0, 5.0), 40.0)),
            vec![0, 2]
        );
    }

    #[test]
    fn save_load_round_trip_and_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.lmap");
        let m = tiny_map();
        m.save(&path).unwrap();
        let back = LandmarkMap::load(&path).unwrap();
        assert_eq!(back.landmarks(), m.landmarks());
        assert_eq!(back.bundles(), m.bundles());
        assert_eq!(back.frame(), m.frame());
        assert_eq!(
            back.landmarks_in(&RectM::square(PointM::new(300.0, 10.0), 2.0)),
            vec![1]
        );

        let bytes = std::fs::read(&path).unwrap();
        // Unknown version.
        let mut v2 = bytes.clone();
        v2[8] = 99;
        let p2 = dir.path().join("v99.lmap");
        std::fs::write(&p2, &v2).unwrap();
        let err = LandmarkMap::load(&p2).err().unwrap().to_string();
        assert!(
            err.contains("v99.lmap") && err.contains("version 99"),
            "{err}"
        );
        // Truncated.
        let p3 = dir.path().join("cut.lmap");
        std::fs::write(&p3, &bytes[..bytes.len() - 7]).unwrap();
        let err = LandmarkMap::load(&p3).err().unwrap().to_string();
        assert!(
            err.contains("cut.lmap") && err.contains("truncated"),
            "{err}"
        );
        // Not a map at all.
        let p4 = dir.path().join("x.lmap");
        std::fs::write(&p4, b"hello world, not a map").unwrap();
        let err = LandmarkMap::load(&p4).err().unwrap().to_string();
        assert!(err.contains("not a LOCI-rs map"), "{err}");
    }

    fn file_of(payload: &Payload, version: u32) -> Vec<u8> {
        let body = bincode::serialize(payload).unwrap();
        let mut out = MAP_MAGIC.to_vec();
        out.extend_from_slice(&version.to_le_bytes());
        out.extend_from_slice(&(body.len() as u64).to_le_bytes());
        if version >= 2 {
            out.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
        }
        out.extend_from_slice(&body);
        out
    }

    fn payload_of(m: &LandmarkMap) -> Payload {
        Payload {
            frame: m.frame,
            extent_geo: m.extent_geo,
            extent_m: m.extent_m,
            source: m.source.clone(),
            landmarks: m.landmarks.clone(),
            bundles: m.bundles.clone(),
        }
    }

    #[test]
    fn every_single_bit_flip_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.lmap");
        tiny_map().save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        for bit in 0..bytes.len() * 8 {
            let mut b = bytes.clone();
            b[bit / 8] ^= 1 << (bit % 8);
            assert!(
                LandmarkMap::from_bytes(&b).is_err(),
                "flipping bit {bit} of {} still loads",
                bytes.len() * 8
            );
        }
        let mut b = bytes.clone();
        let last = b.len() - 1;
        b[last] ^= 0x10;
        let err = LandmarkMap::from_bytes(&b)
            .err()
            .unwrap()
            .at(&path)
            .to_string();
        assert!(err.contains("m.lmap") && err.contains("checksum"), "{err}");
    }

    #[test]
    fn decoded_values_are_validated_with_a_valid_checksum() {
        let good = payload_of(&tiny_map());
        let refused = |p: Payload, want: &str| {
            for version in [1, 2] {
                let err = LandmarkMap::from_bytes(&file_of(&p, version))
                    .err()
                    .unwrap_or_else(|| panic!("version {version} loads a map with {want}"))
                    .to_string();
                assert!(err.contains(want), "{err} lacks {want}");
            }
        };
        let mut p = payload_of(&tiny_map());
        p.frame = LocalFrame::new(LatLon::new(f64::NAN, 25.0));
        refused(p, "frame origin");
        let mut p = payload_of(&tiny_map());
        p.extent_m.max.x = f64::INFINITY;
        refused(p, "metric extent");
        let mut p = payload_of(&tiny_map());
        p.extent_m.max.x = p.extent_m.min.x;
        refused(p, "metric extent");
        let mut p = payload_of(&tiny_map());
        p.extent_geo.north_deg = 95.0;
        refused(p, "geographic extent");
        let mut p = payload_of(&tiny_map());
        p.landmarks[0].geometry = Geometry::Point(PointM::new(f64::NAN, 0.0));
        refused(p, "landmark 0 (node/1): point");
        let mut p = payload_of(&tiny_map());
        p.landmarks[2].geometry = Geometry::Polyline(vec![PointM::new(0.0, 0.0)]);
        refused(p, "landmark 2 (way/3): polyline has fewer than 2");
        let mut p = payload_of(&tiny_map());
        p.landmarks[1].bundle = 7;
        refused(p, "refers to bundle 7");
        let mut p = payload_of(&tiny_map());
        p.bundles[0] = TagBundle::default();
        refused(p, "tag bundle 0 is empty");
        // A key index past the vocabulary would panic in `Tag::key`; it is refused instead.
        let mut raw = bincode::serialize(&payload_of(&tiny_map())).unwrap();
        let cafe = good.bundles[0].tags()[0].key_index;
        // Bundles come last: find the first bundle's first key byte from the end.
        let tail = bincode::serialize(&good.bundles).unwrap();
        let at = raw.len() - tail.len() + 16; // u64 bundle count, u64 tag count
        assert_eq!(raw[at], cafe);
        raw[at] = 200;
        let p: Payload = bincode::deserialize(&raw).unwrap();
        refused(p, "key index 200");

        // The previous format (no checksum) still loads, and says which version it was.
        let v1 = LandmarkMap::from_bytes(&file_of(&good, 1)).unwrap();
        assert_eq!(v1.format_version(), 1);
        assert_eq!(v1.landmarks(), tiny_map().landmarks());
        assert_eq!(
            LandmarkMap::from_bytes(&file_of(&good, 2))
                .unwrap()
                .format_version(),
            MAP_FORMAT_VERSION
        );
        // A length prefix inside the payload asking for more than the payload holds.
        let mut raw = file_of(&good, 1);
        let n = raw.len();
        raw[n - tail.len()..n - tail.len() + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        let err = LandmarkMap::from_bytes(&raw).err().unwrap().to_string();
        assert!(err.contains("corrupt map payload"), "{err}");
    }
}
