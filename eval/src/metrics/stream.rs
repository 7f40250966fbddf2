//! A run's per-step files written path by path, as the paths finish, and what is kept of each
//! path once its rows are on disk.
//!
//! Key decision: **per-step records live only until their path's rows are written.** A run
//! of 1000 paths × 301 poses × 9 methods holds 2.7M step records and timings (≈0.3 kB each)
//! if it writes its files at the end; [`RunFiles`] writes `steps.csv`, `timings.csv` and
//! `fusion_weights.csv` row by row as each path arrives (in path order, so the files are
//! byte for byte those written from all paths at once) and keeps a [`RunDigest`]: each
//! path's metrics without its records, the mass-within samples the summary's curves need
//! (one per curve distance, not per step), step counts and timing sums. The summary made
//! from a digest is the one [`super::summarize`] makes from the full records, bit for bit.

use super::{MassCurves, MeanCi, PathMetrics, RADII_M, Summary, csv_field, io_err};
use crate::error::EvalError;
use crate::timing::StepTiming;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What a run's summary and files need of its paths once their rows are written (see the
/// module docs). Paths are added in path order.
#[derive(Clone, Debug)]
pub struct RunDigest {
    grid_step_m: f64,
    paths: Vec<PathMetrics>,
    /// Per path: the mass within each of [`RADII_M`] at every curve distance it reaches.
    curves: Vec<Vec<[f64; 3]>>,
    steps: usize,
    observed_steps: usize,
    timing_sum: StepTiming,
    timed_steps: usize,
}

impl RunDigest {
    /// An empty digest whose curves are sampled every `grid_step_m` metres (positive; a
    /// step that is not gives paths no curve samples).
    pub fn new(grid_step_m: f64) -> RunDigest {
        RunDigest {
            grid_step_m,
            paths: Vec::new(),
            curves: Vec::new(),
            steps: 0,
            observed_steps: 0,
            timing_sum: StepTiming::default(),
            timed_steps: 0,
        }
    }

    /// Adds the next path (its records and timings are read, not kept).
    pub fn add(&mut self, p: &PathMetrics) {
        self.paths.push(PathMetrics {
            path_id: p.path_id,
            steps: p.steps,
            length_m: p.length_m,
            final_error_m: p.final_error_m,
            edc_m: p.edc_m,
            records: Vec::new(),
            prior: None,
            timings: Vec::new(),
        });
        self.curves.push(mass_samples(p, self.grid_step_m));
        self.steps += p.records.len();
        self.observed_steps += p.records.iter().filter(|r| r.observed).count();
        for t in &p.timings {
            self.timing_sum.add(t);
        }
        self.timed_steps += p.timings.len();
    }

    /// The paths' metrics, in the order added, without their per-step records.
    pub fn paths(&self) -> &[PathMetrics] {
        &self.paths
    }

    /// Steps (post-observation records) over all paths.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Steps with an observation update.
    pub fn observed_steps(&self) -> usize {
        self.observed_steps
    }

    /// Steps with a wall time, and the sum of their whole-step times, seconds.
    pub fn timed(&self) -> (usize, f64) {
        (self.timed_steps, self.timing_sum.step_s)
    }

    /// Mean seconds per step of each stage over every timed step, by stage name (`extract`,
    /// `expert:<name>` for each expert, named by `expert_keys` in order, `fusion`, `cells`,
    /// `filter_update`, `metrics`, `logging`, `filter_predict`, `step`), and the number of
    /// timed steps.
    pub fn mean_stage_seconds(&self, expert_keys: &[String]) -> (Vec<(String, f64)>, usize) {
        let mut mean = self.timing_sum.clone();
        mean.divide(self.timed_steps.max(1) as f64);
        (mean.named_seconds(expert_keys), self.timed_steps)
    }

