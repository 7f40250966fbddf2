//! Eq. 6 of the paper (§Baselines), the WAG expert's similarity → log-likelihood, shared by
//! the real expert and its simulator.

use crate::CHUNK_ROWS;
use loci_core::Evidence;
use rayon::prelude::*;

/// Eq. 6 with the ½: `patch_ll[p] = −½·((max − s_p)/σ)²` from the similarities `s` (in
/// place: `s` becomes the log-likelihood). A patch without a finite similarity (no imagery)
/// gets the mean log-likelihood of the others: the image expert says nothing about it either
/// way. Uninformative when no similarity is finite.
pub fn log_likelihood_in_place(s: &mut [f32], sigma: f64) -> Evidence {
    // In parallel chunks: the maximum and each patch's value do not depend on the order, and
    // the mean for absent patches is summed in patch order as before (the same bits).
    let max = s
        .par_chunks(CHUNK_ROWS)
        .map(|c| {
            c.iter()
                .copied()
                .filter(|v| v.is_finite())
                .fold(f32::NEG_INFINITY, f32::max)
        })
        .reduce(|| f32::NEG_INFINITY, f32::max);
    if max == f32::NEG_INFINITY {
        return Evidence::Uninformative;
    }
    let k = (0.5 / (sigma * sigma)) as f32;
    let absent: usize = s
        .par_chunks_mut(CHUNK_ROWS)
        .map(|c| {
            let mut absent = 0;
            for v in c.iter_mut() {
                let r = max - *v;
                if r.is_finite() {
                    *v = -k * r * r;
                } else {
                    *v = f32::NAN;
                    absent += 1;
                }
            }
            absent
        })
        .sum();
    if absent > 0 {
        let (sum, finite) = s
            .iter()
            .filter(|v| !v.is_nan())
            .fold((0.0f64, 0usize), |(a, n), &v| (a + f64::from(v), n + 1));
        let neutral = (sum / finite as f64) as f32;
        for v in s.iter_mut().filter(|v| v.is_nan()) {
            *v = neutral;
        }
    }
    Evidence::Informative
}
