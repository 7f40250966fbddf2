//! Reading a PBF file into [`Records`] in parallel, and the top-level [`build_map`].

use crate::assemble::{self, AssemblyStats, RawNode, RawRelation, RawWay, Records};
use crate::error::OsmError;
use loci_core::{GeoBox, LandmarkMap, LatLon, LocalFrame, PointM, RectM};
use osmpbf::{BlobDecode, BlobReader, Element, RelMemberType};
use rayon::prelude::*;
use std::path::Path;

/// Options of [`build_map`].
#[derive(Clone, Debug)]
pub struct BuildOptions {
    /// The overhead-imagery extent to build for; `None` uses the file's header bounding box,
    /// or the bounding box of all its nodes when the header has none.
    pub bbox: Option<GeoBox>,
    /// Landmarks are kept in the extent grown by this fraction on each side
    /// (docs/method.md: "the overhead-imagery extent plus a 10 % margin on each side").
    pub margin_fraction: f64,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            bbox: None,
            margin_fraction: 0.1,
        }
    }
}

/// The longest side a built map's extent may have, metres. Within 500 km of the frame's
/// centre the local transverse Mercator frame's scale error stays below 0.31 %
/// (k − 1 ≈ x²/2R²); the paper's largest region is ~25 km a side (its Dataset section).
pub const MAX_BUILD_SIDE_M: f64 = 1.0e6;

/// Where a build's extent came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExtentFrom {
    /// The caller's bounding box (`--bbox`).
    Bbox,
    /// The PBF header's bounding box.
    Header,
    /// The bounding box of every node in the file (the header has none).
    Data,
}

impl ExtentFrom {
    /// How messages name it.
    pub fn describe(self) -> &'static str {
        match self {
            ExtentFrom::Bbox => "from --bbox",
            ExtentFrom::Header => "from the PBF header",
            ExtentFrom::Data => "the data's bounding box",
        }
    }
}

/// What a build read, kept and dropped.
#[derive(Clone, Debug)]
pub struct BuildReport {
    /// Nodes in the file.
    pub nodes_read: usize,
    /// Ways in the file.
    pub ways_read: usize,
    /// Relations in the file.
    pub relations_read: usize,
    /// The extent the map covers.
    pub extent: GeoBox,
    /// Where [`BuildReport::extent`] came from.
    pub extent_from: ExtentFrom,
    /// The bounding box of every node in the file (`None` for a file without nodes).
    pub data_extent: Option<GeoBox>,
    /// The region landmarks were kept in (extent plus margin).
    pub region: GeoBox,
    /// Assembly details.
    pub assembly: AssemblyStats,
}

fn tags_of<'a>(it: impl Iterator<Item = (&'a str, &'a str)>) -> Vec<(String, String)> {
    it.map(|(k, v)| (k.to_owned(), v.to_owned())).collect()
}

fn records_of_block(block: &osmpbf::PrimitiveBlock) -> Records {
    let mut r = Records::default();
    let push_node = |r: &mut Records, id: i64, lat: f64, lon: f64, tags: Vec<(String, String)>| {
        r.node_count += 1;
        let position = LatLon::new(lat, lon);
        r.coords.push((id, position));
        if assemble::has_primary_key(&tags) {
            r.nodes.push(RawNode { id, position, tags });
        }
    };
    for el in block.elements() {
        match el {
            Element::Node(n) => {
                let tags = tags_of(n.tags());
                push_node(&mut r, n.id(), n.lat(), n.lon(), tags);
            }
            Element::DenseNode(n) => {
                let tags = tags_of(n.tags());
                push_node(&mut r, n.id(), n.lat(), n.lon(), tags);
            }
            Element::Way(w) => {
                let mut tags = tags_of(w.tags());
                if !assemble::has_primary_key(&tags) {
                    tags.clear();
                }
                r.ways.push(RawWay {
                    id: w.id(),
                    refs: w.refs().collect(),
                    tags,
                });
            }
            Element::Relation(rel) => {
                r.relation_count += 1;
                let tags = tags_of(rel.tags());
                let is_mp = tags.iter().any(|(k, v)| k == "type" && v == "multipolygon");
                if is_mp && assemble::has_primary_key(&tags) {
                    let way_members = rel
                        .members()
                        .filter(|m| m.member_type == RelMemberType::Way)
                        .map(|m| (m.member_id, m.role().map(|s| s == "inner").unwrap_or(false)))
                        .collect();
                    r.relations.push(RawRelation {
                        id: rel.id(),
                        tags,
                        way_members,
                    });
                }
            }
        }
    }
    r
}

