//! # loci-filter-histogram
//!
//! The histogram Bayes filter of the paper (§Path Experiment Setup): the belief is one
//! `f32` log-probability per cell of a [`CellGrid`] (~20 m cells over the whole area).
//!
//! * **Predict** shifts the belief by the odometry vector with bilinear interpolation
//!   (sub-cell shifts are real; mass leaving the grid is lost) and blurs it with a separable
//!   Gaussian of σ = `sigma_n_m_per_sqrt_m`·√d metres, skipped when σ is below
//!   `min_blur_cells` cells. Shift and blur are one separable convolution: per axis, the
//!   two-tap bilinear kernel convolved with the sampled Gaussian.
//! * **Update** adds a per-cell log-likelihood and renormalises by log-sum-exp.
//!
//! Note for users: a bilinear shift by a fractional `f` of a cell adds `f·(1 − f)` cell² of
//! variance per axis (numerical diffusion). With 10 m steps on 20 m cells that is 100 m² per
//! step, far more than the modelled odometry noise (0.141²·10 ≈ 0.2 m²); the paper's filter
//! behaves the same, and an observation model is what keeps the belief sharp.
//!
//! Key design decision: the state stays in the log domain (so peaked likelihoods never
//! underflow it), but the motion step runs in the linear domain relative to the most
//! probable cell, where convolution is a sum of products. After every motion step the
//! log-weights are floored at ln(1e-40) ≈ −92.1 nats below the most probable cell
//! ([`LOG_FLOOR_RELATIVE`]), so no cell underflows to −∞ and a belief converged on a wrong mode
//! can recover; the floor adds at most cells × 1e-40 of mass (cells an observation rules out,
//! −∞, stay −∞ until the next motion step). Every step works in a few cache-friendly passes, in parallel over
//! rows, with branch-free vectorised `exp`/`ln` ([`fastmath`]), and allocates nothing:
//! all buffers are sized when the filter is built.
//!
//! Errors never corrupt the belief: each step writes into scratch buffers and swaps them in
//! only when it succeeds.

pub mod config;
pub mod fastmath;
mod moments;

pub use config::HistogramConfig;

use fastmath::fast_exp;
use loci_core::{CellGrid, Estimate, Filter, FilterError, PointM, VectorM};
use rayon::prelude::*;

/// Row chunks of the parallel predict (see [`HistogramFilter::new`]).
const ROW_CHUNKS: usize = 128;

/// Source rows beyond its own a chunk of the motion step may read (the y kernel's length − 1)
/// for the single-pass motion step, at most; longer kernels (wide blurs) take two passes.
const FUSED_HALO_ROWS: usize = 4;

/// The halo the single-pass motion step allows a grid whose chunks hold `rows_per_chunk`
/// rows: a chunk computes its halo rows again, so at most a quarter of its own (below 4 rows
/// per chunk — grids of fewer than ~512 rows — every motion step takes two passes).
fn fused_halo(rows_per_chunk: usize) -> usize {
    (rows_per_chunk / 4).min(FUSED_HALO_ROWS)
}

/// Odometry noise and motion blur, m/√m (defined with the noise model in `loci-core`).
pub use loci_core::motion::DEFAULT_SIGMA_N_M_PER_SQRT_M;

/// Blur below this many cells is skipped (docs/method.md, "Motion").
pub const DEFAULT_MIN_BLUR_CELLS: f64 = 0.1;
/// After every motion update a cell's log-weight is at least ln(1e-40) relative to the most
/// probable cell before the update: the reference floors probabilities at 1e-40, so that a
/// belief that converged on a wrong mode can recover when later observations disagree.
/// Without the floor, cells more than ~87 nats below the maximum would underflow f32 and
/// become −∞ for ever. The floor adds at most cells × 1e-40 of mass. (Cells the likelihood
/// rules out, −∞, stay −∞ until the next motion update.)
pub const LOG_FLOOR_RELATIVE: f32 = -92.103_4;

/// Default σ of the Gaussian start prior ([`Prior::Gaussian`]), metres (for tracking
/// studies; the paper starts from a uniform prior); one value for every filter.
pub use loci_config::DEFAULT_PRIOR_SIGMA_M;

