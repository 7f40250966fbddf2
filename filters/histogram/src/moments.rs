//! Per-row moments of the belief, from which the estimate (mean and mode) is made in one pass
//! over the rows instead of one over the cells.
//!
//! Each row keeps its maximum log-weight and, relative to one shift for the whole grid — the
//! largest row maximum — Σ p and Σ c·p (p = e^(w − shift), c the column). With one shift, the
//! rows of a converged belief (at the floor, ~92 nats below the maximum) underflow whole and
//! cost a comparison instead of an `exp` per cell.
//!
//! Invariant: the moments are a function of the stored log-weights alone ([`all_row_stats`]),
//! so moments made inside the observation update (while the rows are in cache) are bit for
//! bit the ones a separate pass over the stored belief gives — after a motion step, a restore
//! or a reset the estimate recomputes them and gets the same numbers as a run that kept them.

use crate::fastmath;
use loci_core::{CellGrid, Estimate, PointM};
use rayon::prelude::*;

/// One row's maximum log-weight and, relative to the grid's shift, Σ p and Σ c·p.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct RowStats {
    pub max: f32,
    pub sum: f64,
    pub col_sum: f64,
}

/// Below this, [`fastmath::fast_exp`] gives exactly 0 (its own test, the same expression).
const EXP_ZERO_BELOW: f32 = -87.33;

/// The sums of one row relative to `shift` into `st` (whose `max` is the row's maximum): a row
/// whose maximum lies more than [`EXP_ZERO_BELOW`] below the shift adds exactly 0 per cell, so
/// it is (0, 0) without a pass.
pub(crate) fn row_sums(row: &[f32], shift: f32, st: &mut RowStats) {
    (st.sum, st.col_sum) = if st.max - shift < EXP_ZERO_BELOW {
        (0.0, 0.0)
    } else {
        fastmath::row_sums(row, shift)
    };
}

/// The grid's shift: the largest row maximum (−∞ when every cell is −∞).
pub(crate) fn shift(stats: &[RowStats]) -> f32 {
    stats
        .iter()
        .map(|r| r.max)
        .fold(f32::NEG_INFINITY, f32::max)
}

/// Every row's moments of `w` (rows of `cols` cells) into `out`, in parallel: the row maxima,
/// then the sums relative to the largest; returns the shift.
pub(crate) fn all_row_stats(w: &[f32], cols: usize, out: &mut Vec<RowStats>) -> f32 {
    let cols = cols.max(1);
    out.clear();
    w.par_chunks(cols)
        .map(|row| RowStats {
            max: fastmath::max(row),
            sum: 0.0,
            col_sum: 0.0,
        })
        .collect_into_vec(out);
    let s = shift(out);
    if s > f32::NEG_INFINITY {
        out.par_iter_mut()
            .zip(w.par_chunks(cols))
            .for_each(|(st, row)| row_sums(row, s, st));
    }
    s
}

/// Mean and mode of the belief `w − log_z` on `grid` from its rows' moments relative to
/// `shift` (`w` is read only for the position of the maximum within its row).
pub(crate) fn estimate(
    grid: &CellGrid,
    w: &[f32],
    log_z: f32,
    shift: f32,
    stats: &[RowStats],
) -> Estimate {
    let cols = grid.cols;
    let (mut sw, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
    let (mut best, mut best_row) = (f32::NEG_INFINITY, 0usize);
    // In row order, summed sequentially: deterministic for any scheduling.
    for (r, s) in stats.iter().enumerate() {
        if s.max > best {
            (best, best_row) = (s.max, r);
        }
        sw += s.sum;
        sx += s.col_sum;
        sy += s.sum * r as f64;
    }
    let scale = if shift > f32::NEG_INFINITY {
        f64::from(shift - log_z).exp()
    } else {
        0.0
    };
    let (sw, sx, sy) = (scale * sw, scale * sx, scale * sy);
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
