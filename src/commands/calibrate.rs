//! `loci wag calibrate-sim`: the simulated image expert's calibration, reproducible and out of
//! sample.
//!
//! For each candidate `peak` (the other parameters at their defaults or as given), on a
//! calibration path set that nothing reported uses (by convention: walks and simulator seeds
//! from [`CALIBRATION_SEED_MIN`] up; the demo and the README use seed 0):
//!
//! 1. σ_WAG is the expert's own half-normal maximum-likelihood fit on the calibration poses
//!    (residuals `max_j s_j − s_p` over every patch holding the pose — positives and
//!    semi-positives —, as `loci fit-sigma` and the paper fit σ);
//! 2. the image expert alone runs over the calibration paths with that σ (histogram filter,
//!    uniform prior) and its EDC₁₀₀ is recorded.
//!
//! The candidate whose EDC₁₀₀ is nearest the target is chosen. Writes `OUT/calibration.csv`
//! (`peak,sigma_fit,samples,edc_100_m_mean,edc_100_m_ci95,final_error_m_mean,chosen`), each
//! candidate's run folder (`OUT/peak-<peak>/`), and `OUT/calibration.json` with the chosen
//! parameters and the command's inputs.

use anyhow::{Context, Result, bail};
use clap::Args;
use loci_config::{ComponentConfig, ExperimentConfig, ExpertConfig};
use loci_eval::PathSet;
use loci_expert_wag::simulated::{SimImageExpert, SimImageParams};
use loci_registry::setup::{load_map, patches_of};
use loci_registry::{Registry, Shared};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

/// The smallest seed of the calibration range: calibration paths and simulator seeds are
/// drawn from here up, so that no figure the demo or the README reports (seed 0) is a
/// calibration figure.
pub const CALIBRATION_SEED_MIN: u64 = 1000;

/// `loci wag calibrate-sim`.
#[derive(Args)]
pub struct CalibrateSimArgs {
    /// Map file (`.lmap`).
    #[arg(long)]
    pub map: PathBuf,
    /// Calibration paths for this map (`loci paths … --seed 1000` or higher).
    #[arg(long)]
    pub paths: PathBuf,
    /// Output folder.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Candidate peak heights (cosine units), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.15,0.2,0.25,0.3,0.35,0.4",
        value_parser = crate::flags::finite_f64
    )]
    pub peaks: Vec<f64>,
    /// The EDC₁₀₀ the image expert alone should reach, metres (default: between the
    /// paper's WAG in its 30–60 km² cities, 430–720 m, and at ~630 km², ~1,000–2,100 m).
    #[arg(long, default_value_t = 1000.0)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub target_edc_100_m: f64,
    /// Seed of the simulated expert (at least 1000: the calibration range).
    #[arg(long, default_value_t = CALIBRATION_SEED_MIN)]
    pub sim_seed: u64,
    /// Allow a seed below the calibration range (results then overlap reported figures).
    #[arg(long)]
    pub allow_reported_seeds: bool,
}

/// σ_WAG fitted on every pose of `set` for the simulated expert with `params`: the
/// half-normal ML σ and the residuals' count.
pub fn fit_on_paths(
    params: &SimImageParams,
    patches: &loci_core::PatchGrid,
    set: &PathSet,
) -> Result<(f64, usize)> {
    let expert = SimImageExpert::new(patches, *params)?;
    let mut sims = vec![0.0f32; patches.len()];
    let mut residuals = Vec::new();
    for p in &set.paths {
        for k in 0..p.positions_m.len() {
            let at = p.position(k);
            expert.similarities(&p.panorama_id(k), at, &mut sims);
            residuals.extend(loci_expert_wag::residuals(&sims, &patches.containing(at)));
        }
    }
    let Some(sigma) = loci_expert_wag::fit_sigma(&residuals) else {
        bail!("no residuals: no pose lies inside a patch");
    };
    Ok((sigma, residuals.len()))
}

