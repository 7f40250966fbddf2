//! The evaluation loop: for every path, per step — observation update, record metrics,
//! then motion (docs/method.md, "Evaluation") — in parallel over paths.

use crate::error::EvalError;
use crate::metrics::{PathMetrics, RADII_M, StepRecord};
use crate::paths::{EvalPath, PathSet};
use crate::timing::{StageTimes, StepTiming};
use loci_core::{
    Annotation, CellPatchMap, ComponentError, Evidence, Expert, Extractor, Filter, FilterError,
    Observation, Panorama,
};

pub use crate::fusion::{ExpertSummary, FusionRule, StepContext};
use rayon::prelude::*;
use std::sync::Arc;

/// The observation side of a run: an optional extractor feeding annotations to a product
/// of experts, whose summed patch log-likelihoods are mapped to cells by the maximum rule.
pub struct Observers {
    /// Produces annotations for each panorama; `None` gives experts no annotations.
    pub extractor: Option<Arc<dyn Extractor>>,
    /// The experts; their log-likelihoods are added per patch (product of experts).
    pub experts: Vec<Arc<dyn Expert>>,
    /// Patch → cell mapping for the filter grid.
    pub cells: Arc<CellPatchMap>,
    /// Number of patches every expert must score.
    pub patches: usize,
    /// Per-expert exponents of the product of experts (tempering), in `experts` order;
    /// missing entries are 1. The fused patch log-likelihood is `Σ_e w_e · ll_e`.
    pub weights: Vec<f32>,
    /// A rule that decides the weights per step from per-expert summaries (replaces
    /// `weights` for the steps where it answers).
    pub rule: Option<Arc<dyn FusionRule>>,
    /// Which components are simulators and so receive each panorama's true position (the
    /// truth gate, see [`loci_core::Panorama`]); everything else gets the id and picture.
    pub truth: TruthAccess,
    /// Each pose's picture by panorama id (`--panorama-dir`), handed to every component as
    /// [`Panorama::image_path`]; `None` when the run has no pictures.
    pub images: Option<Arc<PanoramaImages>>,
}

/// Panorama pictures by id (from a VIGOR folder or a `path,lat,lon,id` CSV).
pub type PanoramaImages = std::collections::HashMap<String, std::path::PathBuf>;

/// Which observation components receive the ground truth: the simulators, as their
/// registrations (or a plugin's manifest) declare them.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TruthAccess {
    /// The extractor is a simulator.
    pub extractor: bool,
    /// Each expert, in `experts` order, is a simulator (missing entries: not).
    pub experts: Vec<bool>,
}

impl TruthAccess {
    /// Whether any component sees the truth.
    pub fn any(&self) -> bool {
        self.extractor || self.experts.iter().any(|&x| x)
    }

    fn expert(&self, i: usize) -> bool {
        self.experts.get(i).copied().unwrap_or(false)
    }
}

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

/// Scratch buffers of one worker, sized once.
#[derive(Default)]
struct Scratch {
    patch_sum: Vec<f32>,
    per_expert: Vec<f32>,
    cell_ll: Vec<f32>,
}

impl Scratch {
    /// The buffers of a run over `cells` cells with `observers`.
    fn for_run(cells: usize, observers: Option<&Observers>) -> Scratch {
        Scratch {
            patch_sum: vec![0.0; observers.map_or(0, |o| o.patches)],
            per_expert: Vec::new(),
            cell_ll: vec![0.0; if observers.is_some() { cells } else { 0 }],
        }
    }
}

impl Observers {
    /// A description for logs and summaries, e.g. `"none"` or `"oracle"`.
    pub fn describe(&self) -> String {
        if self.experts.is_empty() {
            return "none".into();
        }
        let names: Vec<String> = self.experts.iter().map(|e| e.describe()).collect();
        match &self.extractor {
            Some(x) => format!("{} ← {}", names.join(" × "), x.name()),
            None => names.join(" × "),
        }
    }

    /// The experts' keys, in order: one per expert instance — its name ([`Expert::name`]),
    /// with `#i` (its 1-based position) when several experts share the name. What fusion
    /// rules, `fusion_weights.csv` and the per-expert times of `timing.json` and `loci bench
    /// step` name experts by ([`crate::fusion::expert_keys`]).
    pub fn expert_keys(&self) -> Vec<String> {
        let names: Vec<&str> = self.experts.iter().map(|e| e.name()).collect();
        crate::fusion::expert_keys(&names)
    }

