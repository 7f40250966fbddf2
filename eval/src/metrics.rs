//! The paper's metrics (§Evaluation, Metrics; docs/method.md "Evaluation") and their files.
//!
//! * Final error: distance between the mean estimate after the last observation and the
//!   truth.
//! * EDC_δ = Σ_k (1 − m_k)·Δd_k, where m_k is the probability mass within δ of the truth after
//!   the observation of step k (cells whose centre is within δ) and Δd_k the true distance
//!   travelled from pose k to pose k+1 (0 for the last pose): a left Riemann sum of the
//!   paper's integral, bounded by the path length.
//! * Mass within 25/50/100 m after every step.
//! * Aggregates: mean ± 1.96·SEM over paths (normal-approximation 95 % interval).

use crate::error::EvalError;
use serde::Serialize;
use std::path::Path;

/// Radii of the EDC and mass metrics, metres (paper: 25, 50, 100).
pub const RADII_M: [f64; 3] = [25.0, 50.0, 100.0];

/// Metrics recorded after the observation of one step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepRecord {
    /// Step index (pose index).
    pub step: usize,
    /// True distance travelled before this pose, metres.
    pub distance_m: f64,
    /// Probability mass within each of [`RADII_M`] of the truth.
    pub mass_within: [f64; 3],
    /// Distance of the mean estimate from the truth, metres.
    pub error_mean_m: f64,
    /// Distance of the mode estimate from the truth, metres.
    pub error_mode_m: f64,
    /// Whether an observation update happened at this step.
    pub observed: bool,
}

/// Metrics of one path.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PathMetrics {
    /// Path id.
    pub path_id: usize,
    /// Number of poses.
    pub steps: usize,
    /// True length, metres.
    pub length_m: f64,
    /// Final error of the mean estimate, metres.
    pub final_error_m: f64,
    /// EDC for each of [`RADII_M`], metres.
    pub edc_m: [f64; 3],
    /// Per-step records.
    #[serde(skip)]
    pub records: Vec<StepRecord>,
}

impl PathMetrics {
    /// Computes the path metrics from per-step records and step lengths
    /// (`step_lengths_m[k]` = true distance from pose k to k+1).
    pub fn from_records(path_id: usize, records: Vec<StepRecord>, step_lengths_m: &[f64]) -> Self {
        let edc_m = edc(&records, step_lengths_m);
        PathMetrics {
            path_id,
            steps: records.len(),
            length_m: step_lengths_m.iter().sum(),
            final_error_m: records.last().map_or(f64::NAN, |r| r.error_mean_m),
            edc_m,
            records,
        }
    }
}

/// EDC_δ for each of [`RADII_M`] (see the module docs).
pub fn edc(records: &[StepRecord], step_lengths_m: &[f64]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (k, r) in records.iter().enumerate() {
        let dd = step_lengths_m.get(k).copied().unwrap_or(0.0);
        for (o, m) in out.iter_mut().zip(r.mass_within) {
            *o += (1.0 - m.clamp(0.0, 1.0)) * dd;
        }
    }
    out
}

/// Mean and normal-approximation 95 % half-width over samples.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MeanCi {
    /// Sample mean.
    pub mean: f64,
    /// 1.96 · standard error of the mean (sample standard deviation / √n); `None` for n < 2.
    pub ci95: Option<f64>,
    /// Number of samples.
    pub n: usize,
}

impl MeanCi {
    /// Mean ± 1.96·SEM of `xs`.
    pub fn of(xs: &[f64]) -> MeanCi {
        let n = xs.len();
        if n == 0 {
            return MeanCi {
                mean: f64::NAN,
                ci95: None,
                n,
            };
        }
        let mean = xs.iter().sum::<f64>() / n as f64;
        let ci95 = (n >= 2).then(|| {
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            1.96 * (var / n as f64).sqrt()
        });
        MeanCi { mean, ci95, n }
    }
}

/// Mass-within curves on a common distance grid, aggregated over paths.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MassCurves {
    /// Distance travelled, metres.
    pub distance_m: Vec<f64>,
    /// For each of [`RADII_M`]: the mean mass at each distance.
    pub mean: [Vec<f64>; 3],
    /// For each of [`RADII_M`]: 1.96·SEM at each distance (0 for a single path).
    pub ci95: [Vec<f64>; 3],
}

/// Aggregate results of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Number of paths.
    pub paths: usize,
    /// Final error, metres.
    pub final_error_m: MeanCi,
    /// EDC_25, metres.
    pub edc_25_m: MeanCi,
    /// EDC_50, metres.
    pub edc_50_m: MeanCi,
    /// EDC_100, metres.
    pub edc_100_m: MeanCi,
    /// Mean path length, metres.
    pub mean_length_m: f64,
    /// Mass-within curves.
    pub mass_within: MassCurves,
}

