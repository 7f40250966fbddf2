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
            let n = p.positions_m.len();
            for (what, len, optional) in [
                ("latlon_deg", p.latlon_deg.len(), false),
                ("source_rows", p.source_rows.len(), true),
                ("panorama_ids", p.panorama_ids.len(), true),
                ("times_s", p.times_s.len(), true),
            ] {
                if len != n && !(optional && len == 0) {
                    return Err(bad(format!(
                        "path {}: {what} has {len} entries for {n} poses",
                        p.id
                    )));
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
                    return Err(bad(format!(
                        "path {}: {what}[{k}] = {:?} is not finite",
                        p.id, v[k]
                    )));
                }
            }
            if let Some(k) = p
                .latlon_deg
                .iter()
                .position(|q| q[0].abs() > 90.0 || q[1].abs() > 180.0)
            {
                return Err(bad(format!(
                    "path {}: latlon_deg[{k}] = {:?} is not a position on Earth",
                    p.id, p.latlon_deg[k]
                )));
            }
            if let Some(k) = p.times_s.iter().position(|t| !t.is_finite()).or_else(|| {
                p.times_s
                    .windows(2)
                    .position(|w| w[1] < w[0])
                    .map(|k| k + 1)
            }) {
                return Err(bad(format!(
                    "path {}: times_s[{k}] = {} is not finite or runs backwards (times are seconds, non-decreasing)",
                    p.id, p.times_s[k]
                )));
            }
            if p.positions_m.is_empty() || p.odometry_m.len() + 1 != p.positions_m.len() {
                return Err(EvalError::BadPathFile {
                    path: path.to_owned(),
                    message: format!(
                        "path {} has {} poses and {} odometry steps (need poses = steps + 1 >= 1)",
                        p.id,
                        p.positions_m.len(),
                        p.odometry_m.len()
                    ),
                });
            }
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

/// Options of [`random_walks`].
#[derive(Clone, Debug)]
pub struct WalkOptions {
    /// Number of paths.
    pub count: usize,
    /// Path length, metres.
    pub length_m: f64,
    /// Pose spacing along the walk, metres (≥ [`MIN_STEP_M`]).
    pub step_m: f64,
    /// Softmax temperature of the turn model.
    pub turn_temperature: f64,
    /// Odometry noise, m/√m.
    pub sigma_n_m_per_sqrt_m: f64,
    /// Seed of walks and noise.
    pub seed: u64,
}