    /// Fills `scratch.cell_ll` for `panorama` (which carries no truth; a simulator gets a
    /// copy with `truth_m`); returns false when no expert was informative, and the
    /// panorama's annotations. The pipeline: extract → score experts → fuse → to cells,
    /// each stage timed here into `times` when given. With `matches`, every expert also
    /// reports the map bundles its annotations matched ([`Expert::observe`], scored once),
    /// sorted best first.
    #[allow(clippy::too_many_arguments)]
    fn cell_log_likelihood(
        &self,
        panorama: &Panorama,
        truth_m: loci_core::PointM,
        path_id: usize,
        step: usize,
        scratch: &mut Scratch,
        mut matches: Option<&mut Vec<loci_core::BundleMatch>>,
        mut times: Option<&mut StageTimes>,
    ) -> Result<(bool, Vec<Annotation>), ComponentError> {
        let mut clock = Stopwatch::start();
        // The truth gate: only simulators see the copy with the true position.
        let sighted = self.truth.any().then(|| Panorama {
            true_position_m: Some(truth_m),
            ..panorama.clone()
        });
        let for_component = |sees: bool| match (&sighted, sees) {
            (Some(s), true) => s,
            _ => panorama,
        };
        let annotations: Vec<Annotation> = match &self.extractor {
            Some(x) => x.extract(for_component(self.truth.extractor))?,
            None => Vec::new(),
        };
        let extract_s = clock.lap();
        if let Some(t) = times.as_deref_mut() {
            t.extract_s = extract_s;
            t.experts_s.clear();
            t.weights.clear();
        }
        let informative = self.score_experts(
            &annotations,
            &for_component,
            scratch,
            matches.as_deref_mut(),
            &mut clock,
            times.as_deref_mut().map(|t| &mut t.experts_s),
        )?;
        if let Some(m) = matches {
            m.sort_by(|x, y| y.score.total_cmp(&x.score));
        }
        if !informative.iter().any(|&x| x) {
            return Ok((false, annotations));
        }
        let step_info = crate::fusion::StepInfo {
            path_id,
            step,
            annotations: annotations.len(),
        };
        // The names are for the rule's keys; without a rule nothing is made per step.
        let names: Vec<&str> = match self.rule {
            Some(_) => self.experts.iter().map(|e| e.name()).collect(),
            None => Vec::new(),
        };
        let experts = crate::fusion::Experts {
            count: self.experts.len(),
            names: &names,
            weights: &self.weights,
            rule: self.rule.as_deref(),
            patches: self.patches,
        };
        let fused = crate::fusion::fuse(
            &experts,
            &step_info,
            &informative,
            &scratch.per_expert,
            &mut scratch.patch_sum,
        )?;
        let fusion_s = clock.lap();
        if let Some(t) = times.as_deref_mut() {
            t.weights.clone_from(&fused.weights);
            t.fusion_s = fusion_s;
        }
        if !fused.used {
            return Ok((false, annotations));
        }
        self.cells
            .max_to_cells(&scratch.patch_sum, &mut scratch.cell_ll)
            .map_err(|e| ComponentError::new("fusion", e.to_string()))?;
        let cells_s = clock.lap();
        if let Some(t) = times {
            t.cells_s = cells_s;
        }
        Ok((true, annotations))
    }

