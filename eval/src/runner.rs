//! The evaluation loop: for every path, per step — observation update, record metrics,
//! then motion (docs/method.md, "Evaluation") — in parallel over paths.

use crate::error::EvalError;
use crate::localizer::{LocalizeError, Localizer, ObserveExtras};
use crate::metrics::{PathMetrics, RADII_M, StepRecord};
use crate::observers::Scratch;
use crate::paths::{EvalPath, PathSet};
use crate::share::StepShare;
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
    filter.masses_within(truth, &RADII_M, &mut mass_within)?;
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

/// One run of a set run together over the same paths ([`run_paths_together`]): its filter
/// factory, observation side and logger, over `cells` filter cells.
pub struct RunSpec<'a> {
    /// Filter cells (the scratch buffers' size).
    pub cells: usize,
    /// One filter per path.
    pub make_filter: &'a FilterFactory<'a>,
    /// The observation side; `None` for odometry only.
    pub observers: Option<&'a Observers>,
    /// Receives every step, when given.
    pub logger: Option<&'a dyn StepLogger>,
}

/// One run's state along one path.
struct PathRun<'o> {
    loc: Localizer<&'o Observers>,
    logger: Option<&'o dyn StepLogger>,
    wants_belief: bool,
    belief: Vec<f32>,
    records: Vec<StepRecord>,
    timings: Vec<StepTiming>,
    prior: Option<StepRecord>,
}

fn filter_error(path_id: usize, step: usize) -> impl Fn(FilterError) -> EvalError {
    move |source| EvalError::Filter {
        path_id,
        step,
        source,
    }
}

/// Starts run `spec` on `path` with `scratch`: the filter from the factory (which hands the
/// start on only to a filter with a start prior, the caller's gate `FilterStart`) and the
/// prior's record.
fn start_run<'o>(
    path: &EvalPath,
    spec: &RunSpec<'o>,
    scratch: &mut Scratch,
) -> Result<PathRun<'o>, EvalError> {
    let n = path.positions_m.len();
    let filter = (spec.make_filter)(&FilterStart {
        path_id: path.id,
        start_m: (n > 0).then(|| path.position(0)),
    })
    .map_err(filter_error(path.id, 0))?;
    // The prior, before any observation, around the first pose (steps.csv step −1).
    let prior = prior_record(filter.as_ref(), path).map_err(filter_error(path.id, 0))?;
    let loc = Localizer::with_scratch(filter, spec.observers, std::mem::take(scratch), path.id);
    Ok(PathRun {
        loc,
        logger: spec.logger,
        wants_belief: spec.logger.is_some_and(|l| l.wants_belief(path.id)),
        belief: Vec::new(),
        records: Vec::with_capacity(n),
        timings: Vec::with_capacity(n),
        prior,
    })
}