/// Elements per chunk of the flat passes (fits in L2 with room to spare).
const FLAT_CHUNK: usize = 16 * 1024;

/// Options of the histogram filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HistogramOptions {
    /// Motion blur σ per √metre travelled, m/√m.
    pub sigma_n_m_per_sqrt_m: f64,
    /// Blurs narrower than this many cells are skipped.
    pub min_blur_cells: f64,
}

impl Default for HistogramOptions {
    fn default() -> Self {
        HistogramOptions {
            sigma_n_m_per_sqrt_m: DEFAULT_SIGMA_N_M_PER_SQRT_M,
            min_blur_cells: DEFAULT_MIN_BLUR_CELLS,
        }
    }
}

/// The first bytes of a histogram filter's saved state ([`Filter::save_state`]), then
/// `cols`, `rows` (u32), `log_z`, `w_max` (f32) and every cell's weight (f32), little-endian.
const STATE_MAGIC: &[u8; 8] = b"LOCIHST1";

/// The initial belief (shared by every filter; defined with the motion model in `loci-core`).
pub use loci_core::motion::Prior;

/// The histogram filter (see the crate docs).
///
/// The belief is stored as unnormalised log-weights `w` with a scalar normaliser:
/// log p(cell) = w(cell) − `log_z`. Keeping the normaliser aside saves a full pass over the
/// grid in every step; every accessor applies it.
pub struct HistogramFilter {
    grid: CellGrid,
    opts: HistogramOptions,
    w: Vec<f32>,
    log_z: f32,
    w_max: f32,
    a: Vec<f32>,
    b: Vec<f32>,
    rows_per_chunk: usize,
    row_scratch: Vec<f32>,
    kx: Vec<f32>,
    ky: Vec<f32>,
    /// Each row's moments of `w` when `stats_valid` ([`moments`]): the observation update
    /// makes them as it writes the rows, so the estimate needs no pass over the cells.
    row_stats: Vec<moments::RowStats>,
    /// The shift the row sums are relative to (the largest row maximum).
    stats_shift: f32,
    stats_valid: bool,
}

/// A separable 1-D kernel: `weights[k]` moves mass by `first + k` cells.
struct Kernel<'a> {
    weights: &'a [f32],
    first: isize,
}

/// Builds the shift-and-blur kernel for a shift of `shift_cells` and an optional Gaussian
/// σ in cells into `out` (reusing its capacity). Returns the displacement of `out[0]`.
fn build_kernel(out: &mut Vec<f32>, shift_cells: f64, sigma_cells: Option<f64>) -> isize {
    out.clear();
    let i = shift_cells.floor();
    let f = shift_cells - i;
    let i = i as isize;
    match sigma_cells {
        None => {
            out.push((1.0 - f) as f32);
            out.push(f as f32);
            i
        }
        Some(sigma) => {
            let radius = (4.0 * sigma).ceil().max(1.0) as isize;
            let g = |t: isize| (-(t as f64).powi(2) / (2.0 * sigma * sigma)).exp();
            let norm: f64 = (-radius..=radius).map(g).sum();
            let gn = |t: isize| {
                if t.abs() > radius { 0.0 } else { g(t) / norm }
            };
            for d in (i - radius)..=(i + 1 + radius) {
                out.push(((1.0 - f) * gn(d - i) + f * gn(d - i - 1)) as f32);
            }
            i - radius
        }
    }
}

/// The rows of `dst` (grid rows `first ..`) convolved along y from the x-convolved source
/// rows (`source(row)`), then ln in place, floored; returns (Σ, max) of the linear values.
fn y_rows<'s>(
    dst: &mut [f32],
    cols: usize,
    first: usize,
    rows: usize,
    ky: &Kernel<'_>,
    source: impl Fn(usize) -> &'s [f32],
) -> (f64, f32) {
    let (mut sum, mut max) = (0.0_f64, 0.0_f32);
    for (ri, d_row) in dst.chunks_mut(cols).enumerate() {
        let r = (first + ri) as isize;
        d_row.fill(0.0);
        for (j, &wt) in ky.weights.iter().enumerate() {
            let src_r = r - (ky.first + j as isize);
            if wt == 0.0 || src_r < 0 || src_r >= rows as isize {
                continue;
            }
            fastmath::axpy(d_row, wt, source(src_r as usize));
        }
        sum += fastmath::sum(d_row);
        max = max.max(fastmath::max(d_row));
        fastmath::ln_in_place_floored(d_row, LOG_FLOOR_RELATIVE);
    }
    (sum, max)
}

