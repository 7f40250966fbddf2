//! Paired comparison of two runs on the same paths (`loci compare --paired`).
//!
//! Every method of an experiment runs on the same path file, so path `i` of run A and path
//! `i` of run B saw the same poses and the same odometry noise. The honest comparison is then
//! the mean of the per-path differences `d_i = m_A(i) − m_B(i)` with its own normal
//! approximation interval, `1.96 · sd(d) / √n` (sample standard deviation, n − 1), not two
//! overlapping unpaired intervals: the path-to-path variation both runs share cancels.

use crate::metrics::PathMetrics;

/// Reads one metric of a path.
pub type MetricOf = fn(&PathMetrics) -> f64;

/// The per-path metrics a paired comparison reads, with the name of their column.
pub const PAIRED_METRICS: [(&str, MetricOf); 4] = [
    ("final_error_m", |p| p.final_error_m),
    ("edc_25_m", |p| p.edc_m[0]),
    ("edc_50_m", |p| p.edc_m[1]),
    ("edc_100_m", |p| p.edc_m[2]),
];

/// The paired difference of one metric between two runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairedDiff {
    /// Mean of `a_i − b_i` over the paths.
    pub mean_diff: f64,
    /// `1.96 · sd(a − b) / √n`; `None` for fewer than two paths.
    pub ci95: Option<f64>,
    /// Paths where `a_i < b_i` (A is better for metrics where lower is better: all here).
    pub wins_a: usize,
    /// Paths compared.
    pub paths: usize,
}

/// Why two runs cannot be paired.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PairError {
    /// Different path ids (or a different number of paths).
    #[error("the runs are not on the same paths: {0}")]
    DifferentPaths(String),
}

/// Pairs the paths of `a` and `b` by id; they must hold the same ids with the same lengths
/// (within 1 mm: one path file).
pub fn pair_paths<'a>(
    a: &'a [PathMetrics],
    b: &'a [PathMetrics],
) -> Result<Vec<(&'a PathMetrics, &'a PathMetrics)>, PairError> {
    if a.len() != b.len() {
        return Err(PairError::DifferentPaths(format!(
            "{} paths against {}",
            a.len(),
            b.len()
        )));
    }
    let by_id: std::collections::HashMap<usize, &PathMetrics> =
        b.iter().map(|p| (p.path_id, p)).collect();
    a.iter()
        .map(|p| {
            let q = by_id.get(&p.path_id).ok_or_else(|| {
                PairError::DifferentPaths(format!("path {} is in one run only", p.path_id))
            })?;
            if (p.length_m - q.length_m).abs() > 1e-3 {
                return Err(PairError::DifferentPaths(format!(
                    "path {} is {} m long in one run and {} m in the other",
                    p.path_id, p.length_m, q.length_m
                )));
            }
            Ok((p, *q))
        })
        .collect()
}

/// The paired difference `a − b` of the values `(a_i, b_i)`.
pub fn paired_diff(pairs: &[(f64, f64)]) -> PairedDiff {
    let n = pairs.len();
    let d: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
    let mean = if n == 0 {
        f64::NAN
    } else {
        d.iter().sum::<f64>() / n as f64
    };
    let ci95 = (n >= 2).then(|| {
        let var = d.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64;
        1.96 * var.sqrt() / (n as f64).sqrt()
    });
    PairedDiff {
        mean_diff: mean,
        ci95,
        wins_a: pairs.iter().filter(|(a, b)| a < b).count(),
        paths: n,
    }
}

/// Every metric of [`PAIRED_METRICS`] for two runs: `(metric, difference a − b)`.
pub fn compare_runs(
    a: &[PathMetrics],
    b: &[PathMetrics],
) -> Result<Vec<(&'static str, PairedDiff)>, PairError> {
    let pairs = pair_paths(a, b)?;
    Ok(PAIRED_METRICS
        .iter()
        .map(|(name, get)| {
            let v: Vec<(f64, f64)> = pairs.iter().map(|(p, q)| (get(p), get(q))).collect();
            (*name, paired_diff(&v))
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path(id: usize, final_error_m: f64, edc_100_m: f64) -> PathMetrics {
        PathMetrics {
            path_id: id,
            steps: 1,
            length_m: 100.0,
            final_error_m,
            edc_m: [0.0, 0.0, edc_100_m],
            records: Vec::new(),
            timings: Vec::new(),
            prior: None,
        }
    }

    #[test]
    fn the_paired_difference_is_the_hand_computation() {
        // d = a − b = [-1, -2, 3, -4]: mean -1, sample sd sqrt(((0)² + (-1)² + 4² + (-3)²)/3)
        // = sqrt(26/3), ci95 = 1.96 · sqrt(26/3) / 2; A lower on 3 of 4 paths.
        let d = paired_diff(&[(1.0, 2.0), (3.0, 5.0), (10.0, 7.0), (0.0, 4.0)]);
        assert_eq!(d.mean_diff, -1.0);
        let want = 1.96 * (26.0f64 / 3.0).sqrt() / 2.0;
        assert!((d.ci95.unwrap() - want).abs() < 1e-12, "{d:?}");
        assert_eq!((d.wins_a, d.paths), (3, 4));
        // One path: no interval; ties are no wins.
        let one = paired_diff(&[(2.0, 2.0)]);
        assert_eq!((one.mean_diff, one.ci95, one.wins_a), (0.0, None, 0));
    }

    #[test]
    fn paths_pair_by_id_and_other_path_sets_are_refused() {
        let a = vec![path(0, 5.0, 100.0), path(1, 7.0, 300.0)];
        // The same paths in another order.
        let b = vec![path(1, 9.0, 200.0), path(0, 4.0, 150.0)];
        let rows = compare_runs(&a, &b).unwrap();
        let get = |m: &str| rows.iter().find(|(n, _)| *n == m).unwrap().1;
        // final error: a − b = [1, -2] → mean -0.5; EDC100: [-50, 100] → mean 25.
        assert_eq!(get("final_error_m").mean_diff, -0.5);
        assert_eq!(get("edc_100_m").mean_diff, 25.0);
        assert_eq!(get("edc_100_m").wins_a, 1);
        assert!(compare_runs(&a, &b[..1]).is_err());
        let c = vec![path(0, 1.0, 1.0), path(2, 1.0, 1.0)];
        assert!(
            compare_runs(&a, &c)
                .unwrap_err()
                .to_string()
                .contains("path 1")
        );
        let mut d = b.clone();
        d[0].length_m = 90.0;
        assert!(compare_runs(&a, &d).is_err());
    }
}