pub fn run(a: CalibrateSimArgs) -> Result<()> {
    if a.peaks.is_empty() {
        bail!("--peaks: give at least one candidate");
    }
    loci_core::io::refuse_output_over_inputs(
        &a.output,
        &[("--map", &a.map), ("--paths", &a.paths)],
    )?;
    let set = PathSet::load(&a.paths)?;
    if !a.allow_reported_seeds
        && (set.seed < CALIBRATION_SEED_MIN || a.sim_seed < CALIBRATION_SEED_MIN)
    {
        bail!(
            "calibration must not use the seeds reported figures use: the paths' seed is {} and --sim-seed {}; use {CALIBRATION_SEED_MIN} or more for both (or --allow-reported-seeds)",
            set.seed,
            a.sim_seed
        );
    }
    let map = Arc::new(load_map(&a.map)?);
    let registry = Registry::new(&[])?;
    let shared = Shared::default();
    let mut rows = Vec::new();
    let mut patches = None;
    for &peak in &a.peaks {
        rows.push(calibrate_peak(
            &a,
            peak,
            &map,
            &set,
            &registry,
            &shared,
            &mut patches,
        )?);
    }
    let best = rows
        .iter()
        .enumerate()
        .min_by(|(_, x), (_, y)| {
            let d = |r: &(SimImageParams, usize, loci_eval::Summary)| {
                (r.2.edc_100_m.mean - a.target_edc_100_m).abs()
            };
            d(x).total_cmp(&d(y))
        })
        .map_or(0, |(i, _)| i);
    let mut csv = String::from(
        "peak,sigma_fit,samples,edc_100_m_mean,edc_100_m_ci95,final_error_m_mean,chosen\n",
    );
    for (i, (p, samples, s)) in rows.iter().enumerate() {
        writeln!(
            csv,
            "{},{},{samples},{},{},{},{}",
            p.peak,
            p.sigma,
            s.edc_100_m.mean,
            s.edc_100_m.ci95.map(|c| c.to_string()).unwrap_or_default(),
            s.final_error_m.mean,
            u8::from(i == best)
        )?;
    }
    std::fs::create_dir_all(&a.output)
        .with_context(|| format!("creating {}", a.output.display()))?;
    let file = a.output.join("calibration.csv");
    loci_core::io::write_atomically(&file, |w| w.write_all(csv.as_bytes()))
        .with_context(|| format!("writing {}", file.display()))?;
    let chosen = &rows[best];
    let json = serde_json::json!({
        "map": map.source(),
        "paths": a.paths.display().to_string(),
        "paths_seed": set.seed,
        "path_count": set.paths.len(),
        "sim_seed": a.sim_seed,
        "target_edc_100_m": a.target_edc_100_m,
        "chosen": chosen.0,
        "chosen_edc_100_m": chosen.2.edc_100_m,
    });
    loci_eval::metrics::write_json(&a.output.join("calibration.json"), &json)?;
    print!("{csv}");
    eprintln!(
        "chosen: peak {} with σ_WAG {:.4} (EDC100 {} m against the target {} m); wrote {}",
        chosen.0.peak,
        chosen.0.sigma,
        loci_run::fmt_ci(&chosen.2.edc_100_m),
        a.target_edc_100_m,
        file.display()
    );
    Ok(())
}

/// One candidate's row: its parameters (σ fitted), residual count and the run's summary.
type CalibrationRow = (SimImageParams, usize, loci_eval::Summary);

/// Candidate `peak`: σ_WAG fitted on the calibration poses, then the image expert alone run on
/// the calibration paths (the patch grid made once, in `patches`).
fn calibrate_peak(
    a: &CalibrateSimArgs,
    peak: f64,
    map: &Arc<loci_core::LandmarkMap>,
    set: &PathSet,
    registry: &Registry,
    shared: &Shared,
    patches: &mut Option<loci_core::PatchGrid>,
) -> Result<CalibrationRow> {
    let params = SimImageParams {
        peak,
        seed: a.sim_seed,
        ..SimImageParams::default()
    };
    params.validate().map_err(anyhow::Error::msg)?;
    let mut config = ExperimentConfig::new(
        a.map.clone(),
        a.paths.clone(),
        a.output.join(format!("peak-{peak}")),
    );
    config.name = Some(format!("wag-sim peak {peak}"));
    let grid_patches = match &patches {
        Some(p) => p,
        None => patches.insert(patches_of(&config.grid, map)?),
    };
    let (sigma, samples) = fit_on_paths(&params, grid_patches, set)?;
    let params = SimImageParams { sigma, ..params };
    config.experts.push(ExpertConfig::new(ComponentConfig {
        type_name: loci_registry::builtins::names::WAG_SIM.to_owned(),
        options: match serde_json::to_value(params)? {
            serde_json::Value::Object(m) => m,
            _ => bail!("the simulator's parameters are not an object"),
        },
    }));
    registry.resolve_config(&mut config)?;
    eprintln!(
        "peak {peak}: σ_WAG fitted on the calibration poses = {sigma:.4} ({samples} residuals)"
    );
    let out = loci_run::execute(
        &config,
        registry,
        map,
        set,
        shared,
        None,
        loci_run::RunOrigin {
            script: None,
            provenance: crate::provenance::of(&config, None),
        },
    )
    .with_context(|| format!("peak {peak}"))?;
    Ok((params, samples, out.summary))
}
