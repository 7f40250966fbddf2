//! The line protocol: one JSON object per line in, one per line out (docs/serve.md).
//!
//! In: `odometry` (`dx_m`, `dy_m`: east/north in the map frame since the last message,
//! metres; optional `t`, seconds), `annotations` (`id`, `annotations` as in the annotation
//! JSONL), `panorama` (`id`, `path`: the configured extractor reads the picture), `reset`
//! (`prior`: `"uniform"`, `{"circle": {"lat_deg", "lon_deg", "radius_m"}}` or `{"polygon":
//! {"latlon_deg": [[lat, lon], …]}}` or `{"npy": {"path"}}`), `checkpoint` (`path`), `estimate`,
//! `belief` (`path`: the belief as `.npy`). Out: an
//! `estimate` after every `annotations` and `panorama` message and on request, and an
//! `error` naming what is wrong for every bad message — after which the session goes on with
//! its belief untouched.

use loci_core::annotations::StoredAnnotation;
use serde::Deserialize;
use std::path::PathBuf;

/// Longest line accepted, bytes (`--max-line-bytes`).
pub const DEFAULT_MAX_LINE_BYTES: usize = 1 << 20;
/// Most annotations one message may carry (`--max-annotations`).
pub const DEFAULT_MAX_ANNOTATIONS: usize = 1000;
/// Longest odometry displacement one message may carry, metres (a robot reports far more
/// often; a larger value is a unit error).
pub const MAX_DISPLACEMENT_M: f64 = 10_000.0;

/// One message in.
#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Message {
    /// A displacement since the last message.
    Odometry {
        /// East, metres.
        dx_m: f64,
        /// North, metres.
        dy_m: f64,
        /// Time, seconds (recorded, not used).
        #[serde(default)]
        t: Option<f64>,
    },
    /// Annotations of one panorama.
    Annotations {
        /// The panorama's id.
        id: String,
        /// As in the annotation JSONL (`{"tags": {…}, "confidence": …}` or a tag object).
        annotations: Vec<StoredAnnotation>,
    },
    /// A picture for the configured extractor.
    Panorama {
        /// The panorama's id.
        id: String,
        /// The picture (JPEG or PNG, 2:1).
        path: PathBuf,
    },
    /// A new belief.
    Reset {
        /// The prior.
        prior: PriorSpec,
    },
    /// Write the session's state to a file.
    Checkpoint {
        /// The file (written atomically).
        path: PathBuf,
    },
    /// Answer with the estimate.
    Estimate {},
    /// The belief: written as a `.npy` array (rows × cols of the grid, f32 probabilities;
    /// row 0 the southernmost, column 0 the westernmost) when `path` is given, and its
    /// `top_k` most probable cells listed; answered with a `belief` object giving the grid.
    Belief {
        /// The file (written atomically).
        #[serde(default)]
        path: Option<PathBuf>,
        /// How many of the most probable cells to list (at most 10000).
        #[serde(default)]
        top_k: Option<usize>,
    },
}

/// A reset's prior.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum PriorSpec {
    /// `"uniform"`.
    Named(String),
    /// A region.
    Region(Region),
}

/// A region of the map, in WGS84 degrees.
#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Region {
    /// Every cell whose centre is within `radius_m` of the point.
    Circle {
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
        /// Radius, metres.
        radius_m: f64,
    },
    /// Every cell whose centre is inside the polygon.
    Polygon {
        /// Its corners `[lat, lon]`, degrees (at least three).
        latlon_deg: Vec<[f64; 2]>,
    },
    /// A belief from a `.npy` file of the grid's shape (what a `belief` message writes, from
    /// this robot or another): non-negative finite weights, normalised here.
    Npy {
        /// The file.
        path: PathBuf,
    },
}

/// The `error` object of a bad message.
pub fn error_reply(message: impl Into<String>) -> serde_json::Value {
    serde_json::json!({"type": "error", "message": message.into()})
}