/// The chunks' (Σ, max) added in chunk order, sequentially: the same bits for any scheduling
/// (a parallel `reduce` would add in a different order per run).
fn in_chunk_order(parts: Vec<(f64, f32)>) -> (f64, f32) {
    parts
        .into_iter()
        .fold((0.0_f64, 0.0_f32), |x, y| (x.0 + y.0, x.1.max(y.1)))
}

/// dst[c] = Σ_k w_k · src[c − d_k], zero outside.
#[inline]
fn convolve_row(src: &[f32], dst: &mut [f32], k: &Kernel<'_>) {
    dst.fill(0.0);
    let n = src.len() as isize;
    for (j, &w) in k.weights.iter().enumerate() {
        if w == 0.0 {
            continue;
        }
        let d = k.first + j as isize;
        let c0 = d.max(0);
        let c1 = (n + d).min(n);
        if c0 >= c1 {
            continue;
        }
        let (c0, c1) = (c0 as usize, c1 as usize);
        let s0 = (c0 as isize - d) as usize;
        fastmath::axpy(&mut dst[c0..c1], w, &src[s0..s0 + (c1 - c0)]);
    }
}

impl HistogramFilter {
    /// A filter over `grid` with `prior`.
    pub fn new(
        grid: CellGrid,
        opts: HistogramOptions,
        prior: Prior,
    ) -> Result<HistogramFilter, FilterError> {
        if !(opts.sigma_n_m_per_sqrt_m.is_finite() && opts.sigma_n_m_per_sqrt_m >= 0.0) {
            return Err(FilterError::BadParameter {
                name: "sigma_n_m_per_sqrt_m",
                value: opts.sigma_n_m_per_sqrt_m,
                why: "must be finite and >= 0",
            });
        }
        if grid.is_empty() {
            return Err(FilterError::BadParameter {
                name: "cells",
                value: 0.0,
                why: "the grid has no cell",
            });
        }
        let n = grid.len();
        // A fixed number of row chunks, set by the grid alone: the per-chunk partial sums are
        // added in chunk order, so the same chunks give the same bits on any number of
        // threads (a sweep's tasks on 1 CPU each reproduce a run on 16). 128 chunks keep up
        // to ~16 threads busy without tiny tasks.
        let rows_per_chunk = grid.rows.div_ceil(ROW_CHUNKS).max(1);
        let chunks = grid.rows.div_ceil(rows_per_chunk);
        let mut f = HistogramFilter {
            grid,
            opts,
            w: vec![0.0; n],
            log_z: 0.0,
            w_max: 0.0,
            // Per chunk, its rows and the halo of the single-pass motion step.
            a: vec![
                0.0;
                (chunks * (rows_per_chunk + fused_halo(rows_per_chunk)) * grid.cols).max(n)
            ],
            b: vec![0.0; n],
            rows_per_chunk,
            row_scratch: vec![0.0; chunks * grid.cols],
            kx: Vec::with_capacity(64),
            ky: Vec::with_capacity(64),
            row_stats: vec![moments::RowStats::default(); grid.rows],
            stats_shift: 0.0,
            stats_valid: false,
        };
        f.reset(prior)?;
        Ok(f)
    }

