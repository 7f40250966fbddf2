//! `loci run`: the filter over a path set, with an observation source, to metrics files.

use crate::components::{ObservationArgs, build_observers};
use crate::setup::{GridArgs, load_map};
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use loci_core::{Filter, FilterError, LandmarkMap};
use loci_eval::metrics::{
    MeanCi, write_json, write_mass_plot_svg, write_path_csv, write_steps_csv,
};
use loci_eval::runner::run_paths_logged;
use loci_eval::{EvalPath, PathSet, Summary, summarize};
use loci_expert_msm::MsmIndex;
use loci_filter_histogram::{
    DEFAULT_MIN_BLUR_CELLS, DEFAULT_SIGMA_N_M_PER_SQRT_M, HistogramFilter, HistogramOptions, Prior,
};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The initial belief.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PriorKind {
    /// Uniform over the whole grid (the paper's setting).
    Uniform,
    /// Gaussian around each path's true start (tracking studies).
    Start,
}

#[derive(Args, Clone)]
pub struct RunArgs {
    /// Map file.
    #[arg(long)]
    pub map: PathBuf,
    /// Path file made by `loci paths` for this map.
    #[arg(long)]
    pub paths: PathBuf,
    /// Output directory (paths.csv, steps.csv, summary.json, mass_within.svg).
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub observations: ObservationArgs,
    /// Initial belief.
    #[arg(long, value_enum, default_value_t = PriorKind::Uniform)]
    pub prior: PriorKind,
    /// σ of the `start` prior, metres.
    #[arg(long, default_value_t = 50.0)]
    pub prior_sigma_m: f64,
    /// Motion blur σ_n of the filter, m/√m (paper: 0.141).
    #[arg(long, default_value_t = DEFAULT_SIGMA_N_M_PER_SQRT_M)]
    pub sigma_n_m_per_sqrt_m: f64,
    /// Spacing of the mass-within curves in summary.json and the plot, metres.
    #[arg(long, default_value_t = 10.0)]
    pub curve_step_m: f64,
    #[command(flatten)]
    pub grid: GridArgs,
    #[command(flatten)]
    pub rerun: crate::rerun_log::RerunArgs,
}

#[derive(Serialize)]
struct RunConfig<'a> {
    map: &'a Path,
    paths: &'a Path,
    observers: String,
    observations: &'a ObservationArgs,
    prior: PriorKind,
    prior_sigma_m: Option<f64>,
    sigma_n_m_per_sqrt_m: f64,
    min_blur_cells: f64,
    cell_size_m: f64,
    cells: usize,
    patch_side_m: f64,
    patches: usize,
    seconds: f64,
    observed_steps: usize,
    steps: usize,
}

#[derive(Serialize)]
struct SummaryFile<'a> {
    config: RunConfig<'a>,
    #[serde(flatten)]
    summary: &'a Summary,
}

/// What a run produced.
pub struct RunOutput {
    /// Aggregates.
    pub summary: Summary,
    /// Wall time of the filter runs, seconds.
    pub seconds: f64,
}

