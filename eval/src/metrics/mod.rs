//! The paper's metrics (§Evaluation, Metrics; docs/method.md "Evaluation") and their files.
//!
//! * Final error: distance between the mean estimate after the last observation and the
//!   truth.
//! * EDC_δ = Σ_{j=0}^{L−2} (1 − a_{j+1})·(D_{j+1} − D_j), where a_j is the probability mass
//!   within δ of pose j's truth after the observation at pose j (cells whose centre is within
//!   δ) and D_j the true distance travelled to pose j: each step weighted by the mass at its
//!   end (a right Riemann sum of the paper's eq. 7, as the reference computes it), bounded by
//!   the path length. The reference measures a_{j+1}… around pose j+1's truth after observing
//!   pose j (an off-by-one of its own); here a_j is always measured around pose j's truth.
//! * Mass within 25/50/100 m after every observation, and of the prior before the first
//!   (`steps.csv` row `step = -1`, `observed = 0`, distance 0); the metrics use only the
//!   post-observation rows.
//! * Numbers in `paths.csv` and `steps.csv` are written in Rust's shortest round-trip form, so
//!   the EDC columns of `paths.csv` can be recomputed from `steps.csv` exactly.
//! * Aggregates: mean ± 1.96·SEM over paths (normal-approximation 95 % interval).

use crate::error::EvalError;

mod steps_csv;
mod stream;

use serde::Serialize;
use std::path::Path;
use steps_csv::read_steps_into;
pub use steps_csv::{STEPS_COLUMNS, write_steps_csv};
pub use stream::{RunDigest, RunFiles};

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
    /// The belief's mean, metres in the map frame.
    pub mean_m: [f64; 2],
    /// The belief's mode (its most probable cell's centre), metres in the map frame.
    pub mode_m: [f64; 2],
    /// The true position, metres in the map frame.
    pub truth_m: [f64; 2],
    /// The pose's recorded time, seconds, when its path has times ([`crate::EvalPath::times_s`]).
    pub time_s: Option<f64>,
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
    /// Per-step records, after each observation.
    #[serde(skip)]
    pub records: Vec<StepRecord>,
    /// The prior's record (before the first observation; `steps.csv` step −1), when recorded.
    #[serde(skip)]
    pub prior: Option<StepRecord>,
    /// Per-step wall times, one per record, when the run measured them (empty for results
    /// read back from files).
    #[serde(skip)]
    pub timings: Vec<crate::timing::StepTiming>,
}

impl PathMetrics {
    /// Computes the path metrics from per-step records and step lengths
    /// (`step_lengths_m[k]` = true distance from pose k to k+1).
    pub fn from_records(path_id: usize, records: Vec<StepRecord>, step_lengths_m: &[f64]) -> Self {
        let edc_m = edc(&records);
        PathMetrics {
            path_id,
            steps: records.len(),
            length_m: step_lengths_m.iter().sum(),
            final_error_m: records.last().map_or(f64::NAN, |r| r.error_mean_m),
            edc_m,
            records,
            prior: None,
            timings: Vec::new(),
        }
    }

    /// With the prior's record (written first in `steps.csv`, as step −1).
    pub fn with_prior(mut self, prior: StepRecord) -> Self {
        self.prior = Some(prior);
        self
    }
}