    /// Replaces the belief with `prior`.
    pub fn reset(&mut self, prior: Prior) -> Result<(), FilterError> {
        match prior {
            Prior::Uniform => {
                self.stats_valid = false;
                self.w.fill(0.0);
                self.w_max = 0.0;
                self.log_z = (self.grid.len() as f64).ln() as f32;
                Ok(())
            }
            Prior::Gaussian { centre_m, sigma_m } => {
                if !(sigma_m.is_finite() && sigma_m > 0.0) {
                    return Err(FilterError::BadParameter {
                        name: "prior sigma_m",
                        value: sigma_m,
                        why: "must be a positive finite number",
                    });
                }
                let g = self.grid;
                let ll: Vec<f32> = (0..g.len())
                    .map(|i| {
                        let d2 = (g.centre(i / g.cols, i % g.cols) - centre_m).norm_squared();
                        (-d2 / (2.0 * sigma_m * sigma_m)) as f32
                    })
                    .collect();
                self.w.fill(0.0);
                self.w_max = 0.0;
                self.log_z = 0.0;
                self.update_from(&ll, "gaussian prior")
            }
        }
    }

    /// The grid.
    pub fn grid(&self) -> &CellGrid {
        &self.grid
    }

    /// The options.
    pub fn options(&self) -> &HistogramOptions {
        &self.opts
    }

    /// Log-probability of cell `i` (row-major, see [`CellGrid`]).
    pub fn log_probability(&self, cell: usize) -> f32 {
        self.w[cell] - self.log_z
    }

    /// The belief: one log-probability per cell, row-major, written into `out` (resized
    /// to the number of cells).
    pub fn copy_log_probabilities(&self, out: &mut Vec<f32>) {
        out.clear();
        out.extend(self.w.iter().map(|&v| v - self.log_z));
    }

    /// Motion update with an explicit blur σ in cells (`None` = no blur), for benchmarks
    /// and studies; [`Filter::predict`] derives σ from the distance travelled.
    pub fn predict_with_blur(
        &mut self,
        odometry_m: VectorM,
        sigma_cells: Option<f64>,
    ) -> Result<(), FilterError> {
        let cs = self.grid.cell_size_m;
        // What the grid can represent: a shift or a blur wider than the grid moves every cell
        // off it (and its kernel would be as long as the number, not the grid). Refused before
        // any kernel is built.
        let span = (self.grid.cols + self.grid.rows) as f64;
        let (sx, sy) = (odometry_m.x / cs, odometry_m.y / cs);
        if !(sx.is_finite() && sy.is_finite() && sx.abs() <= span && sy.abs() <= span) {
            return Err(FilterError::BadParameter {
                name: "odometry_m",
                value: odometry_m.norm(),
                why: "a motion step longer than the grid (every cell would leave it)",
            });
        }
        if let Some(s) = sigma_cells
            && !(s.is_finite() && s <= span)
        {
            return Err(FilterError::BadParameter {
                name: "sigma_cells",
                value: s,
                why: "a motion blur wider than the grid (lower sigma_n_m_per_sqrt_m)",
            });
        }
        // The kernels' buffers are lent out for the passes (they borrow the filter) and put
        // back after: no allocation per step.
        let (mut kxw, mut kyw) = (std::mem::take(&mut self.kx), std::mem::take(&mut self.ky));
        let fx = build_kernel(&mut kxw, sx, sigma_cells);
        let fy = build_kernel(&mut kyw, sy, sigma_cells);
        let kx = Kernel {
            weights: &kxw,
            first: fx,
        };
        let ky = Kernel {
            weights: &kyw,
            first: fy,
        };
        let (total, lin_max) = if ky.weights.len() - 1 <= fused_halo(self.rows_per_chunk) {
            self.motion_one_pass(&kx, &ky)
        } else {
            self.motion_two_passes(&kx, &ky)
        };
        (self.kx, self.ky) = (kxw, kyw);
        if !(total > 0.0 && lin_max > 0.0) {
            return Err(FilterError::MassLeftGrid {
                dx_m: odometry_m.x,
                dy_m: odometry_m.y,
            });
        }
        std::mem::swap(&mut self.w, &mut self.b);
        self.log_z = total.ln() as f32;
        self.w_max = lin_max.ln();
        self.stats_valid = false;
        Ok(())
    }