    /// The aggregates: mean ± 1.96·SEM of the per-path metrics over paths, and the
    /// mass-within curves every `grid_step_m` metres up to the longest path.
    pub fn summary(&self) -> Summary {
        let paths = &self.paths;
        let col = |f: &dyn Fn(&PathMetrics) -> f64| paths.iter().map(f).collect::<Vec<f64>>();
        let max_len = paths.iter().map(|p| p.length_m).fold(0.0, f64::max);
        let n_grid = if self.grid_step_m > 0.0 {
            (max_len / self.grid_step_m).floor() as usize + 1
        } else {
            1
        };
        let distance_m: Vec<f64> = (0..n_grid).map(|i| i as f64 * self.grid_step_m).collect();
        let mut mean: [Vec<f64>; 3] = Default::default();
        let mut ci95: [Vec<f64>; 3] = Default::default();
        let mut samples: [Vec<f64>; 3] = Default::default();
        for i in 0..n_grid {
            samples.iter_mut().for_each(Vec::clear);
            for m in self.curves.iter().filter_map(|c| c.get(i)) {
                for (s, v) in samples.iter_mut().zip(m) {
                    s.push(*v);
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
                radii_m: RADII_M,
                distance_m,
                mean,
                ci95,
            },
        }
    }
}

/// The mass within each radius at every `grid_step_m` metres the path reaches (its length,
/// to within 1 µm): the value of its last record at or before that distance. Empty for a path
/// without records, an unusable step or length.
fn mass_samples(p: &PathMetrics, grid_step_m: f64) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    let usable = grid_step_m > 0.0 && grid_step_m.is_finite() && p.length_m.is_finite();
    if p.records.is_empty() || !usable {
        return out;
    }
    let mut cur = 0usize;
    for i in 0usize.. {
        let d = i as f64 * grid_step_m;
        if d > p.length_m + 1e-6 {
            break;
        }
        while cur + 1 < p.records.len() && p.records[cur + 1].distance_m <= d + 1e-6 {
            cur += 1;
        }
        out.push(p.records[cur].mass_within);
    }
    out
}

/// A file written row by row (buffered), flushed and synced when finished.
struct RowFile {
    path: PathBuf,
    w: std::io::BufWriter<std::fs::File>,
}

impl RowFile {
    fn create(path: PathBuf, header: &str) -> Result<RowFile, EvalError> {
        let file = std::fs::File::create(&path).map_err(io_err(&path))?;
        let mut w = std::io::BufWriter::with_capacity(1 << 16, file);
        writeln!(w, "{header}").map_err(io_err(&path))?;
        Ok(RowFile { path, w })
    }

    fn finish(mut self) -> Result<(), EvalError> {
        self.w.flush().map_err(io_err(&self.path))?;
        self.w.get_ref().sync_all().map_err(io_err(&self.path))
    }
}

/// A run's per-step files in a folder (an output folder's staging folder): `steps.csv`
/// always; `timings.csv` from the first path with wall times; `fusion_weights.csv` likewise
/// when its experts were given (a fusion rule chose the weights). Files a run has written
/// are byte for byte those [`super::write_steps_csv`] and the one-shot writers make from all
/// paths at once, as long as paths are added in path order.
pub struct RunFiles {
    dir: PathBuf,
    frame: loci_core::LocalFrame,
    steps: RowFile,
    timings: Option<RowFile>,
    weight_experts: Option<Vec<String>>,
    weights: Option<RowFile>,
    digest: RunDigest,
}

impl RunFiles {
    /// Creates `dir/steps.csv` (its header written); positions are also written as latitude
    /// and longitude through `frame`; curves are sampled every `grid_step_m` metres;
    /// `weight_experts` names the columns of `fusion_weights.csv`, when one is wanted.
    pub fn create(
        dir: &Path,
        frame: loci_core::LocalFrame,
        grid_step_m: f64,
        weight_experts: Option<Vec<String>>,
    ) -> Result<RunFiles, EvalError> {
        let steps = RowFile::create(
            dir.join("steps.csv"),
            &super::steps_csv::steps_header_line(),
        )?;
        Ok(RunFiles {
            dir: dir.to_owned(),
            frame,
            steps,
            timings: None,
            weight_experts,
            weights: None,
            digest: RunDigest::new(grid_step_m),
        })
    }

    /// Writes the next path's rows and adds it to the digest.
    pub fn add(&mut self, p: &PathMetrics) -> Result<(), EvalError> {
        super::steps_csv::write_step_rows(&mut self.steps.w, p, &self.frame)
            .map_err(io_err(&self.steps.path))?;
        if !p.timings.is_empty() {
            if self.timings.is_none() {
                let header = crate::timing::timings_header();
                self.timings = Some(RowFile::create(self.dir.join("timings.csv"), &header)?);
            }
            if let Some(f) = &mut self.timings {
                write_timing_rows(&mut f.w, p).map_err(io_err(&f.path))?;
            }
            if let Some(experts) = &self.weight_experts {
                if self.weights.is_none() {
                    let mut header = String::from("path_id,step");
                    for e in experts {
                        header.push(',');
                        header.push_str(&csv_field(e));
                    }
                    let file = RowFile::create(self.dir.join("fusion_weights.csv"), &header)?;
                    self.weights = Some(file);
                }
                if let Some(f) = &mut self.weights {
                    write_weight_rows(&mut f.w, p, experts.len()).map_err(io_err(&f.path))?;
                }
            }
        }
        self.digest.add(p);
        Ok(())
    }