impl Default for WalkOptions {
    fn default() -> Self {
        WalkOptions {
            count: 100,
            length_m: DEFAULT_LENGTH_M,
            step_m: DEFAULT_STEP_M,
            turn_temperature: DEFAULT_TURN_TEMPERATURE,
            sigma_n_m_per_sqrt_m: loci_core::motion::DEFAULT_SIGMA_N_M_PER_SQRT_M,
            seed: 0,
        }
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

/// Fresh starts one path may take before it is dropped (each start explores the graph
/// from a new random segment; see [`walk_vertices`]).
pub const MAX_STARTS_PER_PATH: usize = 20;

/// Vertex sequence of one walk of at least `length_m` over `graph`, starting on a
/// length-weighted random segment of `component`; `None` when no simple path of that length
/// was found from this start.
///
/// The walk **never revisits a vertex** (the reference's rule): the next vertex is drawn by
/// the turn model among the current vertex's unvisited neighbours. When there is none (a dead
/// end, or a pocket of visited roads) the walk backs up along itself to the last vertex that
/// still has one — depth-first backtracking — so the result is always a simple path along
/// roads, and a vertex once entered is never entered again (each start costs at most one
/// visit per vertex). When it backs up to its start, this start fails.
pub(crate) fn walk_vertices(
    graph: &RoadGraph,
    component: &[u32],
    length_m: f64,
    temperature: f64,
    rng: &mut ChaCha8Rng,
) -> Option<Vec<u32>> {
    // Start: a random segment, chosen with probability proportional to its length.
    let segs: Vec<(u32, u32, f64)> = component
        .iter()
        .flat_map(|&a| {
            graph.adjacency[a as usize].iter().map(move |&b| {
                (
                    a,
                    b,
                    (graph.nodes[a as usize] - graph.nodes[b as usize]).norm(),
                )
            })
        })
        .collect();
    let first = *segs.first()?;
    let total: f64 = segs.iter().map(|s| s.2).sum();
    let mut pick = rng.random::<f64>() * total;
    let mut start = first;
    for s in &segs {
        if pick < s.2 {
            start = *s;
            break;
        }
        pick -= s.2;
    }
    let dist = |a: u32, b: u32| (graph.nodes[b as usize] - graph.nodes[a as usize]).norm();
    let mut visited = vec![false; graph.len()];
    let mut seq = vec![start.0, start.1];
    visited[start.0 as usize] = true;
    visited[start.1 as usize] = true;
    let mut travelled = start.2;
    let mut weights: Vec<f64> = Vec::new();
    let mut cands: Vec<u32> = Vec::new();
    while travelled < length_m {
        let (prev, cur) = (seq[seq.len() - 2], seq[seq.len() - 1]);
        let nb = &graph.adjacency[cur as usize];
        cands.clear();
        cands.extend(nb.iter().copied().filter(|&v| !visited[v as usize]));
        if cands.is_empty() {
            // Stuck: back up one vertex (it stays visited: it leads nowhere new).
            seq.pop();
            travelled -= dist(prev, cur);
            if seq.len() < 2 {
                return None;
            }
            continue;
        }
        let heading = graph.nodes[cur as usize] - graph.nodes[prev as usize];
        weights.clear();
        let h = heading.norm().max(1e-12);
        for &v in &cands {
            let d = graph.nodes[v as usize] - graph.nodes[cur as usize];
            let cos = heading.dot(&d) / (h * d.norm().max(1e-12));
            weights.push(cos / temperature);
        }
        let m = weights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        for w in weights.iter_mut() {
            *w = (*w - m).exp();
            sum += *w;
        }
        let mut pick = rng.random::<f64>() * sum;
        let mut next = cands[cands.len() - 1];
        for (i, &w) in weights.iter().enumerate() {
            if pick < w {
                next = cands[i];
                break;
            }
            pick -= w;
        }
        travelled += dist(cur, next);
        visited[next as usize] = true;
        seq.push(next);
    }
    Some(seq)
}

/// What [`random_walks_reported`] made: how many paths, how many starts it abandoned, and
/// the lengths of the paths it kept.
#[derive(Clone, Debug, PartialEq)]
pub struct WalkReport {
    /// Paths asked for.
    pub requested: usize,
    /// Paths made (each of the requested length).
    pub produced: usize,
    /// Paths dropped after [`MAX_STARTS_PER_PATH`] starts without a simple path long enough.
    pub dropped: usize,
    /// Starts abandoned (the walk backed up to its start) over all paths.
    pub failed_starts: usize,
    /// Shortest, median and longest path length along the poses, metres.
    pub length_m: [f64; 3],
}

/// The counts only: `loci paths` prints the length distribution of every path set, walks or
/// trajectory windows, on a line of its own.
impl std::fmt::Display for WalkReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} paths; {} dropped (no simple path that long from {MAX_STARTS_PER_PATH} starts), {} starts abandoned",
            self.produced, self.requested, self.dropped, self.failed_starts
        )
    }
}

/// Points every `step_m` along the polyline `pts`, from its start up to `length_m`.
pub fn resample(pts: &[PointM], step_m: f64, length_m: f64) -> Vec<PointM> {
    let mut out = Vec::new();
    let Some(&first) = pts.first() else {
        return out;
    };
    out.push(first);
    let mut next_s = step_m;
    let mut s0 = 0.0;
    for w in pts.windows(2) {
        let seg = (w[1] - w[0]).norm();
        while next_s <= s0 + seg && next_s <= length_m + 1e-9 {
            let t = if seg > 0.0 { (next_s - s0) / seg } else { 0.0 };
            out.push(w[0] + (w[1] - w[0]) * t);
            next_s += step_m;
        }
        s0 += seg;
        if next_s > length_m + 1e-9 {
            break;
        }
    }
    out
}

