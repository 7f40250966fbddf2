//! Everything a run builds before its first path: the grids, the filter, the observation
//! side (experts, extractor, weights, the fusion rule, the pictures) — the composition of a
//! resolved configuration into built components, in one place.

use crate::RunError;
use crate::error::{Context, invalid};
use crate::evaluation::{Evaluation, check_simulators_on_recorded, truth_access};
use loci_config::ExperimentConfig;
use loci_core::LandmarkMap;
use loci_eval::{Observers, PathSet};
use loci_registry::setup::{cells_of, patches_of};
use loci_registry::{BuildContext, Registry, Shared};
use std::path::Path;
use std::sync::Arc;

/// Builds the observation side of a resolved configuration: its experts, the extractor when
/// one of them reads annotations, their weights and the fusion rule.
pub fn build_observers(
    config: &ExperimentConfig,
    registry: &Registry,
    ctx: &BuildContext<'_>,
) -> Result<Option<Observers>, RunError> {
    // Every component is configured before the experiment starts; the first that fails
    // stops it with its name.
    let mut experts = Vec::with_capacity(config.experts.len());
    for (i, e) in config.experts.iter().enumerate() {
        let x = registry
            .build_expert(&e.component(), ctx)
            .with_context(|| format!("experts[{}]", i + 1))?;
        if x.patches() != ctx.patches.len() {
            return Err(invalid(format!(
                "expert `{}` scores {} patches but the experiment has {}",
                x.describe(),
                x.patches(),
                ctx.patches.len()
            )));
        }
        experts.push(x);
    }
    if experts.is_empty() {
        return Ok(None);
    }
    let extractor = match (&config.extractor, registry.needs_annotations(config)) {
        (Some(x), true) => Some(registry.build_extractor(x, ctx).context("extractor")?),
        _ => None,
    };
    let weights: Vec<f32> = config.experts.iter().map(|e| e.weight).collect();
    let rule = match &config.fusion.rule {
        Some(r) => Some(crate::fusion::fusion_rule(r, &weights)?),
        None => None,
    };
    let images = match &config.panoramas {
        Some(p) => Some(Arc::new(panorama_images(p)?)),
        None => None,
    };
    Ok(Some(Observers {
        extractor,
        experts,
        cells: Arc::new(loci_core::CellPatchMap::build(ctx.grid, ctx.patches)),
        patches: ctx.patches.len(),
        weights,
        rule,
        truth: truth_access(config, registry)?,
        images,
    }))
}

/// The pictures of `--panorama-dir` (a VIGOR folder or a CSV `path,lat,lon[,id]`) by id.
fn panorama_images(spec: &Path) -> Result<loci_eval::runner::PanoramaImages, RunError> {
    let list = loci_extractor_vlm::batch::list_panoramas(spec)
        .with_context(|| format!("panoramas (--panorama-dir) {}", spec.display()))?;
    let n = list.len();
    let images: loci_eval::runner::PanoramaImages =
        list.into_iter().map(|p| (p.id, p.path)).collect();
    if images.len() < n {
        return Err(invalid(format!(
            "panoramas (--panorama-dir) {}: {} pictures but only {} distinct ids; each id must name one picture",
            spec.display(),
            n,
            images.len()
        )));
    }
    Ok(images)
}

/// What a run builds before its first path.
pub struct Prepared {
    /// The filter's cell grid.
    pub grid: loci_core::CellGrid,
    /// The patch grid every expert scores.
    pub patches: loci_core::PatchGrid,
    /// One filter per path (the start pose only for a filter with a start prior).
    pub make_filter: loci_registry::SharedFilterFactory,
    /// The observation side; `None` for an odometry-only run.
    pub observers: Option<Observers>,
    /// `summary.json`'s `evaluation` block.
    pub evaluation: Evaluation,
}

/// Everything a run does before its first path, shared by [`crate::execute()`] and `loci run --dry-run`: the
/// grids, the path set checked against them, the curve spacing bounded, the filter and
/// every observation component built (the first that fails stops it, named).
pub fn prepare(
    config: &ExperimentConfig,
    registry: &Registry,
    map: &Arc<LandmarkMap>,
    set: &PathSet,
    shared: &Shared,
) -> Result<Prepared, RunError> {
    let grid = cells_of(&config.grid, map)?;
    set.check_against(map.frame(), &grid.bounds(), &config.paths)?;
    check_curve_points(config, set)?;
    let mut evaluation = Evaluation::of(config, registry, &set.generator, false)?;
    check_simulators_on_recorded(config, &evaluation, set)?;
    let patches = patches_of(&config.grid, map)?;
    let ctx = BuildContext::new(registry, map, Some(&config.map), &patches, &grid, shared);
    let inner = registry
        .build_filter(&config.filter, &ctx)
        .context("filter")?;
    // The truth gate for filters: the start pose reaches only a filter with a start prior.
    let wants_start = loci_registry::start_pose_wanted(&config.filter);
    let make_filter: loci_registry::SharedFilterFactory = Arc::new(move |s| {
        inner(&loci_eval::FilterStart {
            path_id: s.path_id,
            start_m: s.start_m.filter(|_| wants_start),
        })
    });
    let observers = build_observers(config, registry, &ctx)?;
    if let Some(x) = observers.as_ref().and_then(|o| o.extractor.as_ref())
        && x.replays_simulation()
    {
        evaluation = Evaluation::of(config, registry, &set.generator, true)?;
    }
    Ok(Prepared {
        grid,
        patches,
        make_filter,
        observers,
        evaluation,
    })
}

/// The most points a mass-within curve of `summary.json` may have.
const MAX_CURVE_POINTS: f64 = 1e7;

/// Refuses a curve spacing that would sample the longest path at more than
/// [`MAX_CURVE_POINTS`] points (summarising would allocate them all).
fn check_curve_points(config: &ExperimentConfig, set: &PathSet) -> Result<(), RunError> {
    let longest_m = set
        .paths
        .iter()
        .map(loci_eval::EvalPath::length_m)
        .fold(0.0, f64::max);
    let step = config.outputs.curve_step_m;
    let points = longest_m / step;
    if points > MAX_CURVE_POINTS {
        return Err(invalid(format!(
            "outputs.curve_step_m (--curve-step-m) = {step} m samples the longest path ({longest_m:.0} m) at {} points, more than the {} a curve may have; choose at least {} m",
            loci_core::error::number(points),
            loci_core::error::number(MAX_CURVE_POINTS),
            loci_core::error::number(longest_m / MAX_CURVE_POINTS)
        )));
    }
    Ok(())
}
