//! Maximum-weight assignment of annotations to landmarks with one dummy column per
//! annotation (paper §Approach D, after SuperGlue): an annotation is left unmatched unless a
//! landmark scores at least the dummy's value, the threshold.

/// Solves the assignment for a `rows × cols` row-major score matrix: the matrix is widened
/// by a `rows × rows` block of dummy columns of value `threshold`, the maximum-weight
/// assignment is found with `lsap` (SciPy's `linear_sum_assignment`, Jonker–Volgenant), and
/// assignments to dummies or below the threshold are dropped. Returns, per row, the
/// assigned real column.
pub fn assign_with_dummies(
    scores: &[f64],
    rows: usize,
    cols: usize,
    threshold: f64,
) -> Vec<Option<usize>> {
    let mut out = vec![None; rows];
    if rows == 0 || cols == 0 {
        return out;
    }
    let width = cols + rows;
    let mut m = vec![threshold; rows * width];
    for r in 0..rows {
        m[r * width..r * width + cols].copy_from_slice(&scores[r * cols..(r + 1) * cols]);
    }
    // The widened matrix is always feasible (every row has its dummies), so `solve` cannot
    // fail on finite input; treat a failure as "no match" rather than guessing.
    let Ok((row_ind, col_ind)) = lsap::solve(rows, width, &m, true) else {
        return out;
    };
    for (r, c) in row_ind.into_iter().zip(col_ind) {
        if c < cols && scores[r * cols + c] >= threshold {
            out[r] = Some(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Best total over all partial injective assignments where every assigned pair scores
    /// at least the threshold and unassigned rows earn the threshold (their dummy).
    fn brute_force(s: &[f64], rows: usize, cols: usize, t: f64) -> f64 {
        fn go(r: usize, used: &mut Vec<bool>, s: &[f64], rows: usize, cols: usize, t: f64) -> f64 {
            if r == rows {
                return 0.0;
            }
            let mut best = t + go(r + 1, used, s, rows, cols, t);
            for c in 0..cols {
                if !used[c] {
                    used[c] = true;
                    best = best.max(s[r * cols + c] + go(r + 1, used, s, rows, cols, t));
                    used[c] = false;
                }
            }
            best
        }
        go(0, &mut vec![false; cols], s, rows, cols, t)
    }

    fn total(s: &[f64], cols: usize, t: f64, a: &[Option<usize>]) -> f64 {
        a.iter()
            .enumerate()
            .map(|(r, c)| c.map_or(t, |c| s[r * cols + c]))
            .sum()
    }

    #[test]
    fn equals_brute_force_on_random_matrices_including_tall_ones() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for trial in 0..400 {
            let rows = rng.random_range(1..=5);
            let cols = rng.random_range(1..=5); // often fewer landmarks than annotations
            let t = 0.8;
            let s: Vec<f64> = (0..rows * cols)
                .map(|_| {
                    if rng.random::<f64>() < 0.5 {
                        rng.random_range(0.8..1.0)
                    } else {
                        rng.random()
                    }
                })
                .collect();
            let a = assign_with_dummies(&s, rows, cols, t);
            let mut used = vec![false; cols];
            for c in a.iter().flatten() {
                assert!(!used[*c], "column used twice");
                used[*c] = true;
            }
            let got = total(&s, cols, t, &a);
            let want = brute_force(&s, rows, cols, t);
            assert!(
                (got - want).abs() < 1e-9,
                "trial {trial}: {got} vs {want} for {s:?}"
            );
        }
    }

    #[test]
    fn hand_worked_examples() {
        // Two annotations, one landmark both like: the better one gets it.
        assert_eq!(
            assign_with_dummies(&[0.9, 0.95], 2, 1, 0.8),
            vec![None, Some(0)]
        );
        // Crossing preferences: 0.9 + 0.9 beats 0.95 + dummy 0.8.
        let s = [0.95, 0.9, 0.9, 0.1];
        assert_eq!(assign_with_dummies(&s, 2, 2, 0.8), vec![Some(1), Some(0)]);
        // Nothing above the threshold: everything goes to dummies.
        assert_eq!(assign_with_dummies(&[0.79, 0.5], 1, 2, 0.8), vec![None]);
    }
}