/// Random walks over the road graph (see [`WalkOptions`] and docs/method.md's turn model:
/// softmax over the cosine between heading and neighbour direction, never revisiting a
/// vertex — [`walk_vertices`]). Each walk starts on the largest connected component. The
/// set's paths are those [`random_walks_reported`] kept.
pub fn random_walks(
    graph: &RoadGraph,
    frame: &LocalFrame,
    opts: &WalkOptions,
) -> Result<PathSet, EvalError> {
    random_walks_reported(graph, frame, opts).map(|(set, _)| set)
}

/// [`random_walks`] with its report. A path that finds no simple path of `length_m` from
/// [`MAX_STARTS_PER_PATH`] starts is dropped and counted (the ids of kept paths stay
/// consecutive); when every path is dropped, the error says how long a walk may be.
pub fn random_walks_reported(
    graph: &RoadGraph,
    frame: &LocalFrame,
    opts: &WalkOptions,
) -> Result<(PathSet, WalkReport), EvalError> {
    check_common(opts.step_m, opts.length_m, opts.count)?;
    let component = graph.largest_component();
    if component.len() < 2 {
        return Err(EvalError::NoRoads);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut paths = Vec::with_capacity(opts.count);
    let (mut dropped, mut failed_starts) = (0, 0);
    let mut lengths = Vec::with_capacity(opts.count);
    for _ in 0..opts.count {
        let mut found = None;
        for _ in 0..MAX_STARTS_PER_PATH {
            match walk_vertices(
                graph,
                &component,
                opts.length_m,
                opts.turn_temperature,
                &mut rng,
            ) {
                Some(seq) => {
                    found = Some(seq);
                    break;
                }
                None => failed_starts += 1,
            }
        }
        let Some(seq) = found else {
            dropped += 1;
            continue;
        };
        let pts: Vec<PointM> = seq.iter().map(|&v| graph.nodes[v as usize]).collect();
        let poses = resample(&pts, opts.step_m, opts.length_m);
        lengths.push(poses.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>());
        paths.push(make_path(
            paths.len(),
            false,
            poses,
            Vec::new(),
            Vec::new(),
            Vec::new(),
            frame,
            opts.sigma_n_m_per_sqrt_m,
            opts.seed,
        ));
    }
    if paths.is_empty() {
        return Err(EvalError::BadOption(format!(
            "no walk of {} m without revisiting a road vertex was found ({} starts over {} paths): the road network's largest component holds {:.0} m of road; ask for shorter paths",
            opts.length_m,
            failed_starts,
            opts.count,
            graph.component_length_m(&component)
        )));
    }
    lengths.sort_by(f64::total_cmp);
    let report = WalkReport {
        requested: opts.count,
        produced: paths.len(),
        dropped,
        failed_starts,
        length_m: [
            lengths[0],
            lengths[lengths.len() / 2],
            lengths[lengths.len() - 1],
        ],
    };
    let set = PathSet {
        format: PATHS_FORMAT.into(),
        version: PATHS_VERSION,
        map_origin: frame.origin(),
        generator: "random-walk".into(),
        sigma_n_m_per_sqrt_m: opts.sigma_n_m_per_sqrt_m,
        seed: opts.seed,
        paths,
    };
    Ok((set, report))
}

/// One row of a user trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryPoint {
    /// 1-based data row in the file (the header is row 0).
    pub row: usize,
    /// Position.
    pub position: LatLon,
    /// Optional time stamp, seconds (as given).
    pub time_s: Option<f64>,
    /// Optional panorama id (`id`, `pano_id` or `panorama_id` column).
    pub panorama_id: Option<String>,
}