/// Aggregates per-path metrics; the curves are sampled every `grid_step_m` metres, each path
/// contributing the value of its last step at or before that distance (paths shorter than a
/// grid distance stop contributing there).
pub fn summarize(paths: &[PathMetrics], grid_step_m: f64) -> Summary {
    let col = |f: &dyn Fn(&PathMetrics) -> f64| paths.iter().map(f).collect::<Vec<f64>>();
    let max_len = paths.iter().map(|p| p.length_m).fold(0.0, f64::max);
    let n_grid = (max_len / grid_step_m).floor() as usize + 1;
    let distance_m: Vec<f64> = (0..n_grid).map(|i| i as f64 * grid_step_m).collect();
    let mut mean: [Vec<f64>; 3] = Default::default();
    let mut ci95: [Vec<f64>; 3] = Default::default();
    let mut cursor = vec![0usize; paths.len()];
    for &d in &distance_m {
        let mut samples: [Vec<f64>; 3] = Default::default();
        for (p, cur) in paths.iter().zip(cursor.iter_mut()) {
            if p.records.is_empty() || d > p.length_m + 1e-6 {
                continue;
            }
            while *cur + 1 < p.records.len() && p.records[*cur + 1].distance_m <= d + 1e-6 {
                *cur += 1;
            }
            for (s, m) in samples.iter_mut().zip(p.records[*cur].mass_within) {
                s.push(m);
            }
        }
        for r in 0..3 {
            let mc = MeanCi::of(&samples[r]);
            mean[r].push(mc.mean);
            ci95[r].push(mc.ci95.unwrap_or(0.0));
        }
    }
    Summary {
        paths: paths.len(),
        final_error_m: MeanCi::of(&col(&|p| p.final_error_m)),
        edc_25_m: MeanCi::of(&col(&|p| p.edc_m[0])),
        edc_50_m: MeanCi::of(&col(&|p| p.edc_m[1])),
        edc_100_m: MeanCi::of(&col(&|p| p.edc_m[2])),
        mean_length_m: MeanCi::of(&col(&|p| p.length_m)).mean,
        mass_within: MassCurves {
            distance_m,
            mean,
            ci95,
        },
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> EvalError + '_ {
    move |source| EvalError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Writes `paths.csv` (one row per path) atomically.
pub fn write_path_csv(path: &Path, paths: &[PathMetrics]) -> Result<(), EvalError> {
    loci_core::io::write_atomically(path, |w| {
        writeln!(
            w,
            "path_id,steps,length_m,final_error_m,edc_25_m,edc_50_m,edc_100_m"
        )?;
        for p in paths {
            writeln!(
                w,
                "{},{},{:.3},{:.3},{:.3},{:.3},{:.3}",
                p.path_id, p.steps, p.length_m, p.final_error_m, p.edc_m[0], p.edc_m[1], p.edc_m[2]
            )?;
        }
        Ok(())
    })
    .map_err(io_err(path))
}

/// Writes `steps.csv` (one row per path and step) atomically.
pub fn write_steps_csv(path: &Path, paths: &[PathMetrics]) -> Result<(), EvalError> {
    loci_core::io::write_atomically(path, |w| {
        writeln!(
            w,
            "path_id,step,distance_m,mass_within_25m,mass_within_50m,mass_within_100m,error_mean_m,error_mode_m,observed"
        )?;
        for p in paths {
            for r in &p.records {
                writeln!(
                    w,
                    "{},{},{:.3},{:.6e},{:.6e},{:.6e},{:.3},{:.3},{}",
                    p.path_id,
                    r.step,
                    r.distance_m,
                    r.mass_within[0],
                    r.mass_within[1],
                    r.mass_within[2],
                    r.error_mean_m,
                    r.error_mode_m,
                    r.observed as u8
                )?;
            }
        }
        Ok(())
    })
    .map_err(io_err(path))
}

/// Writes a JSON document atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), EvalError> {
    loci_core::io::write_json_atomically(path, value).map_err(io_err(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(step: usize, distance_m: f64, m: [f64; 3]) -> StepRecord {
        StepRecord {
            step,
            distance_m,
            mass_within: m,
            error_mean_m: 0.0,
            error_mode_m: 0.0,
            observed: true,
        }
    }

    #[test]
    fn edc_on_a_hand_computed_case() {
        // Four poses 10, 20, 30 m apart. Masses within 100 m: 0, 0.5, 1, 1.
        // EDC_100 = (1-0)·10 + (1-0.5)·20 + (1-1)·30 + (1-1)·0 = 20.
        // Within 25 m: 0, 0, 0.25, 0.9 → 10 + 20 + 0.75·30 = 52.5.
        let records = vec![
            rec(0, 0.0, [0.0, 0.0, 0.0]),
            rec(1, 10.0, [0.0, 0.2, 0.5]),
            rec(2, 30.0, [0.25, 0.6, 1.0]),
            rec(3, 60.0, [0.9, 1.0, 1.0]),
        ];
        let e = edc(&records, &[10.0, 20.0, 30.0]);
        assert!((e[2] - 20.0).abs() < 1e-12);
        assert!((e[0] - 52.5).abs() < 1e-12);
        assert!((e[1] - (10.0 + 0.8 * 20.0 + 0.4 * 30.0)).abs() < 1e-12);
        // A belief that never converges costs the whole path length.
        let never: Vec<StepRecord> = (0..4).map(|k| rec(k, 0.0, [0.0; 3])).collect();
        assert_eq!(edc(&never, &[10.0, 20.0, 30.0]), [60.0; 3]);
    }

    #[test]
    fn mean_ci_matches_the_formula() {
        let m = MeanCi::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m.mean, 2.5);
        // sd = sqrt(5/3), sem = sd / 2.
        let expect = 1.96 * (5.0f64 / 3.0).sqrt() / 2.0;
        assert!((m.ci95.unwrap() - expect).abs() < 1e-12);
        assert_eq!(MeanCi::of(&[7.0]).ci95, None);
    }

    #[test]
    fn curves_hold_the_last_value_at_or_before_each_distance() {
        let p = PathMetrics::from_records(
            0,
            vec![
                rec(0, 0.0, [0.1; 3]),
                rec(1, 15.0, [0.5; 3]),
                rec(2, 30.0, [0.9; 3]),
            ],
            &[15.0, 15.0],
        );
        let s = summarize(&[p], 10.0);
        assert_eq!(s.mass_within.distance_m, vec![0.0, 10.0, 20.0, 30.0]);
        assert_eq!(s.mass_within.mean[2], vec![0.1, 0.1, 0.5, 0.9]);
        assert_eq!(s.paths, 1);
    }
}
