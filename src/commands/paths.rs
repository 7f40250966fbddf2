//! `loci paths`: evaluation paths with noisy odometry.

use anyhow::{Result, bail};
use clap::Args;
use loci_eval::paths::{
    DEFAULT_LENGTH_M, DEFAULT_STEP_M, DEFAULT_TURN_TEMPERATURE, MIN_STEP_M, random_walks_reported,
    read_trajectory_csv, trajectory_windows,
};
use loci_eval::{PathSet, RoadGraph, WalkOptions, WindowOptions};
use loci_filter_histogram::DEFAULT_SIGMA_N_M_PER_SQRT_M;
use loci_registry::setup::load_map;
use std::path::PathBuf;

#[derive(Args, Clone)]
pub struct PathsArgs {
    /// Map file the paths are for.
    #[arg(long)]
    pub map: PathBuf,
    /// Output path file (JSON, format `loci-paths` v1).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Cut windows from this trajectory CSV (`lat,lon[,time]` header) instead of walking the
    /// road graph.
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Number of paths [default: 100 random walks; 1000 windows, half forward, half reversed].
    #[arg(long)]
    pub count: Option<usize>,
    /// Length of each path, metres.
    #[arg(long, default_value_t = DEFAULT_LENGTH_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub length_m: f64,
    /// Pose spacing of random walks, metres (at least 5).
    #[arg(long, default_value_t = DEFAULT_STEP_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub step_m: f64,
    /// Trajectory downsampling: minimum spacing of kept points, metres.
    #[arg(long, default_value_t = MIN_STEP_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub min_spacing_m: f64,
    /// Softmax temperature of the random walk's turn model.
    #[arg(long, default_value_t = DEFAULT_TURN_TEMPERATURE)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub turn_temperature: f64,
    /// Odometry noise σ_n, m/√m (paper: 0.141).
    #[arg(long, default_value_t = DEFAULT_SIGMA_N_M_PER_SQRT_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub sigma_n_m_per_sqrt_m: f64,
    /// Seed of walks and odometry noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Makes the path set and writes it.
pub fn make(args: &PathsArgs) -> Result<PathSet> {
    if !(args.sigma_n_m_per_sqrt_m >= 0.0 && args.sigma_n_m_per_sqrt_m.is_finite()) {
        bail!("--sigma-n-m-per-sqrt-m must be >= 0");
    }
    if !(args.turn_temperature > 0.0 && args.turn_temperature.is_finite()) {
        bail!("--turn-temperature must be > 0");
    }
    let map = load_map(&args.map)?;
    let set = match &args.trajectory {
        None => {
            let graph = RoadGraph::from_map(&map, &map.extent_m());
            let (set, report) = random_walks_reported(
                &graph,
                map.frame(),
                &WalkOptions {
                    count: args.count.unwrap_or(100),
                    length_m: args.length_m,
                    step_m: args.step_m,
                    turn_temperature: args.turn_temperature,
                    sigma_n_m_per_sqrt_m: args.sigma_n_m_per_sqrt_m,
                    seed: args.seed,
                },
            )?;
            eprintln!("random walks: {report}");
            set
        }
        Some(csv) => {
            let traj = read_trajectory_csv(csv)?;
            trajectory_windows(
                &traj,
                map.frame(),
                &map.extent_m(),
                csv,
                &WindowOptions {
                    count: args.count.unwrap_or(1000),
                    length_m: args.length_m,
                    min_spacing_m: args.min_spacing_m,
                    sigma_n_m_per_sqrt_m: args.sigma_n_m_per_sqrt_m,
                    seed: args.seed,
                },
            )?
        }
    };
    set.save(&args.output)?;
    let poses: usize = set.paths.iter().map(|p| p.positions_m.len()).sum();
    if let Some((lo, med, hi)) = length_range(&set) {
        eprintln!("path lengths along the poses: min {lo:.0} m, median {med:.0} m, max {hi:.0} m");
    }
    eprintln!(
        "wrote {} paths ({} poses, {}) to {}",
        set.paths.len(),
        poses,
        set.generator,
        args.output.display()
    );
    Ok(set)
}

/// Shortest, median and longest path of `set` along its poses, metres.
pub fn length_range(set: &PathSet) -> Option<(f64, f64, f64)> {
    let mut l: Vec<f64> = set.paths.iter().map(path_length_m).collect();
    l.sort_by(f64::total_cmp);
    Some((*l.first()?, l[l.len() / 2], *l.last()?))
}

/// Length of a path along its poses, metres.
pub fn path_length_m(p: &loci_eval::EvalPath) -> f64 {
    p.positions_m
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum()
}

pub fn run(args: PathsArgs) -> Result<()> {
    let mut inputs = vec![("--map", args.map.as_path())];
    if let Some(t) = &args.trajectory {
        inputs.push(("--trajectory", t.as_path()));
    }
    loci_core::io::refuse_output_over_inputs(&args.output, &inputs)?;
    make(&args).map(|_| ())
}