/// Runs and writes the outputs. `index` reuses a precomputed MSM index for this map and
/// patch grid.
pub fn execute(
    args: &RunArgs,
    map: &Arc<LandmarkMap>,
    set: &PathSet,
    index: Option<Arc<MsmIndex>>,
    rerun: Option<(&crate::rerun_log::Recording, &str)>,
) -> Result<RunOutput> {
    if args.curve_step_m.is_nan() || args.curve_step_m <= 0.0 {
        bail!("--curve-step-m must be > 0");
    }
    let grid = args.grid.cells(map)?;
    set.check_against(map.frame(), &grid.bounds(), &args.paths)?;
    let opts = HistogramOptions {
        sigma_n_m_per_sqrt_m: args.sigma_n_m_per_sqrt_m,
        min_blur_cells: DEFAULT_MIN_BLUR_CELLS,
    };
    let (prior, prior_sigma) = (args.prior, args.prior_sigma_m);
    let make_filter = move |p: &EvalPath| -> Result<Box<dyn Filter>, FilterError> {
        let prior = match prior {
            PriorKind::Uniform => Prior::Uniform,
            PriorKind::Start => Prior::Gaussian {
                centre_m: p.position(0),
                sigma_m: prior_sigma,
            },
        };
        Ok(Box::new(HistogramFilter::new(grid, opts, prior)?))
    };
    let patches = args.grid.patches(map)?;
    let observers = build_observers(
        &args.observations,
        Some(&args.map),
        map,
        &patches,
        &grid,
        index,
    )?;
    let describe = observers.as_ref().map_or("none".into(), |o| o.describe());
    let bar = crate::progress::bar(set.paths.len() as u64, &describe);
    let t0 = std::time::Instant::now();
    let logger = match rerun {
        Some((rec, method)) => Some(rec.logger(method, map, grid, args.rerun.rerun_beliefs)?),
        None => None,
    };
    let results = run_paths_logged(
        set,
        grid.len(),
        &make_filter,
        observers.as_ref(),
        logger
            .as_ref()
            .map(|l| l as &dyn loci_eval::runner::StepLogger),
        &|| bar.inc(1),
    );
    bar.finish_and_clear();
    let results = results?;
    let seconds = t0.elapsed().as_secs_f64();
    let summary = summarize(&results, args.curve_step_m);
    let steps: usize = results.iter().map(|r| r.records.len()).sum();
    let observed_steps: usize = results
        .iter()
        .map(|r| r.records.iter().filter(|s| s.observed).count())
        .sum();

    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("creating output directory {}", args.output.display()))?;
    write_path_csv(&args.output.join("paths.csv"), &results)?;
    write_steps_csv(&args.output.join("steps.csv"), &results)?;
    let file = SummaryFile {
        config: RunConfig {
            map: &args.map,
            paths: &args.paths,
            observers: describe.clone(),
            observations: &args.observations,
            prior: args.prior,
            prior_sigma_m: (args.prior == PriorKind::Start).then_some(args.prior_sigma_m),
            sigma_n_m_per_sqrt_m: args.sigma_n_m_per_sqrt_m,
            min_blur_cells: DEFAULT_MIN_BLUR_CELLS,
            cell_size_m: grid.cell_size_m,
            cells: grid.len(),
            patch_side_m: patches.side_m(),
            patches: patches.len(),
            seconds,
            observed_steps,
            steps,
        },
        summary: &summary,
    };
    write_json(&args.output.join("summary.json"), &file)?;
    write_mass_plot_svg(
        &args.output.join("mass_within.svg"),
        &summary.mass_within,
        &format!("{} — observations: {describe}", map.source()),
    )?;
    eprintln!(
        "{describe}: {} paths in {seconds:.1} s ({observed_steps} of {steps} steps observed) — final error {} m, EDC50 {} m, EDC100 {} m",
        summary.paths,
        fmt_ci(&summary.final_error_m),
        fmt_ci(&summary.edc_50_m),
        fmt_ci(&summary.edc_100_m)
    );
    Ok(RunOutput { summary, seconds })
}

/// `mean ± ci95`.
pub fn fmt_ci(m: &MeanCi) -> String {
    match m.ci95 {
        Some(c) => format!("{:.1} ± {:.1}", m.mean, c),
        None => format!("{:.1}", m.mean),
    }
}

pub fn run(args: RunArgs) -> Result<()> {
    let map = Arc::new(load_map(&args.map)?);
    let set = PathSet::load(&args.paths)?;
    let rec = crate::rerun_log::Recording::open(&args.rerun)?;
    if let Some(r) = &rec {
        r.log_map(&map)?;
    }
    execute(&args, &map, &set, None, rec.as_ref().map(|r| (r, "run")))?;
    if let Some(r) = &rec {
        r.finish();
    }
    eprintln!("wrote {}", args.output.display());
    Ok(())
}