    /// The motion step in one pass over the chunks of output rows: each chunk convolves along
    /// x the source rows it reads (its own and a halo of at most [`fused_halo`] rows, computed
    /// again by the neighbouring chunk) into its part of `a`, then along y into `b`, so the
    /// x-convolved grid never goes through memory. Every cell gets the same operations in the
    /// same order as in [`Self::motion_two_passes`] (the same bits; tested). Returns (Σ, max)
    /// of the linear values; `b` holds their logarithms, floored.
    fn motion_one_pass(&mut self, kx: &Kernel<'_>, ky: &Kernel<'_>) -> (f64, f32) {
        let (cols, rows, rpc) = (self.grid.cols, self.grid.rows, self.rows_per_chunk);
        let w_max = self.w_max;
        let taps = ky.weights.len();
        let w = &self.w;
        let parts = self
            .b
            .par_chunks_mut(rpc * cols)
            .zip(self.a.par_chunks_mut((rpc + fused_halo(rpc)) * cols))
            .zip(self.row_scratch.par_chunks_mut(cols))
            .enumerate()
            .map(|(ci, ((dst, xa), scratch))| {
                let n_out = dst.len() / cols;
                // Source rows src_lo .. src_lo + n_out + taps − 1 (those on the grid).
                let src_lo = (ci * rpc) as isize - ky.first - (taps as isize - 1);
                for k in 0..n_out + taps - 1 {
                    let sr = src_lo + k as isize;
                    if sr < 0 || sr >= rows as isize {
                        continue;
                    }
                    let sr = sr as usize;
                    fastmath::exp_into(&w[sr * cols..(sr + 1) * cols], w_max, scratch);
                    convolve_row(scratch, &mut xa[k * cols..(k + 1) * cols], kx);
                }
                let xa: &[f32] = xa;
                let source = |sr: usize| {
                    let k = (sr as isize - src_lo) as usize;
                    &xa[k * cols..(k + 1) * cols]
                };
                let first = ci * rpc;
                y_rows(dst, cols, first, rows, ky, source)
            })
            .collect::<Vec<(f64, f32)>>();
        in_chunk_order(parts)
    }

    /// The motion step in two passes (kernels longer than the one-pass halo): exp and the
    /// convolution along x, `w` → `a`; then along y, `a` → `b`, with ln in place while the
    /// row is in cache. Returns (Σ, max) of the linear values.
    fn motion_two_passes(&mut self, kx: &Kernel<'_>, ky: &Kernel<'_>) -> (f64, f32) {
        let (cols, rows) = (self.grid.cols, self.grid.rows);
        let chunk = self.rows_per_chunk * cols;
        let w_max = self.w_max;
        let n = self.w.len();
        self.a[..n]
            .par_chunks_mut(chunk)
            .zip(self.w.par_chunks(chunk))
            .zip(self.row_scratch.par_chunks_mut(cols))
            .for_each(|((dst, src), scratch)| {
                for (d_row, s_row) in dst.chunks_mut(cols).zip(src.chunks(cols)) {
                    fastmath::exp_into(s_row, w_max, scratch);
                    convolve_row(scratch, d_row, kx);
                }
            });
        let a = &self.a[..n];
        let rpc = self.rows_per_chunk;
        let parts = self
            .b
            .par_chunks_mut(chunk)
            .enumerate()
            .map(|(ci, dst)| {
                let source = |sr: usize| &a[sr * cols..(sr + 1) * cols];
                y_rows(dst, cols, ci * rpc, rows, ky, source)
            })
            .collect::<Vec<(f64, f32)>>();
        in_chunk_order(parts)
    }

