//! # loci-filter-particle
//!
//! Monte Carlo localization (a particle filter) on the same [`Filter`] trait as the
//! histogram filter, so any experiment can swap one for the other.
//!
//! * **State**: N particles, positions in the map's metric frame (`f64` metres) with
//!   log-weights; the cell each particle lies in is kept beside it.
//! * **Predict** moves every particle by the odometry plus independent Gaussian noise of
//!   σ = `sigma_n_m_per_sqrt_m`·√d metres per axis — the histogram filter's motion model
//!   without its grid (no bilinear diffusion, no skipped small blurs). Particles that leave
//!   the grid get weight zero.
//! * **Update** adds, to each particle, the log-likelihood of the cell it lies in: the cell
//!   log-likelihood the run computes once per step by the patch → cell maximum rule, so both
//!   filters see exactly the same likelihood field. Weights are renormalised; when the
//!   effective sample size (Σw)²/Σw² falls below `resample_ess_fraction`·N the particles are
//!   resampled systematically (one uniform offset, N evenly spaced pointers: low variance,
//!   unbiased — each particle's expected number of copies is N·w).
//! * **Collapse**: when an update rules out every particle, or a motion step takes every
//!   particle off the grid, the cloud is re-drawn uniformly over the grid (and, for an
//!   update, weighed by the same likelihood) — the particle analogue of the histogram
//!   filter's probability floor, which keeps a trace of mass in every cell for the same
//!   purpose; [`ParticleFilter::recoveries`] counts them. Only a likelihood that is −∞ on the
//!   whole grid is an error.
//! * **Recovery** (off by default): `roughening_k` > 0 jitters resampled particles by
//!   σ = K·E·N^(−1/2) per axis, E the cloud's extent along that axis (Gordon et al. 1993,
//!   d = 2); `uniform_fraction` > 0 re-draws that share of the particles uniformly over the
//!   grid at each resampling, so a filter locked on a wrong mode can find the right one.
//! * **Estimates** mean the same as the histogram filter's: the weighted mean of the particle
//!   positions; the mode is the centre of the cell with the most particle weight (the
//!   histogram's "most probable cell" applied to the particle density); mass within r of a
//!   point is the weight of particles in cells whose centre lies within r (the histogram's
//!   rule). [`Filter::log_belief`] renders that per-cell density.
//!
//! Key design decision: randomness is **counter-based** — every draw is a SplitMix64 hash of
//! (seed, step, particle index, purpose) — so the motion noise of particle i at step k does
//! not depend on how particles are split across threads: the same seed gives the same bits
//! on any number of threads, and predict and update run in parallel over fixed chunks of
//! particles whose partial sums are added in chunk order. Every buffer is sized when the
//! filter is built; no step allocates.
//!
//! Errors never corrupt the belief: a failed update leaves the weights as they were.

pub mod config;
mod state;
mod step;

pub use config::{ParticleConfig, path_seed};
use loci_core::{CellGrid, Estimate, Filter, FilterError, PointM, VectorM};
use rayon::prelude::*;

/// Odometry noise, m/√m (the histogram filter's, defined with the noise model in
/// `loci-core`).
pub use loci_core::motion::DEFAULT_SIGMA_N_M_PER_SQRT_M;

/// Default particle count.
pub const DEFAULT_PARTICLES: usize = 100_000;
/// Resample when the effective sample size drops below this fraction of N (a common
/// choice; Doucet & Johansen's tutorial uses N/2).
pub const DEFAULT_RESAMPLE_ESS_FRACTION: f64 = 0.5;
/// Largest particle count accepted (indices stay well inside `u32`).
pub const MAX_PARTICLES: usize = 1 << 30;
/// Particles per parallel chunk (fixed, so sums group the same on any thread count).
const CHUNK: usize = 8 * 1024;
/// Cell index of a particle off the grid.
const OFF_GRID: u32 = u32::MAX;

/// Options of the particle filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticleOptions {
    /// Number of particles N (≥ 1).
    pub particles: usize,
    /// Motion noise σ per √metre travelled, m/√m.
    pub sigma_n_m_per_sqrt_m: f64,
    /// Resample when ESS < this fraction of N, in (0, 1]; 1 resamples after every update.
    pub resample_ess_fraction: f64,
    /// Roughening constant K (0: off).
    pub roughening_k: f64,
    /// Share of particles re-drawn uniformly at each resampling, in [0, 1) (0: off).
    pub uniform_fraction: f64,
    /// Seed of every random draw.
    pub seed: u64,
}