/// EDC_δ for each of [`RADII_M`] over post-observation records (see the module docs): the
/// right-endpoint sum Σ_j (1 − a_{j+1})·(D_{j+1} − D_j), with D from the records'
/// `distance_m`.
pub fn edc(records: &[StepRecord]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for pair in records.windows(2) {
        let dd = pair[1].distance_m - pair[0].distance_m;
        for (o, m) in out.iter_mut().zip(pair[1].mass_within) {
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
    /// The radii of `mean` and `ci95`, in order, metres ([`RADII_M`]).
    pub radii_m: [f64; 3],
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
/// grid distance stop contributing there). The same as a [`RunDigest`] of the paths gives.
pub fn summarize(paths: &[PathMetrics], grid_step_m: f64) -> Summary {
    let mut digest = RunDigest::new(grid_step_m);
    for p in paths {
        digest.add(p);
    }
    digest.summary()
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
        writeln!(w, "{PATHS_HEADER}")?;
        for p in paths {
            writeln!(
                w,
                "{},{},{},{},{},{},{}",
                p.path_id, p.steps, p.length_m, p.final_error_m, p.edc_m[0], p.edc_m[1], p.edc_m[2]
            )?;
        }
        Ok(())
    })
    .map_err(io_err(path))
}

/// A CSV field: quoted when it holds a comma, a quote or a line break.
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

const PATHS_HEADER: &str = "path_id,steps,length_m,final_error_m,edc_25_m,edc_50_m,edc_100_m";
/// Reads `paths.csv` and `steps.csv` as [`write_path_csv`] and [`write_steps_csv`] wrote
/// them, back into the per-path metrics, exactly: numbers are written in shortest
/// round-trip form, so writing the result again reproduces both files byte for byte and
/// [`summarize`] gives the same summary (what `loci sweep merge` relies on). Strict: the
/// headers, every field, rows grouped by path in the order of `paths.csv`, a prior row
/// (`step = -1`) only first, steps counted as `paths.csv` says.
pub fn read_results(paths_csv: &Path, steps_csv: &Path) -> Result<Vec<PathMetrics>, EvalError> {
    let mut out = read_paths_csv(paths_csv)?;
    read_steps_into(steps_csv, &mut out)?;
    Ok(out)
}

/// A results file's text.
fn read(p: &Path) -> Result<String, EvalError> {
    std::fs::read_to_string(p).map_err(io_err(p))
}

/// A malformed line of a results file.
fn bad(path: &Path, line: usize, message: String) -> EvalError {
    EvalError::BadResults {
        path: path.to_owned(),
        line,
        message,
    }
}

/// A number field of a results file.
fn num(path: &Path, line: usize, name: &str, s: &str) -> Result<f64, EvalError> {
    s.parse::<f64>()
        .map_err(|_| bad(path, line, format!("{name}: {s:?} is not a number")))
}

/// A count field of a results file.
fn int(path: &Path, line: usize, name: &str, s: &str) -> Result<usize, EvalError> {
    s.parse::<usize>()
        .map_err(|_| bad(path, line, format!("{name}: {s:?} is not a count")))
}

/// Reads `paths.csv` alone (as [`write_path_csv`] wrote it): one [`PathMetrics`] per row
/// with its per-path metrics and no step records. Strict as [`read_results`].
pub fn read_paths_csv(paths_csv: &Path) -> Result<Vec<PathMetrics>, EvalError> {
    let text = read(paths_csv)?;
    let mut lines = text.lines();
    if lines.next() != Some(PATHS_HEADER) {
        return Err(bad(
            paths_csv,
            1,
            format!("expected the header {PATHS_HEADER}"),
        ));
    }
    let mut out: Vec<PathMetrics> = Vec::new();
    for (i, l) in lines.enumerate() {
        let line = i + 2;
        let f: Vec<&str> = l.split(',').collect();
        if f.len() != 7 {
            return Err(bad(
                paths_csv,
                line,
                format!("{} fields, expected 7", f.len()),
            ));
        }
        out.push(PathMetrics {
            path_id: int(paths_csv, line, "path_id", f[0])?,
            steps: int(paths_csv, line, "steps", f[1])?,
            length_m: num(paths_csv, line, "length_m", f[2])?,
            final_error_m: num(paths_csv, line, "final_error_m", f[3])?,
            edc_m: [
                num(paths_csv, line, "edc_25_m", f[4])?,
                num(paths_csv, line, "edc_50_m", f[5])?,
                num(paths_csv, line, "edc_100_m", f[6])?,
            ],
            records: Vec::new(),
            timings: Vec::new(),
            prior: None,
        });
    }
    Ok(out)
}

/// Writes a JSON document atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), EvalError> {
    loci_core::io::write_json_atomically(path, value).map_err(io_err(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timings_header_is_the_stage_table() {
        assert_eq!(
            crate::timing::timings_header(),
            "path_id,step,extract_s,experts_s,fusion_s,cells_s,filter_update_s,metrics_s,logging_s,filter_predict_s,step_s"
        );
    }

    fn rec(step: usize, distance_m: f64, m: [f64; 3]) -> StepRecord {
        StepRecord {
            step,
            distance_m,
            mass_within: m,
            error_mean_m: 0.0,
            error_mode_m: 0.0,
            observed: true,
            mean_m: [0.0; 2],
            mode_m: [0.0; 2],
            truth_m: [0.0; 2],
            time_s: None,
        }
    }

    #[test]
    fn edc_on_a_hand_computed_path_of_four_poses() {
        // Poses at D = 0, 10, 30, 60 m. Each step is weighted by the mass at its end:
        // within 100 m the masses are 0, 0.5, 1, 1 → (1−0.5)·10 + (1−1)·20 + (1−1)·30 = 5;
        // within 25 m 0, 0, 0.25, 0.9 → 1·10 + 0.75·20 + 0.1·30 = 28;
        // within 50 m 0, 0.2, 0.6, 1 → 0.8·10 + 0.4·20 + 0·30 = 16.
        // (The left-endpoint rule would give 20, 52.5 and 34.)
        let records = vec![
            rec(0, 0.0, [0.0, 0.0, 0.0]),
            rec(1, 10.0, [0.0, 0.2, 0.5]),
            rec(2, 30.0, [0.25, 0.6, 1.0]),
            rec(3, 60.0, [0.9, 1.0, 1.0]),
        ];
        let e = edc(&records);
        assert!((e[2] - 5.0).abs() < 1e-12, "{e:?}");
        assert!((e[0] - 28.0).abs() < 1e-12, "{e:?}");
        assert!((e[1] - 16.0).abs() < 1e-12, "{e:?}");
        // A belief that never converges costs the whole path length.
        let never: Vec<StepRecord> = [0.0, 10.0, 30.0, 60.0]
            .iter()
            .enumerate()
            .map(|(k, &d)| rec(k, d, [0.0; 3]))
            .collect();
        assert_eq!(edc(&never), [60.0; 3]);
        // One pose travels nothing.
        assert_eq!(edc(&records[..1]), [0.0; 3]);
    }

    #[test]
    fn results_read_back_exactly_and_write_the_same_bytes() {
        let dir = tempfile::tempdir().unwrap();
        // Awkward numbers: thirds, tiny, huge, NaN, negative zero's sign does not matter.
        let r = |step: usize, d: f64| StepRecord {
            step,
            distance_m: d,
            mass_within: [1.0 / 3.0, 2.0f64.sqrt() / 7.0, 0.1 + 0.2],
            error_mean_m: 1e-300 + d,
            error_mode_m: 12345.678901234567,
            observed: step.is_multiple_of(2),
            mean_m: [d / 3.0, -d],
            mode_m: [1e-9 * d, 7.0],
            truth_m: [d, d * d],
            // Some rows with a recorded time (awkward too), some without.
            time_s: (step > 0).then_some(1.7e9 + d / 3.0),
        };
        let frame = loci_core::LocalFrame::new(loci_core::LatLon::new(60.17, 24.94));
        let paths = vec![
            PathMetrics::from_records(7, vec![r(0, 0.0), r(1, 10.1), r(2, 33.3)], &[10.1, 23.2])
                .with_prior(StepRecord {
                    step: 0,
                    ..r(0, 0.0)
                }),
            PathMetrics::from_records(3, vec![r(0, 0.0)], &[]),
            PathMetrics::from_records(9, vec![r(0, 0.0), r(1, f64::NAN)], &[f64::NAN]),
        ];
        let (pc, sc) = (dir.path().join("paths.csv"), dir.path().join("steps.csv"));
        write_path_csv(&pc, &paths).unwrap();
        write_steps_csv(&sc, &paths, &frame).unwrap();
        let back = read_results(&pc, &sc).unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(back[0], paths[0]);
        assert_eq!(back[1], paths[1]);
        let (pc2, sc2) = (dir.path().join("p2.csv"), dir.path().join("s2.csv"));
        write_path_csv(&pc2, &back).unwrap();
        write_steps_csv(&sc2, &back, &frame).unwrap();
        assert_eq!(std::fs::read(&pc).unwrap(), std::fs::read(&pc2).unwrap());
        assert_eq!(std::fs::read(&sc).unwrap(), std::fs::read(&sc2).unwrap());
        let a = serde_json::to_string(&summarize(&paths[..2], 5.0)).unwrap();
        let b = serde_json::to_string(&summarize(&back[..2], 5.0)).unwrap();
        assert_eq!(a, b);
        // A steps.csv from before `time_s` (21 columns) still reads, without times.
        let old: String = std::fs::read_to_string(&sc)
            .unwrap()
            .lines()
            .map(|l| format!("{}\n", &l[..l.rfind(',').unwrap()]))
            .collect();
        std::fs::write(&sc2, old).unwrap();
        let back = read_results(&pc, &sc2).unwrap();
        assert_eq!(back[0].records[1].time_s, None);
        assert_eq!(back[0].records[1].truth_m, paths[0].records[1].truth_m);

        // Damaged files are named with their line.
        let text = std::fs::read_to_string(&sc).unwrap();
        let damaged: Vec<String> = text
            .lines()
            .enumerate()
            .map(|(i, l)| {
                let mut f: Vec<&str> = l.split(',').collect();
                if i == 1 {
                    f[8] = "2";
                }
                f.join(",")
            })
            .collect();
        std::fs::write(&sc2, damaged.join("\n") + "\n").unwrap();
        let e = read_results(&pc, &sc2).unwrap_err().to_string();
        assert!(e.contains("s2.csv: line 2: observed: \"2\""), "{e}");
        let mut lines: Vec<&str> = text.lines().collect();
        lines.remove(3);
        std::fs::write(&sc2, lines.join("\n") + "\n").unwrap();
        let e = read_results(&pc, &sc2).unwrap_err().to_string();
        assert!(
            e.contains("path 7 has 2 step rows, paths.csv says 3"),
            "{e}"
        );
        std::fs::write(&pc2, "path_id,steps\n").unwrap();
        let e = read_results(&pc2, &sc).unwrap_err().to_string();
        assert!(e.contains("p2.csv: line 1: expected the header"), "{e}");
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
