//! `loci bench step`: the whole per-panorama step at county scale, stage by stage — the
//! simulated extractor, the experts of the demo's `loci` method (the simulated image expert
//! and the MSM expert with the learned matcher over every bundle), fusion, patch → cell
//! maximum, filter update, metrics and predict — on a composite of real maps (`loci map
//! compose`) or any map, along random walks. Each step is `loci run`'s own run loop
//! (`loci_eval::runner::run_single_path`, one path at a time, the stage times it records for
//! `timings.csv`); setup is reported separately.

use super::median;
use crate::{Result, bail};
use clap::Args;
use loci_config::{ComponentConfig, ExperimentConfig, ExpertConfig};
use loci_eval::paths::{DEFAULT_STEP_M, DEFAULT_TURN_TEMPERATURE, WalkOptions, random_walks};
use loci_eval::runner::run_single_path;
use loci_registry::error::Context;
use loci_registry::setup::{cells_of, patches_of};
use loci_registry::{BuildContext, Registry, Shared};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// `loci bench step`: the map (a composite or `--map`), the observation side and the panoramas timed.
#[derive(Args)]
pub struct StepBenchArgs {
    /// The map: an `.lmap` or `.osm.pbf` [default: a composite of the bundled Liechtenstein
    /// and Helsinki extracts at the targets below, built in memory].
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// The composite's targets (without `--map`).
    #[command(flatten)]
    pub targets: crate::ComposeTargets,
    /// Timed panoramas (after 3 warm-up steps), along random walks of 100 steps each.
    #[arg(long, default_value_t = 200)]
    pub panoramas: usize,
    /// Seed of the walks and the simulated observations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Leave out the image expert (the landmark pipeline alone).
    #[arg(long)]
    pub no_image_expert: bool,
    /// Also write the walks (a `paths.json`, for `loci run` on the same panoramas).
    #[arg(long)]
    pub write_paths: Option<PathBuf>,
    /// Also write every timed step's stage times (ms) as CSV: `step`, the stages, `remainder`
    /// and `total`, for the tail behind `p95_ms`.
    #[arg(long)]
    pub timings: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct StepBench {
    ms_per_step: f64,
    p95_ms: f64,
    /// Median per stage, ms; `remainder` is what no stage holds (the step minus its stages:
    /// the run loop's bookkeeping, the panorama and record making).
    stages: BTreeMap<String, f64>,
    /// 95th percentile per stage, ms (the same stages).
    stages_p95: BTreeMap<String, f64>,
    cells: usize,
    patches: usize,
    landmarks: usize,
    bundles: usize,
    area_km2: f64,
    panoramas: usize,
    threads: usize,
    peak_rss_mb: Option<f64>,
    setup_s: f64,
    setup: BTreeMap<String, f64>,
    /// Resident memory the map added (geometry, bundles, R-tree), per landmark.
    bytes_per_landmark: f64,
    /// Resident memory building the experts added (patch grid, MSM index, the matcher's map
    /// side, the simulated image field), less the cell structures, per patch.
    bytes_per_patch: f64,
    /// The cell → patch lists and one run's filter arrays (f32 log-weights and scratch), per
    /// cell.
    bytes_per_cell: f64,
    /// Final error of each walk (the mean estimate), metres: what `loci run` gives on the
    /// same paths.
    final_error_m: Vec<f64>,
}

/// Steps per walk.
const STEPS_PER_WALK: usize = 100;
/// Warm-up steps, not timed.
const WARMUP: usize = 3;

pub fn run(a: &StepBenchArgs) -> Result<()> {
    if a.panoramas == 0 {
        bail!("--panoramas must be >= 1");
    }
    let mut setup = BTreeMap::new();
    let t_all = Instant::now();
    let rss_start = loci_registry::footprint::current_rss_mb().unwrap_or(0.0);
    let t = Instant::now();
    let map = Arc::new(bench_map(a)?);
    setup.insert("map_s".to_owned(), t.elapsed().as_secs_f64());
    let rss_map = loci_registry::footprint::current_rss_mb();

    let registry = Registry::new(&[])?;
    let config = bench_config(a, &registry)?;
    let t = Instant::now();
    let grid = cells_of(&config.grid, &map)?;
    let patches = patches_of(&config.grid, &map)?;
    setup.insert("grids_s".to_owned(), t.elapsed().as_secs_f64());
    let shared = Shared::default();
    let ctx = BuildContext::new(&registry, &map, None, &patches, &grid, &shared);
    let t = Instant::now();
    let make_filter = registry
        .build_filter(&config.filter, &ctx)
        .context("filter")?;
    let observers = loci_run::build_observers(&config, &registry, &ctx)?
        .ok_or_else(|| crate::invalid("no experts".to_owned()))?;
    setup.insert(
        "experts_and_cell_patch_map_s".to_owned(),
        t.elapsed().as_secs_f64(),
    );
    let rss_setup = loci_registry::footprint::current_rss_mb();

    let t = Instant::now();
    let set = bench_walks(a, &map, &grid)?;
    setup.insert("walks_s".to_owned(), t.elapsed().as_secs_f64());
    if let Some(p) = &a.write_paths {
        set.save(p)?;
    }
    let setup_s = t_all.elapsed().as_secs_f64();

    let mut timed = time_steps(a, &set, grid.len(), &make_filter, &observers)?;
    if let Some(p) = &a.timings {
        write_timings(p, &timed)?;
    }
    let p95 = percentile95(&timed.totals_ms);
    let counts = map.counts();
    let rss = loci_registry::footprint::peak_rss_mb();
    let map_bytes = (rss_map.unwrap_or(0.0) - rss_start).max(0.0) * 1e6;
    let setup_bytes = (rss_setup.unwrap_or(0.0) - rss_map.unwrap_or(0.0)).max(0.0) * 1e6;
    let cell_bytes = observers.cells.bytes() as f64 + 8.0 * grid.len() as f64;
    let r = StepBench {
        ms_per_step: median(&mut timed.totals_ms),
        p95_ms: p95,
        stages_p95: timed
            .stage_ms
            .iter()
            .map(|(k, v)| (k.clone(), percentile95(v)))
            .collect(),
        stages: timed
            .stage_ms
            .into_iter()
            .map(|(k, mut v)| (k, median(&mut v)))
            .collect(),
        cells: grid.len(),
        patches: patches.len(),
        landmarks: counts.landmarks,
        bundles: counts.unique_tag_bundles,
        area_km2: counts.area_km2,
        panoramas: timed.steps,
        threads: rayon::current_num_threads(),
        peak_rss_mb: rss,
        setup_s,
        setup,
        bytes_per_landmark: map_bytes / counts.landmarks.max(1) as f64,
        bytes_per_patch: (setup_bytes - cell_bytes).max(0.0) / patches.len().max(1) as f64,
        bytes_per_cell: cell_bytes / grid.len().max(1) as f64,
        final_error_m: timed.final_error_m,
    };
    report(&r, a.json)
}

/// The map of `--map`, or the default composite of the bundled extracts.
fn bench_map(a: &StepBenchArgs) -> Result<loci_core::LandmarkMap> {
    Ok(match &a.map {
        Some(p) => {
            loci_registry::setup::read_source(p).with_context(|| format!("map {}", p.display()))?
        }
        None => {
            let sources = [
                loci_registry::models::repo_file("data/liechtenstein.osm.pbf"),
                loci_registry::models::repo_file("data/helsinki.osm.pbf"),
            ];
            loci_registry::setup::compose_map(&sources, &a.targets.options())?.0
        }
    })
}

/// The benchmarked configuration: the simulated image expert (unless `--no-image-expert`)
/// and the MSM expert on the simulated extractor, resolved.
fn bench_config(a: &StepBenchArgs, registry: &Registry) -> Result<ExperimentConfig> {
    let mut config = ExperimentConfig::new(PathBuf::new(), PathBuf::new(), PathBuf::new());
    if !a.no_image_expert {
        config.experts.push(ExpertConfig::new(
            ComponentConfig::new(loci_registry::builtins::names::WAG_SIM).with("seed", a.seed),
        ));
    }
    config.experts.push(ExpertConfig::new(ComponentConfig::new(
        loci_registry::builtins::names::MSM,
    )));
    config.extractor =
        Some(ComponentConfig::new(loci_config::DEFAULT_EXTRACTOR).with("seed", a.seed));
    registry.resolve_config(&mut config)?;
    Ok(config)
}

/// Random walks on the map's roads, enough for `--panoramas` timed steps.
fn bench_walks(
    a: &StepBenchArgs,
    map: &loci_core::LandmarkMap,
    grid: &loci_core::CellGrid,
) -> Result<loci_eval::PathSet> {
    let graph = loci_eval::RoadGraph::from_map(map, &grid.bounds());
    let walks = a.panoramas.div_ceil(STEPS_PER_WALK).max(1);
    random_walks(
        &graph,
        map.frame(),
        &WalkOptions {
            count: walks,
            length_m: DEFAULT_STEP_M * (STEPS_PER_WALK + WARMUP) as f64,
            step_m: DEFAULT_STEP_M,
            turn_temperature: DEFAULT_TURN_TEMPERATURE,
            sigma_n_m_per_sqrt_m: loci_filter_histogram::DEFAULT_SIGMA_N_M_PER_SQRT_M,
            seed: a.seed,
        },
    )
    .map_err(|e| match e {
        loci_eval::EvalError::NoRoads => crate::invalid(format!(
            "{}: the map has no road graph edges to walk on (bench step needs highway ways)",
            map.source()
        )),
        e => e.into(),
    })
}

/// The timed steps: per step its total and stage times (ms), per path its final error.
struct TimedSteps {
    totals_ms: Vec<f64>,
    stage_ms: BTreeMap<String, Vec<f64>>,
    final_error_m: Vec<f64>,
    steps: usize,
}

/// The steps: loci_eval's run loop itself, one path at a time, with its stage times (the
/// first [`WARMUP`] steps of each path untimed).
fn time_steps(
    a: &StepBenchArgs,
    set: &loci_eval::PathSet,
    cells: usize,
    make_filter: &loci_registry::SharedFilterFactory,
    observers: &loci_eval::runner::Observers,
) -> Result<TimedSteps> {
    let names = observers.expert_keys();
    let mut out = TimedSteps {
        totals_ms: Vec::new(),
        stage_ms: BTreeMap::new(),
        final_error_m: Vec::new(),
        steps: 0,
    };
    let bar = loci_run::progress::bar(a.panoramas as u64, "steps");
    for path in &set.paths {
        let m = run_single_path(path, cells, &|p| make_filter(p), Some(observers), &|| {})?;
        out.final_error_m.push(m.final_error_m);
        for t in m.timings.iter().skip(WARMUP) {
            if out.steps == a.panoramas {
                break;
            }
            out.steps += 1;
            bar.inc(1);
            out.totals_ms.push(t.step_s * 1e3);
            // The run loop's stage table (loci_eval::STAGES); the whole step is `ms_per_step`.
            let mut staged_ms = 0.0;
            for (name, s) in t.named_seconds(&names) {
                if name != "step" {
                    staged_ms += s * 1e3;
                    out.stage_ms.entry(name).or_default().push(s * 1e3);
                }
            }
            out.stage_ms
                .entry("remainder".to_owned())
                .or_default()
                .push(t.step_s * 1e3 - staged_ms);
        }
    }
    bar.finish_and_clear();
    Ok(out)
}

/// The 95th percentile (nearest rank) of `v`; NaN when empty.
fn percentile95(v: &[f64]) -> f64 {
    let mut sorted = v.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted
        .get(((sorted.len() as f64 * 0.95).ceil() as usize).saturating_sub(1))
        .copied()
        .unwrap_or(f64::NAN)
}

/// `--timings`: one row per timed step, its stages in the table's order (ms).
fn write_timings(path: &std::path::Path, t: &TimedSteps) -> Result<()> {
    let names: Vec<&String> = t.stage_ms.keys().collect();
    let mut csv = String::from("step");
    for n in &names {
        csv.push(',');
        csv.push_str(n);
    }
    csv.push_str(",total\n");
    for (i, total) in t.totals_ms.iter().enumerate() {
        csv.push_str(&i.to_string());
        for n in &names {
            let v = t.stage_ms.get(*n).and_then(|v| v.get(i)).copied();
            csv.push_str(&format!(",{:.4}", v.unwrap_or(0.0)));
        }
        csv.push_str(&format!(",{total:.4}\n"));
    }
    loci_core::io::write_atomically(path, |w| w.write_all(csv.as_bytes()))
        .with_context(|| format!("--timings {}", path.display()))?;
    Ok(())
}

/// Prints `r`: one JSON object, or a line and the stage table.
fn report(r: &StepBench, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(r)?);
    } else {
        println!(
            "step: {:.1} ms median, {:.1} ms p95 over {} panoramas ({} cells, {} patches, {} landmarks, {} bundles, {:.0} km²; setup {:.1} s; peak RSS {:.0} MB)",
            r.ms_per_step,
            r.p95_ms,
            r.panoramas,
            r.cells,
            r.patches,
            r.landmarks,
            r.bundles,
            r.area_km2,
            r.setup_s,
            r.peak_rss_mb.unwrap_or(f64::NAN)
        );
        for (k, v) in &r.stages {
            println!("  {k:<40} {v:8.2} ms");
        }
    }
    Ok(())
}
