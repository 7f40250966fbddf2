//! The evaluation loop: for every path, per step — observation update, record metrics,
//! then motion (docs/method.md, "Evaluation") — in parallel over paths.

use crate::error::EvalError;
use crate::localizer::{LocalizeError, Localizer, ObserveExtras};
use crate::metrics::{PathMetrics, RADII_M, StepRecord};
use crate::observers::Scratch;
use crate::paths::{EvalPath, PathSet};
use crate::timing::StepTiming;
use loci_core::{Annotation, Filter, FilterError, Panorama};

pub use crate::fusion::{ExpertSummary, FusionRule, StepContext};
pub use crate::observers::{Observers, PanoramaImages, TruthAccess};
use rayon::prelude::*;

/// What a filter is told about the path it is made for: its id and, only when the run's
/// filter is configured with a start prior, the true start — an oracle input recorded in
/// `summary.json`'s `evaluation.truth_seen_by`. Never the path's other poses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterStart {
    /// The path's id (a seeded filter derives its per-path stream from it).
    pub path_id: usize,
    /// The path's true first pose, metres in the map frame, when the filter may have it.
    pub start_m: Option<loci_core::PointM>,
}

/// Builds the filter for one path from what it may know of it ([`FilterStart`]). The
/// registry hands one out shared, as `loci_registry::SharedFilterFactory`.
pub type FilterFactory<'a> =
    dyn Fn(&FilterStart) -> Result<Box<dyn Filter>, FilterError> + Send + Sync + 'a;

/// Where a record is taken: the step, the distance travelled to it, the true pose and its
/// recorded time.
struct Pose {
    step: usize,
    distance_m: f64,
    truth_m: loci_core::PointM,
    time_s: Option<f64>,
}

/// The metrics of the filter's belief at `at` (its estimate, the mass within each radius of
/// the truth), and the estimate.
fn record(
    filter: &dyn Filter,
    at: &Pose,
    observed: bool,
) -> Result<(StepRecord, loci_core::Estimate), FilterError> {
    let truth = at.truth_m;
    let est = filter.estimate()?;
    let mut mass_within = [0.0; RADII_M.len()];
    for (m, r) in mass_within.iter_mut().zip(RADII_M) {
        *m = filter.mass_within(truth, r)?;
    }
    let rec = StepRecord {
        step: at.step,
        distance_m: at.distance_m,
        mass_within,
        error_mean_m: (est.mean_m - truth).norm(),
        error_mode_m: (est.mode_m - truth).norm(),
        observed,
        mean_m: [est.mean_m.x, est.mean_m.y],
        mode_m: [est.mode_m.x, est.mode_m.y],
        truth_m: [truth.x, truth.y],
        time_s: at.time_s,
    };
    Ok((rec, est))
}

/// The panorama of pose `k` of `path`: its id and picture, no truth.
fn panorama_of(obs: Option<&Observers>, path: &EvalPath, k: usize) -> Panorama {
    let id = path.panorama_id(k);
    Panorama {
        image_path: obs
            .and_then(|o| o.images.as_ref())
            .and_then(|m| m.get(&id).cloned()),
        id,
        true_position_m: None,
    }
}

/// The prior's record, before any observation, around the path's first pose (`None` for a
/// path without poses).
fn prior_record(filter: &dyn Filter, path: &EvalPath) -> Result<Option<StepRecord>, FilterError> {
    if path.positions_m.is_empty() {
        return Ok(None);
    }
    let at = Pose {
        step: 0,
        distance_m: 0.0,
        truth_m: path.position(0),
        time_s: path.times_s.first().copied(),
    };
    Ok(Some(record(filter, &at, false)?.0))
}

/// Runs one path.
fn run_path(
    path: &EvalPath,
    make_filter: &FilterFactory<'_>,
    observers: Option<&Observers>,
    logger: Option<&dyn StepLogger>,
    scratch: &mut Scratch,
    progress: &(dyn Fn() + Sync),
) -> Result<PathMetrics, EvalError> {
    let n = path.positions_m.len();
    let wants_belief = logger.is_some_and(|l| l.wants_belief(path.id));
    let mut belief = Vec::new();
    let fail = |step: usize| {
        move |source| EvalError::Filter {
            path_id: path.id,
            step,
            source,
        }
    };
    // The start goes to the factory, which hands it on only to a filter with a start prior
    // (the caller's gate, `FilterStart`).
    let filter = make_filter(&FilterStart {
        path_id: path.id,
        start_m: (n > 0).then(|| path.position(0)),
    })
    .map_err(fail(0))?;
    let mut loc = Localizer::with_scratch(filter, observers, std::mem::take(scratch), path.id);
    let result = run_steps(path, &mut loc, logger, wants_belief, &mut belief, progress);
    *scratch = loc.into_scratch();
    result
}