/// Reads a trajectory CSV with a header naming `lat` and `lon` (and optionally `time` and a
/// panorama id column `id`, `pano_id` or `panorama_id`), in any order; other columns are
/// ignored.
pub fn read_trajectory_csv(path: &Path) -> Result<Vec<TrajectoryPoint>, EvalError> {
    let bad = |row: usize, message: String| EvalError::BadTrajectory {
        path: path.to_owned(),
        row,
        message,
    };
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| bad(0, e.to_string()))?;
    let headers = rdr.headers().map_err(|e| bad(0, e.to_string()))?.clone();
    let col = |name: &str| headers.iter().position(|h| h.eq_ignore_ascii_case(name));
    let (Some(lat_c), Some(lon_c)) = (col("lat"), col("lon")) else {
        return Err(bad(
            0,
            format!(
                "header must name `lat` and `lon` columns, found {:?}",
                headers.iter().collect::<Vec<_>>()
            ),
        ));
    };
    let time_c = col("time");
    let id_c = col("id")
        .or_else(|| col("pano_id"))
        .or_else(|| col("panorama_id"));
    let mut out = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let row = i + 1;
        let rec = rec.map_err(|e| bad(row, e.to_string()))?;
        let field = |c: usize, name: &str| -> Result<f64, EvalError> {
            let s = rec.get(c).unwrap_or("");
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(row, format!("`{name}` is {s:?}, not a number")))
        };
        let position = LatLon::new(field(lat_c, "lat")?, field(lon_c, "lon")?);
        if !position.is_valid() {
            return Err(bad(
                row,
                format!(
                    "({}, {}) is not a valid lat,lon",
                    position.lat_deg, position.lon_deg
                ),
            ));
        }
        let time_s = match time_c {
            Some(c) if !rec.get(c).unwrap_or("").is_empty() => Some(field(c, "time")?),
            _ => None,
        };
        let panorama_id = id_c
            .and_then(|c| rec.get(c))
            .filter(|s| !s.is_empty())
            .map(str::to_owned);
        out.push(TrajectoryPoint {
            row,
            position,
            time_s,
            panorama_id,
        });
    }
    if out.len() < 2 {
        return Err(bad(
            0,
            format!("needs at least 2 rows, found {}", out.len()),
        ));
    }
    Ok(out)
}

