//! Per-row moments of the belief, from which the estimate (mean and mode) is made in one pass
//! over the rows instead of one over the cells.
//!
//! Invariant: a row's [`RowStats`] is a function of that row's stored log-weights alone
//! ([`row_stats`]), so moments computed inside the observation update (while the row is in
//! cache) are bit for bit the ones a separate pass over the stored belief gives — after a
//! motion step, a restore or a reset the estimate recomputes them and gets the same numbers
//! as a run that kept them.

use crate::fastmath;
use loci_core::{CellGrid, Estimate, PointM};
use rayon::prelude::*;

/// One row's maximum log-weight and, relative to it, Σ p and Σ c·p (p = e^(w − max), c the
/// column). A row at −∞ everywhere has zero sums.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct RowStats {
    pub max: f32,
    pub sum: f64,
    pub col_sum: f64,
}

/// The moments of one row of stored log-weights.
pub(crate) fn row_stats(row: &[f32]) -> RowStats {
    let max = fastmath::max(row);
    if max == f32::NEG_INFINITY {
        return RowStats {
            max,
            sum: 0.0,
            col_sum: 0.0,
        };
    }
    let (sum, col_sum) = fastmath::row_sums(row, max);
    RowStats { max, sum, col_sum }
}

/// Every row's moments of `w` (rows of `cols` cells) into `out`, in parallel.
pub(crate) fn all_row_stats(w: &[f32], cols: usize, out: &mut Vec<RowStats>) {
    out.clear();
    w.par_chunks(cols.max(1))
        .map(row_stats)
        .collect_into_vec(out);
}

/// Mean and mode of the belief `w − log_z` on `grid` from its rows' moments (`w` is read only
/// for the position of the maximum within its row).
pub(crate) fn estimate(grid: &CellGrid, w: &[f32], log_z: f32, stats: &[RowStats]) -> Estimate {
    let cols = grid.cols;
    let (mut sw, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
    let (mut best, mut best_row) = (f32::NEG_INFINITY, 0usize);
    // In row order, summed sequentially: deterministic for any scheduling.
    for (r, s) in stats.iter().enumerate() {
        if s.max > best {
            (best, best_row) = (s.max, r);
        }
        if s.max == f32::NEG_INFINITY {
            continue;
        }
        let scale = f64::from(s.max - log_z).exp();
        sw += scale * s.sum;
        sx += scale * s.col_sum;
        sy += scale * s.sum * r as f64;
    }
    let row = w.get(best_row * cols..(best_row + 1) * cols).unwrap_or(&[]);
    let best_col = row.iter().position(|&v| v == best).unwrap_or(0);
    let sw = sw.max(f64::MIN_POSITIVE);
    let mean_m = PointM::new(
        grid.origin_m.x + (sx / sw + 0.5) * grid.cell_size_m,
        grid.origin_m.y + (sy / sw + 0.5) * grid.cell_size_m,
    );
    Estimate {
        mean_m,
        mode_m: grid.centre(best_row, best_col),
    }
}
