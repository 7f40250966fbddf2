//! `loci export-trajectory RUN_DIR --format tum|kitti -o DIR`: a run's estimated and true
//! trajectories, per path, in the formats evo (and most SLAM tooling) reads.
//!
//! Positions are the map's metric frame (x east, y north, metres), z = 0, identity rotation
//! (the filter estimates position only). The time of a pose is its recorded time, seconds,
//! when every pose of the path has one (`steps.csv`'s `time_s`: forward windows of a
//! trajectory CSV with a `time` column); otherwise the true distance travelled before it,
//! metres. Either is monotonic and the same in the estimate and the truth, so evo associates
//! them one to one. The prior's row (`steps.csv` step −1) is left out.
//!
//! - TUM: `est_<id>.tum`, `gt_<id>.tum`, lines `t x y z qx qy qz qw`.
//! - KITTI: `est_<id>.kitti`, `gt_<id>.kitti`, lines of the 3×4 pose matrix row-major
//!   (`1 0 0 x 0 1 0 y 0 0 1 0`), and `times_<id>.txt` with one time per line.

use anyhow::{Context, Result, bail};
use clap::Args;
use loci_eval::metrics::{StepRecord, read_results};
use std::io::Write;
use std::path::PathBuf;

/// `loci export-trajectory`.
#[derive(Args)]
pub struct ExportTrajectoryArgs {
    /// A run's output folder (holding `paths.csv` and `steps.csv`).
    pub run_dir: PathBuf,
    /// `tum` or `kitti`.
    #[arg(long, value_parser = ["tum", "kitti"])]
    pub format: String,
    /// Output folder (created when missing).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// Which estimate to export: the belief's `mean` or its `mode`.
    #[arg(long, default_value = "mean", value_parser = ["mean", "mode"])]
    pub estimate: String,
}

fn tum_line(w: &mut dyn Write, t: f64, p: [f64; 2]) -> std::io::Result<()> {
    writeln!(w, "{t} {} {} 0 0 0 0 1", p[0], p[1])
}

fn kitti_line(w: &mut dyn Write, p: [f64; 2]) -> std::io::Result<()> {
    writeln!(w, "1 0 0 {} 0 1 0 {} 0 0 1 0", p[0], p[1])
}

/// The largest coordinate exported, metres: 10⁸ m is more than twice the Earth's
/// circumference, so anything larger is a damaged `steps.csv`, not a position.
const MAX_ABS_COORDINATE_M: f64 = 1e8;
/// The largest time exported: 10¹² s (Unix time for the next 30 000 years, or metres of
/// distance travelled far beyond any path).
const MAX_ABS_TIME: f64 = 1e12;

/// Refuses a pose whose numbers are not finite or out of range (a damaged `steps.csv` would
/// otherwise become `NaN` or 309-digit numbers in the export), naming where it is.
fn check_pose(steps_csv: &std::path::Path, path_id: usize, r: &StepRecord) -> Result<()> {
    let values = [
        ("mean x", r.mean_m[0], MAX_ABS_COORDINATE_M),
        ("mean y", r.mean_m[1], MAX_ABS_COORDINATE_M),
        ("mode x", r.mode_m[0], MAX_ABS_COORDINATE_M),
        ("mode y", r.mode_m[1], MAX_ABS_COORDINATE_M),
        ("true x", r.truth_m[0], MAX_ABS_COORDINATE_M),
        ("true y", r.truth_m[1], MAX_ABS_COORDINATE_M),
        ("distance", r.distance_m, MAX_ABS_TIME),
        ("time", r.time_s.unwrap_or(0.0), MAX_ABS_TIME),
    ];
    for (what, v, limit) in values {
        if !v.is_finite() || v.abs() > limit {
            bail!(
                "{}: path {path_id}, step {}: the {what} is {} (expected a finite number of at most {limit:e} in magnitude); the file is damaged",
                steps_csv.display(),
                r.step,
                loci_core::error::number(v)
            );
        }
    }
    Ok(())
}

/// Runs the command.
pub fn run(a: ExportTrajectoryArgs) -> Result<()> {
    loci_core::io::refuse_output_over_inputs(&a.output, &[("RUN_DIR", &a.run_dir)])?;
    let (pc, sc) = (a.run_dir.join("paths.csv"), a.run_dir.join("steps.csv"));
    if !sc.is_file() {
        bail!(
            "{}: no steps.csv here; give the output folder of `loci run`",
            a.run_dir.display()
        );
    }
    let summary = a.run_dir.join("summary.json");
    if !summary.is_file() {
        bail!(
            "{}: no summary.json here, so the run did not finish (or this is not a run's folder); export a finished run",
            a.run_dir.display()
        );
    }
    let results = read_results(&pc, &sc)?;
    for p in &results {
        for r in &p.records {
            check_pose(&sc, p.path_id, r)?;
        }
    }
    std::fs::create_dir_all(&a.output)
        .with_context(|| format!("creating {}", a.output.display()))?;
    let estimate = |r: &StepRecord| {
        if a.estimate == "mode" {
            r.mode_m
        } else {
            r.mean_m
        }
    };
    let write = |name: String, rows: &dyn Fn(&mut dyn Write) -> std::io::Result<()>| {
        let path = a.output.join(name);
        loci_core::io::write_atomically(&path, |w| rows(w))
            .with_context(|| format!("writing {}", path.display()))
    };
    let (mut poses, mut timed) = (0, 0);
    for p in &results {
        let id = p.path_id;
        let recs = &p.records;
        poses += recs.len();
        let real_time = recs.iter().all(|r| r.time_s.is_some());
        timed += usize::from(real_time);
        let time = |r: &StepRecord| match r.time_s {
            Some(t) if real_time => t,
            _ => r.distance_m,
        };
        match a.format.as_str() {
            "tum" => {
                write(format!("est_{id}.tum"), &|w| {
                    recs.iter()
                        .try_for_each(|r| tum_line(w, time(r), estimate(r)))
                })?;
                write(format!("gt_{id}.tum"), &|w| {
                    recs.iter()
                        .try_for_each(|r| tum_line(w, time(r), r.truth_m))
                })?;
            }
            _ => {
                write(format!("est_{id}.kitti"), &|w| {
                    recs.iter().try_for_each(|r| kitti_line(w, estimate(r)))
                })?;
                write(format!("gt_{id}.kitti"), &|w| {
                    recs.iter().try_for_each(|r| kitti_line(w, r.truth_m))
                })?;
                write(format!("times_{id}.txt"), &|w| {
                    recs.iter().try_for_each(|r| writeln!(w, "{}", time(r)))
                })?;
            }
        }
    }
    eprintln!(
        "wrote {} paths ({poses} poses, {} estimate, {}; time = {}) to {}; e.g. evo_ape {} {}",
        results.len(),
        a.estimate,
        a.format,
        match timed {
            0 => "distance travelled (m)".to_owned(),
            n if n == results.len() => "recorded time (s)".to_owned(),
            n => format!("recorded time (s) on {n} paths, distance (m) on the rest"),
        },
        a.output.display(),
        a.format,
        results.first().map_or(String::new(), |p| {
            let ext = if a.format == "tum" { "tum" } else { "kitti" };
            format!(
                "{d}/gt_{id}.{ext} {d}/est_{id}.{ext}",
                d = a.output.display(),
                id = p.path_id
            )
        })
    );
    Ok(())
}