/// Options of [`trajectory_windows`].
#[derive(Clone, Debug)]
pub struct WindowOptions {
    /// Number of windows (half forward, half reversed; an odd count gives one more forward).
    pub count: usize,
    /// Window length, metres.
    pub length_m: f64,
    /// Minimum spacing of kept trajectory points, metres.
    pub min_spacing_m: f64,
    /// Odometry noise, m/√m.
    pub sigma_n_m_per_sqrt_m: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for WindowOptions {
    fn default() -> Self {
        WindowOptions {
            count: 1000,
            length_m: DEFAULT_LENGTH_M,
            min_spacing_m: MIN_STEP_M,
            sigma_n_m_per_sqrt_m: loci_core::motion::DEFAULT_SIGMA_N_M_PER_SQRT_M,
            seed: 0,
        }
    }
}

/// Keeps trajectory points at least `min_spacing_m` from the last kept one (paper §Path
/// sampling). Returns indices into `pts`.
pub fn downsample(pts: &[PointM], min_spacing_m: f64) -> Vec<usize> {
    let mut keep: Vec<usize> = Vec::new();
    for (i, p) in pts.iter().enumerate() {
        match keep.last() {
            Some(&j) if (p - pts[j]).norm() < min_spacing_m => {}
            _ => keep.push(i),
        }
    }
    keep
}

/// Windows of `length_m` over a trajectory (paper §Path sampling): the trajectory is
/// downsampled to `min_spacing_m`, then half the windows run forward with starts spread
/// evenly over [0, total − length], half over the reversed trajectory likewise. A window
/// holds the kept points whose arc length lies in [start, start + length].
pub fn trajectory_windows(
    traj: &[TrajectoryPoint],
    frame: &LocalFrame,
    bounds: &RectM,
    file: &Path,
    opts: &WindowOptions,
) -> Result<PathSet, EvalError> {
    check_common(opts.min_spacing_m, opts.length_m, opts.count)?;
    let pts: Vec<PointM> = traj.iter().map(|t| frame.to_local(t.position)).collect();
    if let Some(i) = pts.iter().position(|p| !bounds.contains(*p)) {
        return Err(EvalError::BadTrajectory {
            path: file.to_owned(),
            row: traj[i].row,
            message: format!(
                "({:.6}, {:.6}) lies outside the map extent",
                traj[i].position.lat_deg, traj[i].position.lon_deg
            ),
        });
    }
    let keep = downsample(&pts, opts.min_spacing_m);
    let kept: Vec<PointM> = keep.iter().map(|&i| pts[i]).collect();
    let rows: Vec<usize> = keep.iter().map(|&i| traj[i].row).collect();
    let has_ids = traj.iter().all(|t| t.panorama_id.is_some());
    // Times only when every row has one, in order (a clock that runs backwards is not a
    // time axis evo can associate on).
    let times: Option<Vec<f64>> = keep.iter().map(|&i| traj[i].time_s).collect();
    let times = times.filter(|t| t.windows(2).all(|w| w[0] <= w[1]));
    let ids: Vec<String> = keep
        .iter()
        .map(|&i| traj[i].panorama_id.clone().unwrap_or_default())
        .collect();
    let mut s = vec![0.0];
    for w in kept.windows(2) {
        s.push(s[s.len() - 1] + (w[1] - w[0]).norm());
    }
    let total = s[s.len() - 1];
    if total < opts.length_m {
        return Err(EvalError::BadTrajectory {
            path: file.to_owned(),
            row: 0,
            message: format!(
                "trajectory is {total:.0} m long after downsampling, shorter than the {:.0} m window",
                opts.length_m
            ),
        });
    }
    let n_fwd = opts.count.div_ceil(2);
    let n_rev = opts.count / 2;
    let starts = |n: usize| -> Vec<f64> {
        let span = total - opts.length_m;
        (0..n)
            .map(|k| {
                if n > 1 {
                    span * k as f64 / (n - 1) as f64
                } else {
                    0.0
                }
            })
            .collect()
    };
    let mut paths = Vec::with_capacity(opts.count);
    for (reversed, n) in [(false, n_fwd), (true, n_rev)] {
        for start in starts(n) {
            let idx: Vec<usize> = if reversed {
                (0..kept.len())
                    .rev()
                    .filter(|&i| {
                        let sr = total - s[i];
                        sr >= start - 1e-9 && sr <= start + opts.length_m + 1e-9
                    })
                    .collect()
            } else {
                (0..kept.len())
                    .filter(|&i| s[i] >= start - 1e-9 && s[i] <= start + opts.length_m + 1e-9)
                    .collect()
            };
            let id = paths.len();
            paths.push(make_path(
                id,
                reversed,
                idx.iter().map(|&i| kept[i]).collect(),
                idx.iter().map(|&i| rows[i]).collect(),
                if has_ids {
                    idx.iter().map(|&i| ids[i].clone()).collect()
                } else {
                    Vec::new()
                },
                match (&times, reversed) {
                    (Some(t), false) => idx.iter().map(|&i| t[i]).collect(),
                    _ => Vec::new(),
                },
                frame,
                opts.sigma_n_m_per_sqrt_m,
                opts.seed,
            ));
        }
    }
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok(PathSet {
        format: PATHS_FORMAT.into(),
        version: PATHS_VERSION,
        map_origin: frame.origin(),
        generator: format!("trajectory:{name}"),
        sigma_n_m_per_sqrt_m: opts.sigma_n_m_per_sqrt_m,
        seed: opts.seed,
        paths,
    })
}
