//! The filter's steps: the measurement update (weights from the per-cell log-likelihood,
//! with uniform re-draws), resampling when the effective sample size falls, and the motion
//! update by odometry.

use super::*;

impl ParticleFilter {
    /// Draws every particle uniformly over the grid into the scratch buffers (`x2`, `y2`,
    /// `cell2`) with uniform log-weights in `logw_new`; the draws are keyed by the recovery
    /// count.
    fn draw_uniform_scratch(&mut self) {
        let g = self.grid;
        let b = g.bounds();
        let (w, h) = (b.max.x - b.min.x, b.max.y - b.min.y);
        let (seed, k) = (self.opts.seed, self.recoveries);
        let uniform_w = -(self.opts.particles as f64).ln();
        par_each(&mut self.x2, &mut self.y2, &mut self.cell2, |i, x, y, c| {
            let (u, v) = uniforms(seed, k, i as u64, Draw::Recover);
            *x = b.min.x + u * w;
            *y = b.min.y + v * h;
            *c = Self::cell_index(&g, *x, *y);
        });
        self.logw_new.iter_mut().for_each(|l| *l = uniform_w);
    }

    /// Effective sample size (Σw)²/Σw² of the current weights.
    pub fn effective_sample_size(&self) -> f64 {
        let weights = self.weights();
        let (s, s2) = weights
            .values
            .par_chunks(CHUNK)
            .map(|c| c.iter().fold((0.0, 0.0), |(s, s2), &w| (s + w, s2 + w * w)))
            .collect::<Vec<_>>()
            .into_iter()
            .fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
        if s2 > 0.0 { s * s / s2 } else { 0.0 }
    }

