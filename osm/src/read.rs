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
    let extent = match opts.bbox.or(records.header_bbox).filter(|b| b.is_valid()) {
        Some(b) => b,
        None => records.data_bbox().ok_or_else(|| OsmError::Empty {
            path: path.to_owned(),
        })?,
    };
    let region = extent.with_margin(opts.margin_fraction);
    let frame = LocalFrame::new(extent.centre());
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
    let map = LandmarkMap::new(
        frame,
        extent,
        metric_extent(&extent, &frame),
        source,
        inputs,
    );
    let report = BuildReport {
        nodes_read: records.node_count,
        ways_read: records.ways.len(),
        relations_read: records.relation_count,
        extent,
        region,
        assembly,
    };
    Ok((map, report))
}
