//! Evaluation paths: random walks over the road graph and fixed-length windows of recorded
//! trajectories, each with seeded noisy odometry, and their JSON file format.
//!
//! File format (`loci-paths`, version 1), one JSON object:
//!
//! ```json
//! { "format": "loci-paths", "version": 1,
//!   "map_origin": {"lat_deg": 60.17, "lon_deg": 24.94},
//!   "generator": "random-walk",          // or "trajectory:<file name>"
//!   "sigma_n_m_per_sqrt_m": 0.141, "seed": 0,
//!   "paths": [ { "id": 0, "reversed": false,
//!                "positions_m": [[x, y], ...],      // true poses, metres in the map frame
//!                "latlon_deg": [[lat, lon], ...],   // the same poses, WGS84 degrees
//!                "odometry_m": [[dx, dy], ...],     // noisy displacement pose k → k+1
//!                "source_rows": [2, 3, ...],        // trajectory rows (CSV only)
//!                "panorama_ids": ["a", "b", ...],   // the CSV's `id` column, if any
//!                "times_s": [t0, t1, ...] } ] }     // the CSV's `time` column, if any
//! ```
//!
//! `times_s` is kept for forward windows of a trajectory whose every row has a time, in
//! the CSV's order (non-decreasing); a reversed window is not a recorded motion in time and
//! has none. Exports use it as the pose time (`loci export-trajectory`), else the distance.
//!
//! Odometry is the true displacement plus N(0, σ_n²·d) noise per axis, d the distance of the
//! step (paper §Path Experiment Setup). The noise of path `i` comes from a ChaCha8 stream
//! selected by `(seed, i)`, so it does not depend on how many paths are made or in which
//! order they are processed.

use crate::error::EvalError;
use crate::roads::RoadGraph;
use loci_core::{LatLon, LocalFrame, PointM, RectM, VectorM};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::path::Path;

mod trajectory;
pub(crate) mod walks;

pub use trajectory::{
    TrajectoryPoint, WindowOptions, downsample, read_trajectory_csv, trajectory_windows,
};
pub use walks::{
    MAX_STARTS_PER_PATH, WalkOptions, WalkReport, random_walks, random_walks_reported, resample,
};

/// Format name written into every path file.
pub const PATHS_FORMAT: &str = "loci-paths";
/// Version of the path file format.
pub const PATHS_VERSION: u32 = 1;
/// Default spacing of random-walk poses, metres (the issue's default; at least 5 m).
pub const DEFAULT_STEP_M: f64 = 10.0;
/// Smallest allowed pose spacing, metres (paper §Path sampling: ≥ 5 m).
pub const MIN_STEP_M: f64 = 5.0;
/// Default path length, metres (paper: 3 km windows for recorded trajectories).
pub const DEFAULT_LENGTH_M: f64 = 3000.0;
/// Turn-model temperature (docs/method.md: softmax over heading cosine, temperature 0.1).
pub const DEFAULT_TURN_TEMPERATURE: f64 = 0.1;

/// One evaluation path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalPath {
    /// Index in the path set.
    pub id: usize,
    /// True when this is a reversed trajectory window.
    #[serde(default)]
    pub reversed: bool,
    /// True poses, metres in the map frame.
    pub positions_m: Vec<[f64; 2]>,
    /// The same poses in WGS84 degrees (lat, lon).
    pub latlon_deg: Vec<[f64; 2]>,
    /// Noisy odometry from pose k to k+1 (one fewer than poses), metres.
    pub odometry_m: Vec<[f64; 2]>,
    /// For trajectory windows: the 1-based data row of the CSV each pose came from.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub source_rows: Vec<usize>,
    /// Panorama id of each pose (from a trajectory's `id`, `pano_id` or `panorama_id`
    /// column); empty when the poses have no panoramas of their own.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub panorama_ids: Vec<String>,
    /// Recorded time of each pose, seconds (a trajectory's `time` column, forward windows
    /// only, non-decreasing); empty when the poses have no times.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub times_s: Vec<f64>,
}

impl EvalPath {
    /// Pose `k` as a point.
    pub fn position(&self, k: usize) -> PointM {
        PointM::new(self.positions_m[k][0], self.positions_m[k][1])
    }

    /// Odometry of step `k` (pose k → k+1) as a vector.
    pub fn odometry(&self, k: usize) -> VectorM {
        VectorM::new(self.odometry_m[k][0], self.odometry_m[k][1])
    }

    /// True distance travelled from pose k to k+1, metres.
    pub fn step_length_m(&self, k: usize) -> f64 {
        (self.position(k + 1) - self.position(k)).norm()
    }

    /// The panorama id of pose `k`: the recorded one, else `path<id>-step<k>`.
    pub fn panorama_id(&self, k: usize) -> String {
        self.panorama_ids
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("path{}-step{k}", self.id))
    }

    /// True length of the path, metres.
    pub fn length_m(&self) -> f64 {
        (0..self.positions_m.len().saturating_sub(1))
            .map(|k| self.step_length_m(k))
            .sum()
    }
}

