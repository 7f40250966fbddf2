//! Landmark maps (the paper's metric-semantic map M) and the versioned `.lmap` file format.
//!
//! A [`LandmarkMap`] holds landmarks in the local metric frame, the unique tag bundles they
//! use (scored once each by a matcher), the geographic and metric extent that patches and
//! cells cover, and an R-tree over landmark bounding boxes (rebuilt on load, never stored).
//!
//! File format: 8 bytes magic `LOCIMAP\0`, a little-endian `u32` format version
//! ([`MAP_FORMAT_VERSION`]), a little-endian `u64` payload length, then the payload
//! (bincode 1 of [`LandmarkMap`]'s serialisable fields). Files are written to a temporary
//! file beside the target and renamed into place, so a failed write never leaves a partial
//! map behind.

use crate::error::MapFileError;
use crate::frame::{GeoBox, LocalFrame, PointM};
use crate::geometry::{Geometry, GeometryKind, RectM};
use crate::tags::TagBundle;
use rstar::{AABB, RTree, primitives::GeomWithData, primitives::Rectangle};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

/// The magic bytes that open every `.lmap` file.
pub const MAP_MAGIC: [u8; 8] = *b"LOCIMAP\0";
/// The format version this build writes and reads.
pub const MAP_FORMAT_VERSION: u32 = 1;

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
        }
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
            w.write_all(&body)
        })
        .map_err(|source| MapFileError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// Reads a map written by [`LandmarkMap::save`].
    ///
    /// Errors: the file cannot be read; it does not start with the magic; its version is not
    /// [`MAP_FORMAT_VERSION`]; it is truncated; the payload does not decode or breaks an
    /// invariant.
    pub fn load(path: &Path) -> Result<LandmarkMap, MapFileError> {
        let io_err = |source| MapFileError::Io {
            path: path.to_owned(),
            source,
        };
        let mut f = std::fs::File::open(path).map_err(io_err)?;
        let mut bytes = Vec::new();
        f.read_to_end(&mut bytes).map_err(io_err)?;
        if bytes.len() < 20 || bytes[..8] != MAP_MAGIC {
            return Err(MapFileError::NotAMap {
                path: path.to_owned(),
            });
        }
        let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if version != MAP_FORMAT_VERSION {
            return Err(MapFileError::UnsupportedVersion {
                path: path.to_owned(),
                found: version,
                supported: MAP_FORMAT_VERSION,
            });
        }
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&bytes[12..20]);
        let len = u64::from_le_bytes(len_bytes);
        let body = &bytes[20..];
        if body.len() as u64 != len {
            return Err(MapFileError::Truncated {
                path: path.to_owned(),
                expected: len,
                found: body.len() as u64,
            });
        }
        let p: Payload = bincode::deserialize(body).map_err(|e| MapFileError::Decode {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        if let Some((i, l)) = p
            .landmarks
            .iter()
            .enumerate()
            .find(|(_, l)| l.bundle as usize >= p.bundles.len())
        {
            return Err(MapFileError::Decode {
                path: path.to_owned(),
                message: format!(
                    "landmark {i} ({}) refers to bundle {} but the map has {} bundles",
                    l.osm,
                    l.bundle,
                    p.bundles.len()
                ),
            });
        }
        Ok(Self::from_parts(p))
    }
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
    use crate::frame::LatLon;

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
}
