//! Random walks over the road graph (never revisiting a vertex), resampled to the step.

use super::*;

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

/// Fresh starts one path may take before it is dropped (each start explores the graph
/// from a new random segment; see `walk_vertices`).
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
/// vertex — `walk_vertices`). Each walk starts on the largest connected component. The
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