/// A set of paths for one map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathSet {
    /// Always [`PATHS_FORMAT`].
    pub format: String,
    /// Always [`PATHS_VERSION`].
    pub version: u32,
    /// Origin of the map frame the positions are in.
    pub map_origin: LatLon,
    /// How the paths were made.
    pub generator: String,
    /// Odometry noise, m/√m.
    pub sigma_n_m_per_sqrt_m: f64,
    /// Seed of the noise (and of the walks).
    pub seed: u64,
    /// The paths.
    pub paths: Vec<EvalPath>,
}

/// Prefix of [`PathSet::generator`] for windows of a recorded trajectory.
pub const TRAJECTORY_GENERATOR_PREFIX: &str = "trajectory";

impl PathSet {
    /// Whether the paths are windows of a recorded trajectory (their poses are a recorded
    /// track, not a simulation): a simulator would observe that track.
    pub fn is_recorded(&self) -> bool {
        self.generator.starts_with(TRAJECTORY_GENERATOR_PREFIX)
    }

    /// Writes the set as JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<(), EvalError> {
        loci_core::io::write_atomically(path, |w| {
            serde_json::to_writer(&mut *w, self).map_err(std::io::Error::other)?;
            w.write_all(b"\n")
        })
        .map_err(|source| EvalError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// Reads a set written by [`PathSet::save`] and checks its format, version and shape.
    pub fn load(path: &Path) -> Result<PathSet, EvalError> {
        let text = loci_core::io::read_text(path).map_err(|source| EvalError::Io {
            path: path.to_owned(),
            source,
        })?;
        let set: PathSet = serde_json::from_str(&text).map_err(|e| EvalError::BadPathFile {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        if set.format != PATHS_FORMAT || set.version != PATHS_VERSION {
            return Err(EvalError::BadPathFile {
                path: path.to_owned(),
                message: format!(
                    "format {:?} version {} (this build reads {PATHS_FORMAT:?} version {PATHS_VERSION})",
                    set.format, set.version
                ),
            });
        }
        let bad = |message: String| EvalError::BadPathFile {
            path: path.to_owned(),
            message,
        };
        if !(set.sigma_n_m_per_sqrt_m.is_finite() && set.sigma_n_m_per_sqrt_m >= 0.0) {
            return Err(bad(format!(
                "sigma_n_m_per_sqrt_m {} is not a finite number >= 0",
                set.sigma_n_m_per_sqrt_m
            )));
        }
        if set.paths.is_empty() {
            return Err(bad("the file holds no path".into()));
        }
        let mut ids = std::collections::HashSet::new();
        for p in &set.paths {
            if !ids.insert(p.id) {
                return Err(bad(format!(
                    "path id {} appears twice (every path needs its own id: results are keyed by it)",
                    p.id
                )));
            }
            check_path(p).map_err(bad)?;
        }
        Ok(set)
    }

    /// Checks that the set was made for a map with `frame` and that every pose lies inside
    /// `bounds` (the filter grid).
    pub fn check_against(
        &self,
        frame: &LocalFrame,
        bounds: &RectM,
        file: &Path,
    ) -> Result<(), EvalError> {
        let o = frame.origin();
        if (o.lat_deg - self.map_origin.lat_deg).abs() > 1e-9
            || (o.lon_deg - self.map_origin.lon_deg).abs() > 1e-9
        {
            return Err(EvalError::MapMismatch {
                path: file.to_owned(),
                paths_origin: self.map_origin,
                map_origin: o,
            });
        }
        // One odometry step longer than the grid's diagonal cannot be represented (the motion
        // update would shift every cell off the grid) and is an error, not a hang.
        let diagonal_m = bounds.width_m().hypot(bounds.height_m());
        for p in &self.paths {
            let length = |k: usize| p.odometry_m[k][0].hypot(p.odometry_m[k][1]);
            if let Some(k) = (0..p.odometry_m.len()).find(|&k| length(k) > diagonal_m) {
                return Err(EvalError::BadPathFile {
                    path: file.to_owned(),
                    message: format!(
                        "path {}: odometry step {k} is {:.3e} m long, more than the grid's diagonal ({diagonal_m:.0} m)",
                        p.id,
                        length(k)
                    ),
                });
            }
            if let Some(k) = (0..p.positions_m.len()).find(|&k| !bounds.contains(p.position(k))) {
                return Err(EvalError::OffGrid {
                    path: file.to_owned(),
                    path_id: p.id,
                    pose: k,
                    x_m: p.positions_m[k][0],
                    y_m: p.positions_m[k][1],
                });
            }
        }
        Ok(())
    }
}

/// Adds seeded odometry noise to the true displacements of `positions`.
pub fn noisy_odometry(
    positions: &[PointM],
    sigma_n_m_per_sqrt_m: f64,
    seed: u64,
    stream: u64,
) -> Vec<[f64; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    positions
        .windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            let sigma = sigma_n_m_per_sqrt_m * d.norm().sqrt();
            let nx: f64 = StandardNormal.sample(&mut rng);
            let ny: f64 = StandardNormal.sample(&mut rng);
            [d.x + sigma * nx, d.y + sigma * ny]
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn make_path(
    id: usize,
    reversed: bool,
    positions: Vec<PointM>,
    source_rows: Vec<usize>,
    panorama_ids: Vec<String>,
    times_s: Vec<f64>,
    frame: &LocalFrame,
    sigma_n: f64,
    seed: u64,
) -> EvalPath {
    let odometry_m = noisy_odometry(&positions, sigma_n, seed, id as u64);
    EvalPath {
        id,
        reversed,
        latlon_deg: positions
            .iter()
            .map(|&p| {
                let g = frame.to_geo(p);
                [g.lat_deg, g.lon_deg]
            })
            .collect(),
        positions_m: positions.iter().map(|p| [p.x, p.y]).collect(),
        odometry_m,
        source_rows,
        panorama_ids,
        times_s,
    }
}

fn check_common(step_m: f64, length_m: f64, count: usize) -> Result<(), EvalError> {
    if !(step_m >= MIN_STEP_M && step_m.is_finite()) {
        return Err(EvalError::BadOption(format!(
            "step_m = {step_m}: poses must be at least {MIN_STEP_M} m apart"
        )));
    }
    if !(length_m > step_m && length_m.is_finite()) {
        return Err(EvalError::BadOption(format!(
            "length_m = {length_m} must exceed step_m = {step_m}"
        )));
    }
    if count == 0 {
        return Err(EvalError::BadOption("count must be at least 1".into()));
    }
    if count > MAX_PATHS {
        return Err(EvalError::BadOption(format!(
            "count = {count}: at most {MAX_PATHS} paths per set (the paper's largest evaluation has 5,000)"
        )));
    }
    let poses = length_m / step_m;
    if poses > MAX_POSES_PER_PATH as f64 {
        return Err(EvalError::BadOption(format!(
            "length_m = {length_m} at step_m = {step_m} would be {poses:.3e} poses per path, more than {MAX_POSES_PER_PATH}"
        )));
    }
    Ok(())
}

/// Most paths in one set.
pub const MAX_PATHS: usize = 1_000_000;
/// Most poses of one generated path (10,000 km at the default 10 m spacing).
pub const MAX_POSES_PER_PATH: usize = 1_000_000;

/// The shape of one stored path: every per-pose list as long as its poses (or empty where
/// optional), finite numbers, positions on Earth, non-decreasing times, one more pose than
/// odometry steps.
fn check_path(p: &EvalPath) -> Result<(), String> {
    let n = p.positions_m.len();
    for (what, len, optional) in [
        ("latlon_deg", p.latlon_deg.len(), false),
        ("source_rows", p.source_rows.len(), true),
        ("panorama_ids", p.panorama_ids.len(), true),
        ("times_s", p.times_s.len(), true),
    ] {
        if len != n && !(optional && len == 0) {
            return Err(format!(
                "path {}: {what} has {len} entries for {n} poses",
                p.id
            ));
        }
    }
    let finite = |v: &[[f64; 2]]| {
        v.iter()
            .position(|q| !(q[0].is_finite() && q[1].is_finite()))
    };
    for (what, v) in [
        ("positions_m", &p.positions_m),
        ("odometry_m", &p.odometry_m),
        ("latlon_deg", &p.latlon_deg),
    ] {
        if let Some(k) = finite(v) {
            return Err(format!(
                "path {}: {what}[{k}] = {:?} is not finite",
                p.id, v[k]
            ));
        }
    }
    if let Some(k) = p
        .latlon_deg
        .iter()
        .position(|q| q[0].abs() > 90.0 || q[1].abs() > 180.0)
    {
        return Err(format!(
            "path {}: latlon_deg[{k}] = {:?} is not a position on Earth",
            p.id, p.latlon_deg[k]
        ));
    }
    if let Some(k) = p.times_s.iter().position(|t| !t.is_finite()).or_else(|| {
        p.times_s
            .windows(2)
            .position(|w| w[1] < w[0])
            .map(|k| k + 1)
    }) {
        return Err(format!(
            "path {}: times_s[{k}] = {} is not finite or runs backwards (times are seconds, non-decreasing)",
            p.id, p.times_s[k]
        ));
    }
    if p.positions_m.is_empty() || p.odometry_m.len() + 1 != p.positions_m.len() {
        return Err(format!(
            "path {} has {} poses and {} odometry steps (need poses = steps + 1 >= 1)",
            p.id,
            p.positions_m.len(),
            p.odometry_m.len()
        ));
    }
    Ok(())
}