/// The steps of `path` through `loc` (what [`run_path`] does once the filter is made).
fn run_steps(
    path: &EvalPath,
    loc: &mut Localizer<&Observers>,
    logger: Option<&dyn StepLogger>,
    wants_belief: bool,
    belief: &mut Vec<f32>,
    progress: &(dyn Fn() + Sync),
) -> Result<PathMetrics, EvalError> {
    let n = path.positions_m.len();
    let fail = |step: usize| {
        move |source| EvalError::Filter {
            path_id: path.id,
            step,
            source,
        }
    };
    let mut records = Vec::with_capacity(n);
    // The prior, before any observation, around the first pose (steps.csv step −1).
    let prior = prior_record(loc.filter(), path).map_err(fail(0))?;
    let mut distance_m = 0.0;
    let mut timings = Vec::with_capacity(n);
    for k in 0..n {
        let started = std::time::Instant::now();
        let mut timing = StepTiming::default();
        let truth = path.position(k);
        let mut observed = false;
        let mut annotations = Vec::new();
        let mut matches = Vec::new();
        if loc.observers().is_some() {
            let pano = panorama_of(loc.observers(), path, k);
            let done = loc
                .observe(
                    &pano,
                    None,
                    ObserveExtras {
                        truth_m: Some(truth),
                        step: Some(k),
                        matches: logger.is_some().then_some(&mut matches),
                        timing: Some(&mut timing),
                    },
                )
                .map_err(|e| match e {
                    LocalizeError::Component(source) => EvalError::Component {
                        path_id: path.id,
                        step: k,
                        source,
                    },
                    LocalizeError::Filter(source) => EvalError::Filter {
                        path_id: path.id,
                        step: k,
                        source,
                    },
                })?;
            observed = done.informative;
            annotations = done.annotations;
        }
        let t = std::time::Instant::now();
        let at = Pose {
            step: k,
            distance_m,
            truth_m: truth,
            time_s: path.times_s.get(k).copied(),
        };
        let (rec, est) = record(loc.filter(), &at, observed).map_err(fail(k))?;
        records.push(rec);
        timing.metrics_s = t.elapsed().as_secs_f64();
        if let Some(l) = logger {
            let t = std::time::Instant::now();
            let has_belief = wants_belief && loc.filter().log_belief(belief);
            l.step(&StepView {
                path_id: path.id,
                record: &records[k],
                truth_m: truth,
                estimate: est,
                annotations: &annotations,
                matches: &matches,
                log_belief: has_belief.then_some(&belief[..]),
            });
            timing.logging_s = t.elapsed().as_secs_f64();
        }
        if k + 1 < n {
            let t = std::time::Instant::now();
            loc.predict(path.odometry(k)).map_err(fail(k))?;
            timing.filter_predict_s = t.elapsed().as_secs_f64();
            distance_m += path.step_length_m(k);
        }
        timing.step_s = started.elapsed().as_secs_f64();
        timings.push(timing);
        progress();
    }
    let lengths: Vec<f64> = (0..n.saturating_sub(1))
        .map(|k| path.step_length_m(k))
        .collect();
    let mut metrics = PathMetrics::from_records(path.id, records, &lengths);
    metrics.timings = timings;
    Ok(match prior {
        Some(p) => metrics.with_prior(p),
        None => metrics,
    })
}

/// Runs one path on this thread (what [`run_paths`] does for each), with `cells` filter
/// cells; `progress` is called once per step. `loci bench step` times steps with it.
pub fn run_single_path(
    path: &EvalPath,
    cells: usize,
    make_filter: &FilterFactory<'_>,
    observers: Option<&Observers>,
    progress: &(dyn Fn() + Sync),
) -> Result<PathMetrics, EvalError> {
    let mut scratch = Scratch::for_run(cells, observers);
    run_path(path, make_filter, observers, None, &mut scratch, progress)
}

/// Runs every path of `set` in parallel and returns the metrics in path order.
/// `progress` is called once per finished step (pose) of any path, from the worker threads
/// — a bar over the set's poses moves smoothly and its ETA holds. The first failing path
/// aborts the run.
pub fn run_paths(
    set: &PathSet,
    cells: usize,
    make_filter: &FilterFactory<'_>,
    observers: Option<&Observers>,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<PathMetrics>, EvalError> {
    run_paths_logged(set, cells, make_filter, observers, None, progress)
}

/// What a [`StepLogger`] sees of one step (after the observation update, before the motion
/// update — the state the step's metrics describe).
pub struct StepView<'a> {
    /// Path id.
    pub path_id: usize,
    /// The step's metrics.
    pub record: &'a StepRecord,
    /// True position, metres.
    pub truth_m: loci_core::PointM,
    /// The filter's estimate.
    pub estimate: loci_core::Estimate,
    /// The panorama's annotations.
    pub annotations: &'a [Annotation],
    /// The map bundles they matched, best first (what [`loci_core::Expert::observe`] reported).
    pub matches: &'a [loci_core::BundleMatch],
    /// Per-cell log-probabilities (row-major), when the logger asked for them and the
    /// filter can give them.
    pub log_belief: Option<&'a [f32]>,
}

/// Receives every step of a run (e.g. to stream it to Rerun). Called from worker threads.
pub trait StepLogger: Send + Sync {
    /// Whether the belief of `path_id` should be copied out at every step (costly on large
    /// grids).
    fn wants_belief(&self, path_id: usize) -> bool;
    /// One step.
    fn step(&self, view: &StepView<'_>);
}

/// [`run_paths`] with a [`StepLogger`].
pub fn run_paths_logged(
    set: &PathSet,
    cells: usize,
    make_filter: &FilterFactory<'_>,
    observers: Option<&Observers>,
    logger: Option<&dyn StepLogger>,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<PathMetrics>, EvalError> {
    set.paths
        .par_iter()
        .map_init(
            || Scratch::for_run(cells, observers),
            |scratch, path| run_path(path, make_filter, observers, logger, scratch, progress),
        )
        .collect()
}