/// Reads every record of `path`, decoding blobs in parallel on the rayon pool.
pub fn read_records(path: &Path) -> Result<Records, OsmError> {
    let reader = BlobReader::from_path(path).map_err(|e| OsmError::Read {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    let per_blob: Vec<Result<Records, OsmError>> = reader
        .enumerate()
        .par_bridge()
        .map(|(i, blob)| {
            let corrupt = |e: osmpbf::Error| OsmError::Corrupt {
                path: path.to_owned(),
                blob: i,
                message: e.to_string(),
            };
            let blob = blob.map_err(corrupt)?;
            match blob.decode().map_err(corrupt)? {
                BlobDecode::OsmHeader(h) => Ok(Records {
                    header_bbox: h.bbox().map(|b| GeoBox {
                        west_deg: b.left,
                        south_deg: b.bottom.min(b.top),
                        east_deg: b.right,
                        north_deg: b.top.max(b.bottom),
                    }),
                    ..Default::default()
                }),
                BlobDecode::OsmData(block) => Ok(records_of_block(&block)),
                BlobDecode::Unknown(_) => Ok(Records::default()),
            }
        })
        .collect();
    let mut all = Records::default();
    // Report the earliest failing blob, not whichever worker failed first.
    let mut first_err: Option<OsmError> = None;
    for r in per_blob {
        match r {
            Ok(rec) => all.merge(rec),
            Err(e) => {
                let blob_of = |e: &OsmError| match e {
                    OsmError::Corrupt { blob, .. } => *blob,
                    _ => usize::MAX,
                };
                if first_err.as_ref().is_none_or(|f| blob_of(&e) < blob_of(f)) {
                    first_err = Some(e);
                }
            }
        }
    }
    if let Some(e) = first_err {
        return Err(e);
    }
    all.finish();
    if let Some((id, p)) = all.coords.iter().find(|(_, p)| !p.is_valid()) {
        return Err(OsmError::BadNode {
            path: path.to_owned(),
            id: *id,
            lat: p.lat_deg,
            lon: p.lon_deg,
        });
    }
    Ok(all)
}

/// The metric bounding box of a geographic box in `frame`, from points sampled along its
/// edges (the projected box is not exactly a rectangle).
pub fn metric_extent(extent: &GeoBox, frame: &LocalFrame) -> RectM {
    let mut pts: Vec<PointM> = Vec::with_capacity(4 * 33);
    for k in 0..=32 {
        let t = k as f64 / 32.0;
        let lon = extent.west_deg + t * (extent.east_deg - extent.west_deg);
        let lat = extent.south_deg + t * (extent.north_deg - extent.south_deg);
        pts.push(frame.to_local(LatLon::new(extent.south_deg, lon)));
        pts.push(frame.to_local(LatLon::new(extent.north_deg, lon)));
        pts.push(frame.to_local(LatLon::new(lat, extent.west_deg)));
        pts.push(frame.to_local(LatLon::new(lat, extent.east_deg)));
    }
    RectM::bounding(pts.iter()).unwrap_or(RectM::new(PointM::origin(), PointM::origin()))
}

/// Builds a landmark map from a PBF file (see the crate docs for the selection rules).
///
/// Errors: unreadable, truncated or corrupt file; a node with invalid coordinates; a bad
/// bounding box; no landmark in the region.
pub fn build_map(path: &Path, opts: &BuildOptions) -> Result<(LandmarkMap, BuildReport), OsmError> {
    if let Some(b) = &opts.bbox
        && !b.is_valid()
    {
        return Err(OsmError::BadBbox(format!(
            "{},{},{},{}",
            b.west_deg, b.south_deg, b.east_deg, b.north_deg
        )));
    }
    let records = read_records(path)?;
    let data_extent = records.data_bbox();
    let header = records.header_bbox.filter(|b| b.is_valid());
    let (extent, extent_from) = match (opts.bbox, header) {
        (Some(b), _) => (b, ExtentFrom::Bbox),
        (None, Some(b)) => (b, ExtentFrom::Header),
        (None, None) => (
            data_extent.ok_or_else(|| OsmError::Empty {
                path: path.to_owned(),
            })?,
            ExtentFrom::Data,
        ),
    };
    let frame = LocalFrame::new(extent.centre());
    let extent_m = metric_extent(&extent, &frame);
    let (width_m, height_m) = (extent_m.width_m(), extent_m.height_m());
    let fits = |side: f64| side.is_finite() && side > 0.0 && side <= MAX_BUILD_SIDE_M;
    // A box reaching past ±90° of longitude from its centre does not project at all.
    if !(fits(width_m) && fits(height_m)) || extent.east_deg - extent.west_deg >= 90.0 {
        let km = |side: f64| {
            if side.is_finite() {
                side / 1000.0
            } else {
                f64::INFINITY
            }
        };
        return Err(OsmError::ExtentTooLarge {
            path: path.to_owned(),
            from: extent_from.describe(),
            w: extent.west_deg,
            s: extent.south_deg,
            e: extent.east_deg,
            n: extent.north_deg,
            width_km: if extent.east_deg - extent.west_deg >= 90.0 {
                f64::INFINITY
            } else {
                km(width_m)
            },
            height_km: km(height_m),
            max_side_km: MAX_BUILD_SIDE_M / 1000.0,
        });
    }
    let region = extent.with_margin(opts.margin_fraction);
    let (inputs, assembly) = assemble::assemble(&records, &region, &frame);
    if inputs.is_empty() {
        return Err(OsmError::NoLandmarks {
            path: path.to_owned(),
            w: region.west_deg,
            s: region.south_deg,
            e: region.east_deg,
            n: region.north_deg,
            nodes: records.node_count,
            ways: records.ways.len(),
            relations: records.relation_count,
        });
    }
    let source = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let map = LandmarkMap::new(frame, extent, extent_m, source, inputs);
    let report = BuildReport {
        nodes_read: records.node_count,
        ways_read: records.ways.len(),
        relations_read: records.relation_count,
        extent,
        extent_from,
        data_extent,
        region,
        assembly,
    };
    Ok((map, report))
}
