//! `loci demo`: map build → paths → runs → a comparison table, on the bundled extract.

use crate::map_cmd::BuildArgs;
use crate::paths_cmd::PathsArgs;
use crate::run_cmd::{ObservationSource, PriorKind, RunArgs, fmt_ci};
use crate::setup::GridArgs;
use anyhow::Result;
use clap::Args;
use loci_core::grid::{DEFAULT_CELL_SIZE_M, DEFAULT_PATCH_SIDE_M};
use loci_eval::paths::{DEFAULT_STEP_M, DEFAULT_TURN_TEMPERATURE, MIN_STEP_M};
use loci_filter_histogram::DEFAULT_SIGMA_N_M_PER_SQRT_M;
use std::path::PathBuf;

#[derive(Args)]
pub struct DemoArgs {
    /// OpenStreetMap PBF file.
    #[arg(long, default_value = "data/helsinki.osm.pbf")]
    pub pbf: PathBuf,
    /// Output directory.
    #[arg(short, long, default_value = "out/demo")]
    pub output: PathBuf,
    /// Number of random-walk paths.
    #[arg(long, default_value_t = 40)]
    pub count: usize,
    /// Length of each path, metres.
    #[arg(long, default_value_t = 3000.0)]
    pub length_m: f64,
    /// Seed of walks and odometry noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: DemoArgs) -> Result<()> {
    std::fs::create_dir_all(&args.output)?;
    let stem = args
        .pbf
        .file_stem()
        .and_then(|s| s.to_str())
        .map(|s| s.trim_end_matches(".osm"))
        .unwrap_or("map")
        .to_owned();
    let map_path = args.output.join(format!("{stem}.lmap"));
    let map = crate::map_cmd::build(&BuildArgs {
        pbf: args.pbf.clone(),
        output: map_path.clone(),
        bbox: None,
        margin_fraction: 0.1,
    })?;
    let paths_path = args.output.join("paths.json");
    let set = crate::paths_cmd::make(&PathsArgs {
        map: map_path.clone(),
        output: paths_path.clone(),
        trajectory: None,
        count: Some(args.count),
        length_m: args.length_m,
        step_m: DEFAULT_STEP_M,
        min_spacing_m: MIN_STEP_M,
        turn_temperature: DEFAULT_TURN_TEMPERATURE,
        sigma_n_m_per_sqrt_m: DEFAULT_SIGMA_N_M_PER_SQRT_M,
        seed: args.seed,
    })?;
    let grid = GridArgs {
        patch_side_m: DEFAULT_PATCH_SIDE_M,
        patch_stride_m: None,
        patch_centres: None,
        cell_size_m: DEFAULT_CELL_SIZE_M,
    };
    let mut rows = Vec::new();
    for (name, obs) in [
        ("odometry-only", ObservationSource::None),
        ("oracle-50m", ObservationSource::Oracle),
    ] {
        eprintln!("== {name}");
        let s = crate::run_cmd::execute(
            &RunArgs {
                map: map_path.clone(),
                paths: paths_path.clone(),
                output: args.output.join(name),
                observations: obs,
                oracle_sigma_m: 50.0,
                prior: PriorKind::Uniform,
                prior_sigma_m: 50.0,
                sigma_n_m_per_sqrt_m: DEFAULT_SIGMA_N_M_PER_SQRT_M,
                curve_step_m: 10.0,
                grid: grid.clone(),
            },
            &map,
            &set,
        )?;
        rows.push((name, s));
    }
    println!(
        "\n{} paths of {:.0} m on {} (uniform prior over {:.2} km²)",
        set.paths.len(),
        args.length_m,
        map.source(),
        map.counts().area_km2
    );
    println!(
        "{:<16} {:>18} {:>18} {:>18} {:>18}",
        "method", "final error (m)", "EDC25 (m)", "EDC50 (m)", "EDC100 (m)"
    );
    for (name, s) in &rows {
        println!(
            "{:<16} {:>18} {:>18} {:>18} {:>18}",
            name,
            fmt_ci(&s.final_error_m),
            fmt_ci(&s.edc_25_m),
            fmt_ci(&s.edc_50_m),
            fmt_ci(&s.edc_100_m)
        );
    }
    println!(
        "(oracle-50m is a simulated 50 m position fix: an upper bound for any observation model, not a method)"
    );
    println!("outputs in {}", args.output.display());
    Ok(())
}
