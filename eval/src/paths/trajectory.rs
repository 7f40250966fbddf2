//! Fixed-length windows of a recorded trajectory (a CSV of positions, optional ids and times).

use super::*;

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

/// `n` window starts spread evenly over [0, `span`] (one: at 0).
fn window_starts(n: usize, span: f64) -> Vec<f64> {
    (0..n)
        .map(|k| {
            if n > 1 {
                span * k as f64 / (n - 1) as f64
            } else {
                0.0
            }
        })
        .collect()
}

/// The points (by index, in travel order) whose arc length `s` — measured from the end when
/// `reversed` — lies in [start, start + length].
fn window_indices(s: &[f64], total: f64, start: f64, length: f64, reversed: bool) -> Vec<usize> {
    let inside = |x: f64| x >= start - 1e-9 && x <= start + length + 1e-9;
    if reversed {
        (0..s.len())
            .rev()
            .filter(|&i| inside(total - s[i]))
            .collect()
    } else {
        (0..s.len()).filter(|&i| inside(s[i])).collect()
    }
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
    let mut paths = Vec::with_capacity(opts.count);
    for (reversed, n) in [(false, n_fwd), (true, n_rev)] {
        for start in window_starts(n, total - opts.length_m) {
            let idx = window_indices(&s, total, start, opts.length_m, reversed);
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