    /// Every expert's patch log-likelihoods into `scratch.per_expert` (expert `i` at
    /// `i·P..(i+1)·P`), checked (patch count; no NaN or +∞, named by the expert); returns
    /// which experts were informative. Each expert's time is pushed to `expert_s`.
    fn score_experts<'p>(
        &self,
        annotations: &[Annotation],
        for_component: &dyn Fn(bool) -> &'p Panorama,
        scratch: &mut Scratch,
        mut matches: Option<&mut Vec<loci_core::BundleMatch>>,
        clock: &mut Stopwatch,
        mut expert_s: Option<&mut Vec<f64>>,
    ) -> Result<Vec<bool>, ComponentError> {
        let p = self.patches;
        scratch.per_expert.resize(self.experts.len() * p, 0.0);
        let mut informative = vec![false; self.experts.len()];
        for (i, e) in self.experts.iter().enumerate() {
            if e.patches() != p {
                return Err(ComponentError::new(
                    e.name(),
                    format!(
                        "scores {} patches but the run's patch grid has {p}",
                        e.patches()
                    ),
                ));
            }
            let out = &mut scratch.per_expert[i * p..(i + 1) * p];
            let obs = Observation {
                panorama: for_component(self.truth.expert(i)),
                annotations,
            };
            let evidence = match matches.as_deref_mut() {
                Some(m) => e.observe(&obs, out, m)?,
                None => e.log_likelihood(&obs, out)?,
            };
            // A NaN or +∞ would poison the sum of experts; the expert that produced it is
            // named here, where it is still known.
            if let Some(j) = out.iter().position(|v| v.is_nan() || *v == f32::INFINITY) {
                return Err(ComponentError::new(
                    e.name(),
                    format!(
                        "log-likelihood of patch {j} is {}; an expert must give finite values or -inf",
                        out[j]
                    ),
                ));
            }
            informative[i] = evidence == Evidence::Informative;
            let s = clock.lap();
            if let Some(t) = expert_s.as_deref_mut() {
                t.push(s);
            }
        }
        Ok(informative)
    }
}

/// Wall time between laps, seconds.
struct Stopwatch(std::time::Instant);

impl Stopwatch {
    fn start() -> Stopwatch {
        Stopwatch(std::time::Instant::now())
    }

    /// Seconds since the last lap (or the start).
    fn lap(&mut self) -> f64 {
        let now = std::time::Instant::now();
        let s = (now - self.0).as_secs_f64();
        self.0 = now;
        s
    }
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

/// The observation of pose `k` of `path`: its panorama (id and picture, no truth) through
/// the observers into `scratch.cell_ll`; whether it was observed, and its annotations.
fn observe(
    obs: &Observers,
    path: &EvalPath,
    k: usize,
    scratch: &mut Scratch,
    matches: Option<&mut Vec<loci_core::BundleMatch>>,
    stages: &mut StageTimes,
) -> Result<(bool, Vec<Annotation>), EvalError> {
    let id = path.panorama_id(k);
    let pano = Panorama {
        image_path: obs.images.as_ref().and_then(|m| m.get(&id).cloned()),
        id,
        true_position_m: None,
    };
    obs.cell_log_likelihood(
        &pano,
        path.position(k),
        path.id,
        k,
        scratch,
        matches,
        Some(stages),
    )
    .map_err(|source| EvalError::Component {
        path_id: path.id,
        step: k,
        source,
    })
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
    let mut filter = make_filter(&FilterStart {
        path_id: path.id,
        start_m: (n > 0).then(|| path.position(0)),
    })
    .map_err(fail(0))?;
    let mut records = Vec::with_capacity(n);
    // The prior, before any observation, around the first pose (steps.csv step −1).
    let prior = prior_record(filter.as_ref(), path).map_err(fail(0))?;
    let mut distance_m = 0.0;
    let mut timings = Vec::with_capacity(n);
    for k in 0..n {
        let started = std::time::Instant::now();
        let mut timing = StepTiming::default();
        let truth = path.position(k);
        let mut observed = false;
        let mut annotations = Vec::new();
        let mut matches = Vec::new();
        if let Some(obs) = observers {
            (observed, annotations) = observe(
                obs,
                path,
                k,
                scratch,
                logger.is_some().then_some(&mut matches),
                &mut timing.stages,
            )?;
            if observed {
                let t = std::time::Instant::now();
                filter.update(&scratch.cell_ll).map_err(fail(k))?;
                timing.filter_update_s = t.elapsed().as_secs_f64();
            }
        }
        let t = std::time::Instant::now();
        let at = Pose {
            step: k,
            distance_m,
            truth_m: truth,
            time_s: path.times_s.get(k).copied(),
        };
        let (rec, est) = record(filter.as_ref(), &at, observed).map_err(fail(k))?;
        records.push(rec);
        timing.metrics_s = t.elapsed().as_secs_f64();
        if let Some(l) = logger {
            let t = std::time::Instant::now();
            let has_belief = wants_belief && filter.log_belief(&mut belief);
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
            filter.predict(path.odometry(k)).map_err(fail(k))?;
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