/// Step `k` of `path` for one run: observation update (reusing and adding to `share`, when
/// several runs go together),
/// record, log, motion update.
fn run_step(
    path: &EvalPath,
    k: usize,
    distance_m: f64,
    run: &mut PathRun<'_>,
    share: Option<&mut StepShare>,
) -> Result<(), EvalError> {
    let n = path.positions_m.len();
    let started = std::time::Instant::now();
    let mut timing = StepTiming::default();
    let truth = path.position(k);
    let mut observed = false;
    let mut annotations = Vec::new();
    let mut matches = Vec::new();
    let loc = &mut run.loc;
    if loc.observers().is_some() {
        let pano = panorama_of(loc.observers(), path, k);
        let done = loc
            .observe(
                &pano,
                None,
                ObserveExtras {
                    truth_m: Some(truth),
                    step: Some(k),
                    matches: run.logger.is_some().then_some(&mut matches),
                    timing: Some(&mut timing),
                    share,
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
    let (rec, est) = record(loc.filter(), &at, observed).map_err(filter_error(path.id, k))?;
    run.records.push(rec);
    timing.metrics_s = t.elapsed().as_secs_f64();
    if let (Some(l), Some(rec)) = (run.logger, run.records.last()) {
        let t = std::time::Instant::now();
        let has_belief = run.wants_belief && loc.filter().log_belief(&mut run.belief);
        l.step(&StepView {
            path_id: path.id,
            record: rec,
            truth_m: truth,
            estimate: est,
            annotations: &annotations,
            matches: &matches,
            log_belief: has_belief.then_some(&run.belief[..]),
        });
        timing.logging_s = t.elapsed().as_secs_f64();
    }
    if k + 1 < n {
        let t = std::time::Instant::now();
        loc.predict(path.odometry(k))
            .map_err(filter_error(path.id, k))?;
        timing.filter_predict_s = t.elapsed().as_secs_f64();
    }
    timing.step_s = started.elapsed().as_secs_f64();
    run.timings.push(timing);
    Ok(())
}

/// The metrics of one finished run along `path`.
fn finish_run(path: &EvalPath, run: PathRun<'_>) -> (PathMetrics, Scratch) {
    let n = path.positions_m.len();
    let lengths: Vec<f64> = (0..n.saturating_sub(1))
        .map(|k| path.step_length_m(k))
        .collect();
    let mut metrics = PathMetrics::from_records(path.id, run.records, &lengths);
    metrics.timings = run.timings;
    let metrics = match run.prior {
        Some(p) => metrics.with_prior(p),
        None => metrics,
    };
    (metrics, run.loc.into_scratch())
}

/// Runs every run of `specs` along one path in lockstep — at each pose every run's step, in
/// order, sharing what their components have in common ([`crate::share`]) — with one scratch
/// per run (taken and given back).
fn run_path_together(
    path: &EvalPath,
    specs: &[RunSpec<'_>],
    scratches: &mut [Scratch],
    share: &mut StepShare,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<PathMetrics>, EvalError> {
    let mut runs = Vec::with_capacity(specs.len());
    let mut failed = None;
    for (spec, scratch) in specs.iter().zip(scratches.iter_mut()) {
        match start_run(path, spec, scratch) {
            Ok(r) => runs.push(r),
            Err(e) => {
                failed = Some(e);
                break;
            }
        }
    }
    let mut distance_m = 0.0;
    if failed.is_none() {
        'steps: for k in 0..path.positions_m.len() {
            share.clear();
            // A run alone has no one to share with: nothing is copied into the share.
            let together = runs.len() > 1;
            for run in &mut runs {
                if let Err(e) = run_step(path, k, distance_m, run, together.then_some(&mut *share))
                {
                    failed = Some(e);
                    break 'steps;
                }
                progress();
            }
            if k + 1 < path.positions_m.len() {
                distance_m += path.step_length_m(k);
            }
        }
    }
    let mut out = Vec::with_capacity(runs.len());
    for (run, scratch) in runs.into_iter().zip(scratches.iter_mut()) {
        let (metrics, back) = finish_run(path, run);
        *scratch = back;
        out.push(metrics);
    }
    match failed {
        Some(e) => Err(e),
        None => Ok(out),
    }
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
    let spec = RunSpec {
        cells,
        make_filter,
        observers,
        logger: None,
    };
    let mut scratch = [Scratch::for_run(cells, observers)];
    let mut got = run_path_together(
        path,
        std::slice::from_ref(&spec),
        &mut scratch,
        &mut StepShare::default(),
        progress,
    )?;
    got.pop()
        .ok_or_else(|| EvalError::BadOption("no run".into()))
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
    let spec = RunSpec {
        cells,
        make_filter,
        observers,
        logger,
    };
    let mut runs = run_paths_together(set, std::slice::from_ref(&spec), progress)?;
    runs.pop()
        .ok_or_else(|| EvalError::BadOption("no run".into()))
}

/// Runs every run of `specs` on every path of `set`, in lockstep along each path (paths in
/// parallel), sharing per pose what their components have in common (one extraction, one
/// scoring per distinct expert instance: [`crate::share`]); returns each run's metrics in
/// path order, in `specs` order. Every run's metrics are those it gets alone, bit for bit.
/// `progress` is called once per step of each run. The first failing path aborts.
pub fn run_paths_together(
    set: &PathSet,
    specs: &[RunSpec<'_>],
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<Vec<PathMetrics>>, EvalError> {
    let mut runs: Vec<Vec<PathMetrics>> = specs
        .iter()
        .map(|_| Vec::with_capacity(set.paths.len()))
        .collect();
    run_paths_streamed(set, specs, progress, &mut |path| {
        for (run, m) in runs.iter_mut().zip(path) {
            run.push(m);
        }
        Ok(())
    })?;
    Ok(runs)
}

/// A path's metrics, one per run in `specs` order, handed on by [`run_paths_streamed`].
pub type PathSink<'a> = dyn FnMut(Vec<PathMetrics>) -> Result<(), EvalError> + Send + 'a;

/// The paths finished but not yet handed on, and the first failure.
struct InOrder<'s, 'a> {
    next: usize,
    waiting: std::collections::BTreeMap<usize, Vec<PathMetrics>>,
    sink: &'s mut PathSink<'a>,
    failed: Option<(usize, EvalError)>,
}

impl InOrder<'_, '_> {
    /// Path `i`'s result: kept until every path before it was handed on, then handed on
    /// with the paths waiting for it.
    fn arrive(&mut self, i: usize, got: Result<Vec<PathMetrics>, EvalError>) {
        match got {
            Ok(m) => {
                self.waiting.insert(i, m);
            }
            Err(e) => self.fail(i, e),
        }
        while self.failed.is_none() {
            let Some(m) = self.waiting.remove(&self.next) else {
                break;
            };
            if let Err(e) = (self.sink)(m) {
                self.fail(self.next, e);
                break;
            }
            self.next += 1;
        }
    }

    /// Keeps the failure of the lowest path index.
    fn fail(&mut self, i: usize, e: EvalError) {
        if self.failed.as_ref().is_none_or(|(j, _)| i < *j) {
            self.failed = Some((i, e));
        }
        self.waiting.clear();
    }
}

/// [`run_paths_together`] handing each path's metrics (one per run, in `specs` order) to
/// `sink` as soon as it and every path before it are done — in path order, whatever order
/// the workers finish in — instead of holding them all: paths are dealt to the workers in
/// order, so only about one path per worker waits for an earlier one, and a run's memory
/// does not grow with its path count. The first failure (of a path or of `sink`) stops the
/// dealing and the hand-on (nothing reaches `sink` after it); the error of the lowest path
/// index among the paths that ran is returned.
pub fn run_paths_streamed(
    set: &PathSet,
    specs: &[RunSpec<'_>],
    progress: &(dyn Fn() + Sync),
    sink: &mut PathSink<'_>,
) -> Result<(), EvalError> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering::Relaxed};
    let dealt = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let order = std::sync::Mutex::new(InOrder {
        next: 0,
        waiting: Default::default(),
        sink,
        failed: None,
    });
    let workers = rayon::current_num_threads().clamp(1, set.paths.len().max(1));
    (0..workers).into_par_iter().for_each(|_| {
        let mut scratches: Vec<Scratch> = specs
            .iter()
            .map(|s| Scratch::for_run(s.cells, s.observers))
            .collect();
        let mut share = StepShare::default();
        while !stop.load(Relaxed) {
            let i = dealt.fetch_add(1, Relaxed);
            let Some(path) = set.paths.get(i) else {
                break;
            };
            let got = run_path_together(path, specs, &mut scratches, &mut share, progress);
            let mut o = order
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            o.arrive(i, got);
            if o.failed.is_some() {
                stop.store(true, Relaxed);
            }
        }
    });
    let order = order
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    match order.failed {
        Some((_, e)) => Err(e),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path(id: usize) -> Vec<PathMetrics> {
        vec![PathMetrics::from_records(id, Vec::new(), &[])]
    }

    /// Feeds `arrivals` (path index, fails?) to an [`InOrder`] whose sink fails on
    /// `sink_fails`; returns the paths handed on and the failure's path index.
    fn feed(arrivals: &[(usize, bool)], sink_fails: Option<usize>) -> (Vec<usize>, Option<usize>) {
        let mut got = Vec::new();
        let mut sink = |m: Vec<PathMetrics>| {
            let id = m[0].path_id;
            if Some(id) == sink_fails {
                return Err(EvalError::BadOption(format!("sink refused path {id}")));
            }
            got.push(id);
            Ok(())
        };
        let mut o = InOrder {
            next: 0,
            waiting: Default::default(),
            sink: &mut sink,
            failed: None,
        };
        for &(i, fails) in arrivals {
            let r = if fails {
                Err(EvalError::BadOption(format!("path {i} failed")))
            } else {
                Ok(path(i))
            };
            o.arrive(i, r);
        }
        let failed = o.failed.map(|(i, _)| i);
        (got, failed)
    }

    #[test]
    fn paths_are_handed_on_in_path_order_whatever_order_they_finish_in() {
        let arrivals = [(2, false), (0, false), (4, false), (1, false), (3, false)];
        assert_eq!(feed(&arrivals, None), (vec![0, 1, 2, 3, 4], None));
    }

    #[test]
    fn nothing_is_handed_on_after_a_failure_and_the_lowest_failure_is_kept() {
        // Path 2 fails after 0 and 1 were handed on: 3 and 4 never are.
        let arrivals = [(1, false), (0, false), (3, false), (2, true), (4, false)];
        assert_eq!(feed(&arrivals, None), (vec![0, 1], Some(2)));
        // Path 3 fails first; a later, lower failure (1) replaces it; 0 arrived after the
        // first failure and is not handed on.
        let arrivals = [(3, true), (0, false), (2, false), (1, true)];
        assert_eq!(feed(&arrivals, None), (vec![], Some(1)));
        // The sink's own failure stops the hand-on at that path.
        let arrivals = [(1, false), (2, false), (0, false), (3, false)];
        assert_eq!(feed(&arrivals, Some(1)), (vec![0], Some(1)));
    }
}
