//! Errors of the evaluation crate.

use loci_core::LatLon;
use std::path::PathBuf;

/// Errors making paths, running filters and writing results.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A path file is malformed.
    #[error("{}: not a valid path file: {message}", path.display())]
    BadPathFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A trajectory CSV row (or the file as a whole, row 0) is malformed.
    #[error("{}: row {row}: {message}", path.display())]
    BadTrajectory {
        /// The file.
        path: PathBuf,
        /// 1-based data row (0 = header or whole file).
        row: usize,
        /// What is wrong.
        message: String,
    },
    /// A path file was made for another map.
    #[error("{}: paths were made for a map with origin ({:.6}, {:.6}) but this map's origin is ({:.6}, {:.6})", path.display(), paths_origin.lat_deg, paths_origin.lon_deg, map_origin.lat_deg, map_origin.lon_deg)]
    MapMismatch {
        /// The path file.
        path: PathBuf,
        /// Origin recorded in the path file.
        paths_origin: LatLon,
        /// Origin of the map.
        map_origin: LatLon,
    },
    /// A pose lies outside the filter grid.
    #[error("{}: path {path_id} pose {pose} at ({x_m:.1}, {y_m:.1}) m leaves the filter grid", path.display())]
    OffGrid {
        /// The path file.
        path: PathBuf,
        /// Path id.
        path_id: usize,
        /// Pose index.
        pose: usize,
        /// x of the pose, metres.
        x_m: f64,
        /// y of the pose, metres.
        y_m: f64,
    },
    /// A results file (`paths.csv`, `steps.csv`) is malformed; line 1 is the header.
    #[error("{}: line {line}: {message}", path.display())]
    BadResults {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The map has no usable road graph.
    #[error("the map has no connected highway ways inside its extent to walk on")]
    NoRoads,
    /// An option is out of range.
    #[error("bad option: {0}")]
    BadOption(String),
    /// A composite county cannot be made from these sources and targets
    /// ([`crate::compose::compose`]).
    #[error("{0}")]
    Compose(String),
    /// The filter refused a step.
    #[error("path {path_id} step {step}: {source}")]
    Filter {
        /// Path id.
        path_id: usize,
        /// Step index.
        step: usize,
        /// The filter's error.
        source: loci_core::FilterError,
    },
    /// An observation component failed.
    #[error("path {path_id} step {step}: {source}")]
    Component {
        /// Path id.
        path_id: usize,
        /// Step index.
        step: usize,
        /// The component's error.
        source: loci_core::ComponentError,
    },
}
