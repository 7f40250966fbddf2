use std::path::PathBuf;

/// Errors turning a PBF file into a landmark map.
#[derive(Debug, thiserror::Error)]
pub enum OsmError {
    /// The file could not be opened or read.
    #[error("{}: cannot read OSM PBF: {message}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The file is not valid PBF (truncated, corrupt compression, bad protobuf).
    #[error("{}: corrupt or truncated OSM PBF (blob {blob}): {message}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// 0-based index of the blob that failed.
        blob: usize,
        /// The decoder's message.
        message: String,
    },
    /// A node has coordinates outside [-90, 90] × [-180, 180] or not finite.
    #[error("{}: node {id} has invalid coordinates ({lat}, {lon})", path.display())]
    BadNode {
        /// The file.
        path: PathBuf,
        /// OSM node id.
        id: i64,
        /// Latitude read.
        lat: f64,
        /// Longitude read.
        lon: f64,
    },
    /// The file holds no node at all, so no region can be derived.
    #[error("{}: the file contains no nodes", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// No element survived selection in the region.
    #[error("{}: no landmarks in region W {w:.5} S {s:.5} E {e:.5} N {n:.5} ({nodes} nodes, {ways} ways, {relations} relations read)", path.display())]
    NoLandmarks {
        /// The file.
        path: PathBuf,
        /// West edge, degrees.
        w: f64,
        /// South edge, degrees.
        s: f64,
        /// East edge, degrees.
        e: f64,
        /// North edge, degrees.
        n: f64,
        /// Nodes in the file.
        nodes: usize,
        /// Ways in the file.
        ways: usize,
        /// Relations in the file.
        relations: usize,
    },
    /// The extent is wider or taller than one local metric frame represents faithfully.
    #[error("{}: the map extent W {w:.5} S {s:.5} E {e:.5} N {n:.5} ({from}) spans {width_km:.0} km × {height_km:.0} km; one map's local frame covers at most {max_side_km:.0} km a side (transverse Mercator scale error grows with distance from the centre); build a smaller region with --bbox W,S,E,N", path.display())]
    ExtentTooLarge {
        /// The file.
        path: PathBuf,
        /// Where the extent came from (`--bbox`, the file header, the data).
        from: &'static str,
        /// West edge, degrees.
        w: f64,
        /// South edge, degrees.
        s: f64,
        /// East edge, degrees.
        e: f64,
        /// North edge, degrees.
        n: f64,
        /// Width, km (infinite when it does not project).
        width_km: f64,
        /// Height, km.
        height_km: f64,
        /// The limit, km.
        max_side_km: f64,
    },
    /// The bounding box given is not ordered or out of range.
    #[error("bad --bbox {0}: expected W,S,E,N in degrees with W < E and S < N")]
    BadBbox(String),
}