    /// Observation update with a per-cell log-likelihood (see [`Filter::update`]); `source`
    /// names what produced it, for the error message.
    pub fn update_from(&mut self, cell_ll: &[f32], source: &str) -> Result<(), FilterError> {
        if cell_ll.len() != self.w.len() {
            return Err(FilterError::LengthMismatch {
                expected: self.w.len(),
                found: cell_ll.len(),
            });
        }
        // Pass 1: b = w + ll, validated, with each row's maximum while the row is in cache;
        // chunks of whole rows.
        let cols = self.grid.cols;
        let chunk = self.rows_per_chunk * cols;
        let checked: Result<(), usize> = self
            .b
            .par_chunks_mut(chunk)
            .zip(self.w.par_chunks(chunk))
            .zip(cell_ll.par_chunks(chunk))
            .zip(self.row_stats.par_chunks_mut(self.rows_per_chunk))
            .enumerate()
            .try_for_each(|(ci, (((dst, lp), ll), stats))| {
                if fastmath::any_invalid(ll) {
                    let off = ll
                        .iter()
                        .position(|&l| fastmath::is_invalid_log(l))
                        .unwrap_or(0);
                    return Err(ci * chunk + off);
                }
                fastmath::add_into(lp, ll, dst);
                for (row, st) in dst.chunks(cols).zip(stats.iter_mut()) {
                    st.max = fastmath::max(row);
                }
                Ok(())
            });
        if let Err(cell) = checked {
            // `b` and the row moments are scratch now; the belief `w` is untouched.
            self.stats_valid = false;
            return Err(FilterError::InvalidLikelihood {
                cell,
                row: cell / cols,
                col: cell % cols,
                value: cell_ll[cell],
            });
        }
        let m = moments::shift(&self.row_stats);
        if m == f32::NEG_INFINITY {
            self.stats_valid = false;
            return Err(FilterError::Collapsed {
                source_name: source.to_owned(),
            });
        }
        // Pass 2: each row's sums relative to the maximum (rows far below it underflow whole:
        // `moments`), then their total, in row order (the same bits for any scheduling).
        self.row_stats
            .par_chunks_mut(self.rows_per_chunk)
            .zip(self.b.par_chunks(chunk))
            .for_each(|(stats, rows)| {
                for (st, row) in stats.iter_mut().zip(rows.chunks(cols)) {
                    moments::row_sums(row, m, st);
                }
            });
        let sum: f64 = self.row_stats.iter().map(|r| r.sum).sum();
        self.stats_shift = m;
        std::mem::swap(&mut self.w, &mut self.b);
        self.w_max = m;
        self.log_z = m + sum.ln() as f32;
        self.stats_valid = true;
        // Keep the weights near zero so that f32 keeps its resolution after many updates
        // without a motion step in between (rare; one extra pass; the moments are then
        // remade from the shifted weights when next asked for).
        if m.abs() > 64.0 {
            self.w
                .par_chunks_mut(FLAT_CHUNK)
                .for_each(|c| fastmath::sub_in_place(c, m));
            self.w_max = 0.0;
            self.log_z -= m;
            self.stats_valid = false;
        }
        Ok(())
    }

    /// Total probability mass (1 up to rounding; exposed for tests and diagnostics).
    pub fn total_mass(&self) -> f64 {
        let log_z = self.log_z;
        self.w
            .par_chunks(FLAT_CHUNK)
            .map(|c| fastmath::sum_exp(c, log_z))
            .collect::<Vec<f64>>()
            .iter()
            .sum()
    }

    /// Mean and mode of the belief (infallible here; [`Filter::estimate`] wraps it): from the
    /// rows' moments the last observation update made, or a pass over the rows when the
    /// belief changed since (the same numbers either way; [`moments`]).
    pub fn estimate(&self) -> Estimate {
        if self.stats_valid {
            return moments::estimate(
                &self.grid,
                &self.w,
                self.log_z,
                self.stats_shift,
                &self.row_stats,
            );
        }
        let mut stats = Vec::with_capacity(self.grid.rows);
        let shift = moments::all_row_stats(&self.w, self.grid.cols, &mut stats);
        moments::estimate(&self.grid, &self.w, self.log_z, shift, &stats)
    }

    /// Mass of the cells whose centre lies within `radius_m` of `point_m` (infallible here;
    /// [`Filter::mass_within`] wraps it).
    pub fn mass_within(&self, point_m: PointM, radius_m: f64) -> f64 {
        let g = self.grid;
        let cs = g.cell_size_m;
        let to_idx = |v: f64, o: f64, n: usize| -> (usize, usize) {
            let lo = ((v - radius_m - o) / cs - 0.5).floor().max(0.0) as usize;
            let hi = (((v + radius_m - o) / cs - 0.5).ceil().max(-1.0) + 1.0) as usize;
            (lo.min(n), hi.min(n))
        };
        let (c0, c1) = to_idx(point_m.x, g.origin_m.x, g.cols);
        let (r0, r1) = to_idx(point_m.y, g.origin_m.y, g.rows);
        let r2 = radius_m * radius_m;
        let mut mass = 0.0_f64;
        for r in r0..r1 {
            let dy = g.origin_m.y + (r as f64 + 0.5) * cs - point_m.y;
            for c in c0..c1 {
                let dx = g.origin_m.x + (c as f64 + 0.5) * cs - point_m.x;
                if dx * dx + dy * dy <= r2 {
                    mass += fast_exp(self.w[r * g.cols + c] - self.log_z) as f64;
                }
            }
        }
        mass
    }
}