    /// Flushes and syncs every file; the digest of the paths added.
    pub fn finish(self) -> Result<RunDigest, EvalError> {
        self.steps.finish()?;
        for f in [self.timings, self.weights].into_iter().flatten() {
            f.finish()?;
        }
        Ok(self.digest)
    }
}

/// `timings.csv`'s rows of one path: `path_id,step`, then the seconds of every stage.
fn write_timing_rows(w: &mut dyn Write, p: &PathMetrics) -> std::io::Result<()> {
    for (r, t) in p.records.iter().zip(&p.timings) {
        write!(w, "{},{}", p.path_id, r.step)?;
        for v in t.seconds() {
            write!(w, ",{v}")?;
        }
        writeln!(w)?;
    }
    Ok(())
}

/// `fusion_weights.csv`'s rows of one path: per step, the weight each of `experts` experts
/// got (empty where no expert was informative and nothing was fused).
fn write_weight_rows(w: &mut dyn Write, p: &PathMetrics, experts: usize) -> std::io::Result<()> {
    for (r, t) in p.records.iter().zip(&p.timings) {
        write!(w, "{},{}", p.path_id, r.step)?;
        for i in 0..experts {
            match t.stages.weights.get(i) {
                Some(v) => write!(w, ",{v}")?,
                None => write!(w, ",")?,
            }
        }
        writeln!(w)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::StepRecord;
    use crate::timing::StageTimes;
    use rand::{Rng, SeedableRng};

    /// The curves as they were computed before digests: over the full records of every
    /// path, grid point by grid point (the reference the digest must equal bit for bit).
    fn curves_from_records(paths: &[PathMetrics], grid_step_m: f64) -> MassCurves {
        let max_len = paths.iter().map(|p| p.length_m).fold(0.0, f64::max);
        let n_grid = (max_len / grid_step_m).floor() as usize + 1;
        let distance_m: Vec<f64> = (0..n_grid).map(|i| i as f64 * grid_step_m).collect();
        let (mut mean, mut ci95): ([Vec<f64>; 3], [Vec<f64>; 3]) = Default::default();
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
        MassCurves {
            radii_m: RADII_M,
            distance_m,
            mean,
            ci95,
        }
    }

    /// Paths of random lengths (some without records, one with irregular steps that land a
    /// µm off the curve grid), random masses, priors, timings and fusion weights.
    fn random_paths(seed: u64) -> Vec<PathMetrics> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        (0..9)
            .map(|id| {
                let n = if id == 4 { 0 } else { rng.random_range(1..40) };
                let mut d = 0.0;
                let mut lengths = Vec::new();
                let mut records = Vec::new();
                for k in 0..n {
                    let m: f64 = rng.random();
                    records.push(StepRecord {
                        step: k,
                        distance_m: d,
                        mass_within: [m * 0.3, m * 0.7, m],
                        error_mean_m: rng.random_range(0.0..900.0),
                        error_mode_m: rng.random_range(0.0..900.0),
                        observed: rng.random_bool(0.8),
                        mean_m: [rng.random_range(-500.0..500.0), 3.25],
                        mode_m: [1.5, rng.random_range(-500.0..500.0)],
                        truth_m: [d, -d],
                        time_s: (id % 2 == 0).then_some(k as f64 * 1.5),
                    });
                    let step = if id == 6 {
                        10.0 + 1e-7
                    } else {
                        rng.random_range(3.0..17.0)
                    };
                    if k + 1 < n {
                        lengths.push(step);
                        d += step;
                    }
                }
                let mut p = PathMetrics::from_records(id, records, &lengths);
                if id != 3 {
                    p.prior = p.records.first().cloned();
                }
                p.timings = (0..p.records.len())
                    .map(|k| StepTiming {
                        stages: StageTimes {
                            extract_s: 1e-4 * k as f64,
                            experts_s: vec![2e-3, 5e-4],
                            fusion_s: 1e-5,
                            cells_s: 3e-4,
                            weights: if k % 3 == 0 { vec![] } else { vec![0.25, 1.0] },
                        },
                        step_s: rng.random_range(0.001..0.05),
                        ..StepTiming::default()
                    })
                    .collect();
                p
            })
            .collect()
    }

    #[test]
    fn a_digest_summarises_exactly_as_the_full_records_do() {
        for seed in 0..20 {
            let paths = random_paths(seed);
            for step in [10.0, 7.3, 50.0] {
                let mut d = RunDigest::new(step);
                paths.iter().for_each(|p| d.add(p));
                let got = d.summary();
                // Compared as JSON: the same bits for every finite number, NaN for NaN.
                assert_eq!(
                    serde_json::to_string(&got.mass_within).unwrap(),
                    serde_json::to_string(&curves_from_records(&paths, step)).unwrap(),
                    "seed {seed}, step {step}"
                );
                // (A path without records has a NaN final error: compared as JSON too.)
                let json = |m: &MeanCi| serde_json::to_string(m).unwrap();
                let finals: Vec<f64> = paths.iter().map(|p| p.final_error_m).collect();
                assert_eq!(json(&got.final_error_m), json(&MeanCi::of(&finals)));
                let edc: Vec<f64> = paths.iter().map(|p| p.edc_m[2]).collect();
                assert_eq!(json(&got.edc_100_m), json(&MeanCi::of(&edc)));
                assert_eq!(got.paths, paths.len());
                assert!(d.paths().iter().all(|p| p.records.is_empty()));
            }
        }
    }

    #[test]
    fn streamed_files_are_the_files_written_from_all_paths_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let frame = loci_core::LocalFrame::new(loci_core::LatLon::new(60.17, 24.94));
        let paths = random_paths(7);
        let keys = vec!["msm".to_owned(), "wag, \"sim\"".to_owned()];
        let mut files = RunFiles::create(dir.path(), frame, 10.0, Some(keys)).unwrap();
        for p in &paths {
            files.add(p).unwrap();
        }
        let digest = files.finish().unwrap();
        let whole = dir.path().join("whole.csv");
        crate::metrics::write_steps_csv(&whole, &paths, &frame).unwrap();
        let read = |n: &str| std::fs::read_to_string(dir.path().join(n)).unwrap();
        assert_eq!(read("steps.csv"), read("whole.csv"));
        // timings.csv and fusion_weights.csv, row for row from the records and timings.
        let mut timings = crate::timing::timings_header() + "\n";
        let mut weights = String::from("path_id,step,msm,\"wag, \"\"sim\"\"\"\n");
        for p in &paths {
            for (r, t) in p.records.iter().zip(&p.timings) {
                let secs: Vec<String> = t.seconds().iter().map(f64::to_string).collect();
                timings += &format!("{},{},{}\n", p.path_id, r.step, secs.join(","));
                weights += &match t.stages.weights.as_slice() {
                    [] => format!("{},{},,\n", p.path_id, r.step),
                    w => format!("{},{},{},{}\n", p.path_id, r.step, w[0], w[1]),
                };
            }
        }
        assert_eq!(read("timings.csv"), timings);
        assert_eq!(read("fusion_weights.csv"), weights);
        let steps: usize = paths.iter().map(|p| p.records.len()).sum();
        assert_eq!(digest.steps(), steps);
        assert_eq!(digest.timed().0, steps);
        let step_s: f64 = paths
            .iter()
            .flat_map(|p| &p.timings)
            .map(|t| t.step_s)
            .sum();
        assert_eq!(digest.timed().1, step_s);
        let (means, n) = digest.mean_stage_seconds(&["msm".into(), "wag".into()]);
        assert_eq!(n, steps);
        assert_eq!(means[1].0, "expert:msm");
        assert!((means[1].1 - 2e-3).abs() < 1e-12, "{means:?}");
        // Without timings (results read back from files) neither timing file is made.
        let bare = tempfile::tempdir().unwrap();
        let mut files = RunFiles::create(bare.path(), frame, 10.0, Some(vec![])).unwrap();
        let mut p = paths[0].clone();
        p.timings.clear();
        files.add(&p).unwrap();
        files.finish().unwrap();
        let names: Vec<_> = std::fs::read_dir(bare.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["steps.csv"]);
    }
}