    /// Systematic resampling of the particles by their weights, with one offset drawn from
    /// `(seed, resampling count)`; afterwards every weight is 1/N. Then roughening and
    /// uniform re-draws, when enabled. Public for tests of its unbiasedness.
    pub fn resample(&mut self) {
        let n = self.opts.particles;
        let seed = self.opts.seed;
        let r = self.resamplings;
        self.resamplings += 1;
        // Cumulative weights, sequentially (the same bits on any thread count).
        let mut cum = std::mem::take(&mut self.cum);
        let mut acc = 0.0;
        for (c, &w) in cum.iter_mut().zip(self.weights_mut()) {
            acc += w;
            *c = acc;
        }
        self.cum = cum;
        let total = acc.max(f64::MIN_POSITIVE);
        let (u0, _) = uniforms(seed, r, 0, Draw::Resample);
        let step = total / n as f64;
        let mut j = 0usize;
        for k in 0..n {
            let t = (u0 + k as f64) * step;
            while j + 1 < n && self.cum[j] < t {
                j += 1;
            }
            self.x2[k] = self.x[j];
            self.y2[k] = self.y[j];
            self.cell2[k] = self.cell[j];
        }
        std::mem::swap(&mut self.x, &mut self.x2);
        std::mem::swap(&mut self.y, &mut self.y2);
        std::mem::swap(&mut self.cell, &mut self.cell2);
        let uniform_w = -(n as f64).ln();
        self.logw.iter_mut().for_each(|w| *w = uniform_w);

        let g = self.grid;
        if self.opts.roughening_k > 0.0 {
            let ext = |v: &[f64]| {
                let (lo, hi) = v
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
                        (lo.min(x), hi.max(x))
                    });
                (hi - lo).max(0.0)
            };
            let scale = self.opts.roughening_k * (n as f64).powf(-0.5);
            let (sx, sy) = (scale * ext(&self.x), scale * ext(&self.y));
            par_each(&mut self.x, &mut self.y, &mut self.cell, |i, x, y, c| {
                let (a, b) = normals(seed, r, i as u64, Draw::Roughen);
                let (nx, ny) = (*x + sx * a, *y + sy * b);
                let nc = Self::cell_index(&g, nx, ny);
                // A jitter off the grid is not taken.
                if nc != OFF_GRID {
                    *x = nx;
                    *y = ny;
                    *c = nc;
                }
            });
        }
        if self.opts.uniform_fraction > 0.0 {
            // Every ⌈1/ε⌉-th particle, so the re-drawn share is spread over the whole set.
            let every = (1.0 / self.opts.uniform_fraction).ceil().max(1.0) as usize;
            let b = g.bounds();
            let (w, h) = (b.max.x - b.min.x, b.max.y - b.min.y);
            for i in (0..n).step_by(every) {
                let (u, v) = uniforms(seed, r, i as u64, Draw::Uniform);
                self.x[i] = b.min.x + u * w;
                self.y[i] = b.min.y + v * h;
                self.cell[i] = Self::cell_index(&g, self.x[i], self.y[i]);
            }
        }
        self.particles_changed();
    }

    /// Normalises `logw` in place by log-sum-exp; false when no particle has weight.
    fn normalise(logw: &mut [f64]) -> bool {
        let max = logw
            .par_chunks(CHUNK)
            .map(|c| c.iter().copied().fold(f64::NEG_INFINITY, f64::max))
            .collect::<Vec<_>>()
            .into_iter()
            .fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return false;
        }
        let sum: f64 = logw
            .par_chunks(CHUNK)
            .map(|c| c.iter().map(|&l| (l - max).exp()).sum::<f64>())
            .collect::<Vec<_>>()
            .into_iter()
            .sum();
        let log_z = max + sum.ln();
        logw.par_chunks_mut(CHUNK)
            .for_each(|c| c.iter_mut().for_each(|l| *l -= log_z));
        true
    }

    /// The observation update with the name of what produced the likelihood (for errors).
    pub fn update_from(&mut self, cell_ll: &[f32], source: &str) -> Result<(), FilterError> {
        let g = self.grid;
        if cell_ll.len() != g.len() {
            return Err(FilterError::LengthMismatch {
                expected: g.len(),
                found: cell_ll.len(),
            });
        }
        let bad: Option<usize> = self
            .logw_new
            .par_chunks_mut(CHUNK)
            .zip(self.logw.par_chunks(CHUNK))
            .zip(self.cell.par_chunks(CHUNK))
            .map(|((dst, lw), cs)| {
                let mut bad = None;
                for ((d, &l), &c) in dst.iter_mut().zip(lw).zip(cs) {
                    if c == OFF_GRID {
                        *d = f64::NEG_INFINITY;
                        continue;
                    }
                    let v = cell_ll[c as usize];
                    if v.is_nan() || v == f32::INFINITY {
                        bad = bad.or(Some(c as usize));
                        *d = f64::NEG_INFINITY;
                        continue;
                    }
                    *d = l + f64::from(v);
                }
                bad
            })
            .collect::<Vec<_>>()
            .into_iter()
            .flatten()
            .next();
        if let Some(cell) = bad {
            return Err(FilterError::InvalidLikelihood {
                cell,
                row: cell / g.cols,
                col: cell % g.cols,
                value: cell_ll[cell],
            });
        }
        if !Self::normalise(&mut self.logw_new) {
            // Every particle is ruled out: the cloud sits on a mode the observation rejects.
            // The histogram filter keeps a floor of probability in every cell for this; the
            // particle analogue is to re-draw the cloud uniformly (counted in `recoveries`)
            // and weigh the new particles. Only a likelihood that rules out the whole grid
            // is an error, and then nothing has changed.
            self.draw_uniform_scratch();
            for (d, &c) in self.logw_new.iter_mut().zip(&self.cell2) {
                *d = if c == OFF_GRID {
                    f64::NEG_INFINITY
                } else {
                    let v = cell_ll[c as usize];
                    if v.is_nan() || v == f32::INFINITY {
                        f64::NEG_INFINITY
                    } else {
                        *d + f64::from(v)
                    }
                };
            }
            if !Self::normalise(&mut self.logw_new) {
                return Err(FilterError::Collapsed {
                    source_name: source.to_owned(),
                });
            }
            self.recoveries += 1;
            std::mem::swap(&mut self.x, &mut self.x2);
            std::mem::swap(&mut self.y, &mut self.y2);
            std::mem::swap(&mut self.cell, &mut self.cell2);
        }
        std::mem::swap(&mut self.logw, &mut self.logw_new);
        self.particles_changed();
        if self.effective_sample_size()
            < self.opts.resample_ess_fraction * self.opts.particles as f64
        {
            self.resample();
        }
        self.particles_changed();
        Ok(())
    }

    /// The motion update (infallible unless every particle leaves the grid).
    pub fn predict_by(&mut self, odometry_m: VectorM) -> Result<(), FilterError> {
        if !(odometry_m.x.is_finite() && odometry_m.y.is_finite()) {
            return Err(FilterError::BadParameter {
                name: "odometry_m",
                value: if odometry_m.x.is_finite() {
                    odometry_m.y
                } else {
                    odometry_m.x
                },
                why: "an odometry step must be finite",
            });
        }
        self.steps += 1;
        let g = self.grid;
        let d_m = odometry_m.norm();
        let sigma = self.opts.sigma_n_m_per_sqrt_m * d_m.sqrt();
        let (seed, step) = (self.opts.seed, self.steps);
        // Into the scratch buffers, so that a failure (all mass off the grid) keeps the
        // belief as it was.
        self.x2
            .par_chunks_mut(CHUNK)
            .zip(self.y2.par_chunks_mut(CHUNK))
            .zip(self.cell2.par_chunks_mut(CHUNK))
            .zip(self.logw_new.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(ci, (((xs, ys), cs), ls))| {
                let base = ci * CHUNK;
                for k in 0..xs.len() {
                    let i = base + k;
                    let (a, b) = if sigma > 0.0 {
                        normals(seed, step, i as u64, Draw::Motion)
                    } else {
                        (0.0, 0.0)
                    };
                    let nx = self.x[i] + odometry_m.x + sigma * a;
                    let ny = self.y[i] + odometry_m.y + sigma * b;
                    xs[k] = nx;
                    ys[k] = ny;
                    let c = Self::cell_index(&g, nx, ny);
                    cs[k] = c;
                    ls[k] = if c == OFF_GRID {
                        f64::NEG_INFINITY
                    } else {
                        self.logw[i]
                    };
                }
            });
        if !Self::normalise(&mut self.logw_new) {
            // Every particle left the grid (a cloud on a wrong mode by the edge): re-drawn
            // uniformly, as after a collapsed update.
            self.draw_uniform_scratch();
            self.recoveries += 1;
        }
        std::mem::swap(&mut self.x, &mut self.x2);
        std::mem::swap(&mut self.y, &mut self.y2);
        std::mem::swap(&mut self.cell, &mut self.cell2);
        std::mem::swap(&mut self.logw, &mut self.logw_new);
        self.particles_changed();
        Ok(())
    }
}