impl Filter for HistogramFilter {
    fn name(&self) -> &str {
        loci_config::names::HISTOGRAM
    }

    fn predict(&mut self, odometry_m: VectorM) -> Result<(), FilterError> {
        let d_m = odometry_m.norm();
        let sigma_cells = self.opts.sigma_n_m_per_sqrt_m * d_m.sqrt() / self.grid.cell_size_m;
        let blur = (sigma_cells >= self.opts.min_blur_cells).then_some(sigma_cells);
        self.predict_with_blur(odometry_m, blur)
    }

    fn update(&mut self, cell_ll: &[f32]) -> Result<(), FilterError> {
        self.update_from(cell_ll, "observation")
    }

    fn log_belief(&self, out: &mut Vec<f32>) -> bool {
        self.copy_log_probabilities(out);
        true
    }

    fn set_log_belief(&mut self, log_p: &[f32]) -> Result<(), FilterError> {
        self.w.fill(0.0);
        self.w_max = 0.0;
        self.log_z = 0.0;
        self.update_from(log_p, "the given belief")
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        let mut out = Vec::with_capacity(STATE_MAGIC.len() + 16 + 4 * self.w.len());
        out.extend_from_slice(STATE_MAGIC);
        out.extend_from_slice(&(self.grid.cols as u32).to_le_bytes());
        out.extend_from_slice(&(self.grid.rows as u32).to_le_bytes());
        out.extend_from_slice(&self.log_z.to_le_bytes());
        out.extend_from_slice(&self.w_max.to_le_bytes());
        for v in &self.w {
            out.extend_from_slice(&v.to_le_bytes());
        }
        Some(out)
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), FilterError> {
        let bad = |message: String| {
            FilterError::Component(loci_core::ComponentError::new(
                loci_config::names::HISTOGRAM,
                message,
            ))
        };
        let head = STATE_MAGIC.len() + 16;
        if state.len() < head || &state[..STATE_MAGIC.len()] != STATE_MAGIC {
            return Err(bad("the checkpoint holds no histogram filter state".into()));
        }
        let word = |i: usize| {
            let at = STATE_MAGIC.len() + 4 * i;
            [state[at], state[at + 1], state[at + 2], state[at + 3]]
        };
        let (cols, rows) = (u32::from_le_bytes(word(0)), u32::from_le_bytes(word(1)));
        if (cols as usize, rows as usize) != (self.grid.cols, self.grid.rows) {
            return Err(bad(format!(
                "the checkpoint's grid is {cols} × {rows} cells, this filter's {} × {}",
                self.grid.cols, self.grid.rows
            )));
        }
        if state.len() != head + 4 * self.w.len() {
            return Err(bad(format!(
                "the checkpoint's state has {} bytes, {} expected",
                state.len(),
                head + 4 * self.w.len()
            )));
        }
        let (log_z, w_max) = (f32::from_le_bytes(word(2)), f32::from_le_bytes(word(3)));
        for (w, b) in self.w.iter_mut().zip(state[head..].chunks_exact(4)) {
            *w = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        self.log_z = log_z;
        self.w_max = w_max;
        self.stats_valid = false;
        Ok(())
    }

    fn estimate(&self) -> Result<Estimate, FilterError> {
        Ok(HistogramFilter::estimate(self))
    }

    fn mass_within(&self, point_m: PointM, radius_m: f64) -> Result<f64, FilterError> {
        Ok(HistogramFilter::mass_within(self, point_m, radius_m))
    }
}

#[cfg(test)]
mod tests;
