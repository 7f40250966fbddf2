//! The particle filter's state for checkpoints (`Filter::save_state`/`restore_state`) and a
//! belief given as a grid (`Filter::set_log_belief`: particles drawn from it).
//!
//! State layout: the magic `LOCIPRT1`; `n`, `steps`, `resamplings`, `recoveries` (u64); then
//! `x`, `y`, `logw` (n f64 each) and `cell` (n u32), little-endian. The seed and the options
//! are the configuration's, so a filter built from the same configuration and given the
//! state continues bit for bit (every draw is a function of the seed and these counters).

use crate::{Draw, ParticleFilter, uniforms};
use loci_core::{ComponentError, FilterError};

const MAGIC: &[u8; 8] = b"LOCIPRT1";

fn bad(message: String) -> FilterError {
    FilterError::Component(ComponentError::new(loci_config::names::PARTICLE, message))
}

impl ParticleFilter {
    pub(crate) fn state_bytes(&self) -> Vec<u8> {
        let n = self.x.len();
        let mut out = Vec::with_capacity(MAGIC.len() + 32 + 28 * n);
        out.extend_from_slice(MAGIC);
        for v in [n as u64, self.steps, self.resamplings, self.recoveries] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for a in [&self.x, &self.y, &self.logw] {
            for v in a.iter() {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        for c in &self.cell {
            out.extend_from_slice(&c.to_le_bytes());
        }
        out
    }

    pub(crate) fn restore_bytes(&mut self, state: &[u8]) -> Result<(), FilterError> {
        let n = self.x.len();
        let head = MAGIC.len() + 32;
        if state.len() < head || &state[..MAGIC.len()] != MAGIC {
            return Err(bad("the checkpoint holds no particle filter state".into()));
        }
        let u64_at = |i: usize| {
            let at = MAGIC.len() + 8 * i;
            let mut b = [0u8; 8];
            b.copy_from_slice(&state[at..at + 8]);
            u64::from_le_bytes(b)
        };
        if u64_at(0) != n as u64 {
            return Err(bad(format!(
                "the checkpoint holds {} particles, this filter {n}",
                u64_at(0)
            )));
        }
        if state.len() != head + 28 * n {
            return Err(bad(format!(
                "the checkpoint's state has {} bytes, {} expected",
                state.len(),
                head + 28 * n
            )));
        }
        let max_cell = self.grid.len() as u32;
        let cells = &state[head + 24 * n..];
        if let Some(c) = cells
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .find(|&c| c >= max_cell && c != crate::OFF_GRID)
        {
            return Err(bad(format!("a particle's cell {c} is not on the grid")));
        }
        let f64s = &state[head..head + 24 * n];
        for (k, a) in [&mut self.x, &mut self.y, &mut self.logw]
            .into_iter()
            .enumerate()
        {
            for (v, b) in a
                .iter_mut()
                .zip(f64s[8 * n * k..8 * n * (k + 1)].chunks_exact(8))
            {
                let mut w = [0u8; 8];
                w.copy_from_slice(b);
                *v = f64::from_le_bytes(w);
            }
        }
        for (c, b) in self.cell.iter_mut().zip(cells.chunks_exact(4)) {
            *c = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        self.steps = u64_at(1);
        self.resamplings = u64_at(2);
        self.recoveries = u64_at(3);
        self.particles_changed();
        Ok(())
    }

    /// Draws every particle from the grid belief `log_p` (log-weights per cell, up to a
    /// constant): a cell by its weight, a point uniformly inside it; weights equal.
    pub(crate) fn draw_from_cells(&mut self, log_p: &[f32]) -> Result<(), FilterError> {
        let g = self.grid;
        if log_p.len() != g.len() {
            return Err(FilterError::LengthMismatch {
                expected: g.len(),
                found: log_p.len(),
            });
        }
        if log_p.iter().any(|v| v.is_nan() || *v == f32::INFINITY) {
            return Err(bad("the given belief holds NaN or +inf".into()));
        }
        let top = log_p.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        if top == f32::NEG_INFINITY {
            return Err(FilterError::Collapsed {
                source_name: "the given belief".into(),
            });
        }
        let mut cum = Vec::with_capacity(log_p.len());
        let mut total = 0.0f64;
        for &v in log_p {
            total += f64::from(v - top).exp();
            cum.push(total);
        }
        let (seed, counter) = (self.opts.seed, self.steps);
        let s = g.cell_size_m;
        for i in 0..self.x.len() {
            let (u, v) = uniforms(seed, counter, i as u64, Draw::Belief);
            let (w, _) = uniforms(seed, counter, i as u64 + (1 << 40), Draw::Belief);
            let c = cum.partition_point(|&c| c < u * total).min(g.len() - 1);
            let (row, col) = (c / g.cols, c % g.cols);
            self.x[i] = g.origin_m.x + (col as f64 + v) * s;
            self.y[i] = g.origin_m.y + (row as f64 + w) * s;
            self.cell[i] = c as u32;
        }
        let uniform_w = -(self.x.len() as f64).ln();
        self.logw.iter_mut().for_each(|w| *w = uniform_w);
        self.particles_changed();
        Ok(())
    }
}