impl Default for ParticleOptions {
    fn default() -> Self {
        ParticleOptions {
            particles: DEFAULT_PARTICLES,
            sigma_n_m_per_sqrt_m: DEFAULT_SIGMA_N_M_PER_SQRT_M,
            resample_ess_fraction: DEFAULT_RESAMPLE_ESS_FRACTION,
            roughening_k: 0.0,
            uniform_fraction: 0.0,
            seed: 0,
        }
    }
}

/// The initial belief (shared by every filter; defined with the motion model in `loci-core`).
pub use loci_core::motion::Prior;

/// Bytes a filter with `particles` particles over `cells` cells holds (its buffers).
pub fn bytes_for(particles: usize, cells: usize) -> u128 {
    // x, y, log-weights, their exp, scratch x, y, cumulative weights (f64 each), cells and scratch
    // cells (u32 each), plus the per-cell density and its touched list.
    particles as u128 * (7 * 8 + 2 * 4) + cells as u128 * 8 + particles as u128 * 4
}

/// SplitMix64: a well-spread 64-bit hash, the counter-based generator of every draw.
#[inline]
pub(crate) fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform in (0, 1) from a hash (53 bits, never 0).
#[inline]
fn unit(h: u64) -> f64 {
    ((h >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// Purposes of the draws (part of every counter, so streams never overlap).
#[derive(Clone, Copy)]
#[repr(u64)]
enum Draw {
    Prior = 1,
    Motion = 2,
    Resample = 3,
    Roughen = 4,
    Uniform = 5,
    Recover = 6,
    Belief = 7,
}

/// Two independent standard normals for (seed, step, index, purpose), by Box–Muller.
#[inline]
fn normals(seed: u64, step: u64, index: u64, what: Draw) -> (f64, f64) {
    let base = mix(seed ^ mix(step ^ mix(index ^ mix(what as u64))));
    let u1 = unit(mix(base));
    let u2 = unit(mix(base ^ 0xD1B5_4A32_D192_ED03));
    let r = (-2.0 * u1.ln()).sqrt();
    let t = std::f64::consts::TAU * u2;
    (r * t.cos(), r * t.sin())
}

/// Two uniforms in (0, 1) for (seed, step, index, purpose).
#[inline]
fn uniforms(seed: u64, step: u64, index: u64, what: Draw) -> (f64, f64) {
    let base = mix(seed ^ mix(step ^ mix(index ^ mix(what as u64))));
    (unit(mix(base)), unit(mix(base ^ 0xD1B5_4A32_D192_ED03)))
}

/// Runs `f(i, x, y, cell)` for every particle `i`, in parallel over fixed chunks.
fn par_each(
    xs: &mut [f64],
    ys: &mut [f64],
    cells: &mut [u32],
    f: impl Fn(usize, &mut f64, &mut f64, &mut u32) + Sync,
) {
    xs.par_chunks_mut(CHUNK)
        .zip(ys.par_chunks_mut(CHUNK))
        .zip(cells.par_chunks_mut(CHUNK))
        .enumerate()
        .for_each(|(ci, ((xs, ys), cs))| {
            for (k, ((x, y), c)) in xs
                .iter_mut()
                .zip(ys.iter_mut())
                .zip(cs.iter_mut())
                .enumerate()
            {
                f(ci * CHUNK + k, x, y, c);
            }
        });
}

/// Each particle's weight e^logw, made once per change of the particles by the first reader
/// (the effective sample size, resampling, the estimate, the density and the masses all read
/// it): the same `exp` of the same log-weight as each of them took before, so the same bits.
struct Weights {
    values: Vec<f64>,
    stale: bool,
}

impl Weights {
    fn refill(&mut self, logw: &[f64]) {
        if self.stale {
            self.values
                .par_chunks_mut(CHUNK)
                .zip(logw.par_chunks(CHUNK))
                .for_each(|(w, l)| w.iter_mut().zip(l).for_each(|(w, l)| *w = l.exp()));
            self.stale = false;
        }
    }
}

/// Per-cell particle weight (zero outside `touched`).
struct Density {
    values: Vec<f64>,
    touched: Vec<u32>,
    stale: bool,
}

/// The particle filter (see the crate docs).
pub struct ParticleFilter {
    grid: CellGrid,
    opts: ParticleOptions,
    x: Vec<f64>,
    y: Vec<f64>,
    cell: Vec<u32>,
    /// Normalised log-weights (log Σ exp = 0 over the particles with finite weight).
    logw: Vec<f64>,
    /// Scratch: new log-weights of an update, swapped in when it succeeds.
    logw_new: Vec<f64>,
    /// Scratch of resampling.
    x2: Vec<f64>,
    y2: Vec<f64>,
    cell2: Vec<u32>,
    cum: Vec<f64>,
    /// Per-cell particle weight, for the mode and the density image; refilled lazily by
    /// the first reader after a step (a step only marks it stale), so a step pays for it
    /// once, not once per motion and once per observation.
    density: std::sync::Mutex<Density>,
    /// e^logw, refilled lazily like the density (lock order: density, then weights).
    weights: std::sync::Mutex<Weights>,
    /// Motion steps so far (part of every draw's counter).
    steps: u64,
    /// Resamplings so far.
    resamplings: u64,
    /// Re-draws of the whole cloud after a collapse so far.
    recoveries: u64,
}

impl ParticleFilter {
    /// A filter over `grid` with `opts`, particles drawn from `prior`. Errors on an empty
    /// grid, N = 0 or above [`MAX_PARTICLES`], or options out of range.
    pub fn new(
        grid: CellGrid,
        opts: ParticleOptions,
        prior: Prior,
    ) -> Result<ParticleFilter, FilterError> {
        let bad = |name: &'static str, value: f64, why: &'static str| {
            Err(FilterError::BadParameter { name, value, why })
        };
        if grid.is_empty() || grid.len() >= OFF_GRID as usize {
            return bad(
                "cells",
                grid.len() as f64,
                "the grid must have between 1 and 2^32 - 1 cells",
            );
        }
        if opts.particles == 0 || opts.particles > MAX_PARTICLES {
            return bad(
                "particles",
                opts.particles as f64,
                "must be between 1 and 2^30",
            );
        }
        if !(opts.sigma_n_m_per_sqrt_m.is_finite() && opts.sigma_n_m_per_sqrt_m >= 0.0) {
            return bad(
                "sigma_n_m_per_sqrt_m",
                opts.sigma_n_m_per_sqrt_m,
                "must be finite and >= 0",
            );
        }
        if !(opts.resample_ess_fraction > 0.0 && opts.resample_ess_fraction <= 1.0) {
            return bad(
                "resample_ess_fraction",
                opts.resample_ess_fraction,
                "must be in (0, 1]",
            );
        }
        if !(opts.roughening_k.is_finite() && opts.roughening_k >= 0.0) {
            return bad("roughening_k", opts.roughening_k, "must be finite and >= 0");
        }
        if !(opts.uniform_fraction >= 0.0 && opts.uniform_fraction < 1.0) {
            return bad(
                "uniform_fraction",
                opts.uniform_fraction,
                "must be in [0, 1)",
            );
        }
        if let Prior::Gaussian { sigma_m, centre_m } = prior {
            if !(sigma_m.is_finite() && sigma_m > 0.0) {
                return bad("prior_sigma_m", sigma_m, "must be a positive finite number");
            }
            if grid.cell_of(centre_m).is_none() {
                return bad(
                    "prior centre",
                    centre_m.x,
                    "the start prior's centre lies outside the grid",
                );
            }
        }
        let n = opts.particles;
        let mut f = ParticleFilter {
            grid,
            opts,
            x: vec![0.0; n],
            y: vec![0.0; n],
            cell: vec![OFF_GRID; n],
            logw: vec![0.0; n],
            logw_new: vec![0.0; n],
            x2: vec![0.0; n],
            y2: vec![0.0; n],
            cell2: vec![OFF_GRID; n],
            cum: vec![0.0; n],
            density: std::sync::Mutex::new(Density {
                values: vec![0.0; grid.len()],
                touched: Vec::with_capacity(n),
                stale: true,
            }),
            weights: std::sync::Mutex::new(Weights {
                values: vec![0.0; n],
                stale: true,
            }),
            steps: 0,
            resamplings: 0,
            recoveries: 0,
        };
        f.draw_prior(prior);
        Ok(f)
    }

    fn cell_index(grid: &CellGrid, x: f64, y: f64) -> u32 {
        match grid.cell_of(PointM::new(x, y)) {
            Some((r, c)) => (r * grid.cols + c) as u32,
            None => OFF_GRID,
        }
    }

    fn draw_prior(&mut self, prior: Prior) {
        let g = self.grid;
        let b = g.bounds();
        let (w, h) = (b.max.x - b.min.x, b.max.y - b.min.y);
        let seed = self.opts.seed;
        let uniform_w = -(self.opts.particles as f64).ln();
        par_each(&mut self.x, &mut self.y, &mut self.cell, |i, x, y, c| {
            let i = i as u64;
            match prior {
                Prior::Uniform => {
                    let (u, v) = uniforms(seed, 0, i, Draw::Prior);
                    *x = b.min.x + u * w;
                    *y = b.min.y + v * h;
                    *c = Self::cell_index(&g, *x, *y);
                }
                Prior::Gaussian { centre_m, sigma_m } => {
                    // Redraw off-grid samples (bounded: the centre is on the grid, so
                    // each try lands on it with probability ≥ ~1/4); the last try
                    // falls back to the centre.
                    for attempt in 0..64u64 {
                        let (a, bb) = normals(seed, attempt, i, Draw::Prior);
                        let (px, py) = (centre_m.x + sigma_m * a, centre_m.y + sigma_m * bb);
                        let cell = Self::cell_index(&g, px, py);
                        if cell != OFF_GRID || attempt == 63 {
                            let (px, py, cell) = if cell == OFF_GRID {
                                (
                                    centre_m.x,
                                    centre_m.y,
                                    Self::cell_index(&g, centre_m.x, centre_m.y),
                                )
                            } else {
                                (px, py, cell)
                            };
                            *x = px;
                            *y = py;
                            *c = cell;
                            break;
                        }
                    }
                }
            }
        });
        self.logw.iter_mut().for_each(|w| *w = uniform_w);
    }

    /// The grid.
    pub fn grid(&self) -> &CellGrid {
        &self.grid
    }

    /// The options.
    pub fn options(&self) -> &ParticleOptions {
        &self.opts
    }

    /// Particle positions (x, y, metres) and normalised log-weights, for tests and
    /// diagnostics.
    pub fn particles(&self) -> (&[f64], &[f64], &[f64]) {
        (&self.x, &self.y, &self.logw)
    }

    /// Resamplings so far.
    pub fn resamplings(&self) -> u64 {
        self.resamplings
    }

    /// Re-draws of the whole cloud after a collapse so far (see [`ParticleFilter::update_from`]
    /// and [`ParticleFilter::predict_by`]).
    pub fn recoveries(&self) -> u64 {
        self.recoveries
    }

    /// Marks the per-cell density and the weights stale (after every change of the
    /// particles).
    fn particles_changed(&mut self) {
        match self.density.get_mut() {
            Ok(d) => d.stale = true,
            Err(p) => p.into_inner().stale = true,
        }
        match self.weights.get_mut() {
            Ok(w) => w.stale = true,
            Err(p) => p.into_inner().stale = true,
        }
    }

    /// The particles' weights e^logw, refilled when stale.
    fn weights(&self) -> std::sync::MutexGuard<'_, Weights> {
        let mut w = match self.weights.lock() {
            Ok(w) => w,
            Err(p) => p.into_inner(),
        };
        w.refill(&self.logw);
        w
    }

    /// [`Self::weights`] with exclusive access (no lock taken).
    fn weights_mut(&mut self) -> &[f64] {
        let w = match self.weights.get_mut() {
            Ok(w) => w,
            Err(p) => p.into_inner(),
        };
        w.refill(&self.logw);
        &w.values
    }

    /// The per-cell density, refilled from the particles when stale.
    fn density(&self) -> std::sync::MutexGuard<'_, Density> {
        // A poisoned lock means a reader panicked mid-refill; `stale` is still set then.
        let mut d = match self.density.lock() {
            Ok(d) => d,
            Err(p) => p.into_inner(),
        };
        if d.stale {
            let Density {
                values, touched, ..
            } = &mut *d;
            for &c in touched.iter() {
                values[c as usize] = 0.0;
            }
            touched.clear();
            let weights = self.weights();
            for ((&c, &l), &w) in self.cell.iter().zip(&self.logw).zip(&weights.values) {
                if c == OFF_GRID || l == f64::NEG_INFINITY {
                    continue;
                }
                let v = &mut values[c as usize];
                if *v == 0.0 {
                    touched.push(c);
                }
                *v += w;
            }
            d.stale = false;
        }
        d
    }

    /// Weighted mean and mode (infallible; [`Filter::estimate`] wraps it).
    fn estimate_inner(&self) -> Estimate {
        let weights = self.weights();
        let (sx, sy, sw) = self
            .x
            .par_chunks(CHUNK)
            .zip(self.y.par_chunks(CHUNK))
            .zip(weights.values.par_chunks(CHUNK))
            .map(|((xs, ys), ws)| {
                let mut a = (0.0, 0.0, 0.0);
                for ((&x, &y), &w) in xs.iter().zip(ys).zip(ws) {
                    a.0 += w * x;
                    a.1 += w * y;
                    a.2 += w;
                }
                a
            })
            .collect::<Vec<_>>()
            .into_iter()
            .fold((0.0, 0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
        drop(weights);
        let sw = sw.max(f64::MIN_POSITIVE);
        let mean_m = PointM::new(sx / sw, sy / sw);
        // The mode: the touched cell with the most weight (lowest index on ties).
        let density = self.density();
        let mut best = (f64::NEG_INFINITY, u32::MAX);
        for &c in &density.touched {
            let d = density.values[c as usize];
            if d > best.0 || (d == best.0 && c < best.1) {
                best = (d, c);
            }
        }
        let g = self.grid;
        let mode_m = if best.1 == u32::MAX {
            mean_m
        } else {
            let c = best.1 as usize;
            g.centre(c / g.cols, c % g.cols)
        };
        Estimate { mean_m, mode_m }
    }

    /// Mass of the particles in cells whose centre lies within `radius_m` of `point_m`.
    pub fn mass_within(&self, point_m: PointM, radius_m: f64) -> f64 {
        let mut out = [0.0];
        self.masses_within_into(point_m, &[radius_m], &mut out);
        out[0]
    }

    /// The masses within each of `radii_m` of `point_m` into `out` (over the common
    /// length), in one pass over the particles: each the same bits as [`Self::mass_within`]
    /// alone (the same particles added in the same order, per radius).
    pub fn masses_within_into(&self, point_m: PointM, radii_m: &[f64], out: &mut [f64]) {
        let g = self.grid;
        let r2: Vec<f64> = radii_m.iter().map(|r| r * r).collect();
        let weights = self.weights();
        let parts: Vec<Vec<f64>> = self
            .cell
            .par_chunks(CHUNK)
            .zip(weights.values.par_chunks(CHUNK))
            .map(|(cs, ws)| {
                let mut m = vec![0.0; r2.len()];
                for (&c, &w) in cs.iter().zip(ws) {
                    if c == OFF_GRID {
                        continue;
                    }
                    let c = c as usize;
                    let centre = g.centre(c / g.cols, c % g.cols);
                    let (dx, dy) = (centre.x - point_m.x, centre.y - point_m.y);
                    let d2 = dx * dx + dy * dy;
                    for (mi, &rr) in m.iter_mut().zip(&r2) {
                        if d2 <= rr {
                            *mi += w;
                        }
                    }
                }
                m
            })
            .collect();
        for (k, o) in out.iter_mut().enumerate().take(r2.len()) {
            *o = parts.iter().map(|p| p[k]).sum::<f64>().min(1.0);
        }
    }
}

impl Filter for ParticleFilter {
    fn name(&self) -> &str {
        loci_config::names::PARTICLE
    }

    fn predict(&mut self, odometry_m: VectorM) -> Result<(), FilterError> {
        self.predict_by(odometry_m)
    }

    fn update(&mut self, cell_ll: &[f32]) -> Result<(), FilterError> {
        self.update_from(cell_ll, "observation")
    }

    fn estimate(&self) -> Result<Estimate, FilterError> {
        Ok(self.estimate_inner())
    }

    fn mass_within(&self, point_m: PointM, radius_m: f64) -> Result<f64, FilterError> {
        Ok(ParticleFilter::mass_within(self, point_m, radius_m))
    }

    fn masses_within(
        &self,
        point_m: PointM,
        radii_m: &[f64],
        out: &mut [f64],
    ) -> Result<(), FilterError> {
        self.masses_within_into(point_m, radii_m, out);
        Ok(())
    }

    fn log_belief(&self, out: &mut Vec<f32>) -> bool {
        out.clear();
        out.resize(self.grid.len(), f32::NEG_INFINITY);
        let density = self.density();
        for &c in &density.touched {
            out[c as usize] = density.values[c as usize].ln() as f32;
        }
        true
    }
    fn set_log_belief(&mut self, log_p: &[f32]) -> Result<(), FilterError> {
        self.draw_from_cells(log_p)
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        Some(self.state_bytes())
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), FilterError> {
        self.restore_bytes(state)
    }
}

#[cfg(test)]
mod tests;
