//! The filter's vectorised kernels over slices of `f32`, built on the branch-free `exp` and
//! `ln` of [`loci_core::fastmath`] (re-exported here; their accuracy tests are below):
//! `fast_exp` has a relative error below 2e-7 on [-87, 88] and returns 0 below -87.33 (where
//! f32 would be denormal) and for −∞; `fast_ln` an absolute error below 2e-7 for normal
//! positive inputs, −∞ for 0 and for denormals.

use multiversion::multiversion;

pub use loci_core::fastmath::{fast_exp, fast_ln};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_matches_std() {
        let mut worst = 0.0_f64;
        let mut x = -87.0_f32;
        while x < 88.0 {
            let (a, b) = (fast_exp(x) as f64, (x as f64).exp());
            worst = worst.max(((a - b) / b).abs());
            x += 0.0137;
        }
        assert!(worst < 3e-7, "worst relative error {worst}");
        assert_eq!(fast_exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(fast_exp(-100.0), 0.0);
        assert_eq!(fast_exp(0.0), 1.0);
    }

    #[test]
    fn skipped_blocks_give_the_bits_of_the_per_value_definitions() {
        // Runs of values far below the shift (whole blocks underflow), mixed blocks and a
        // ragged tail; linear values with runs of zeros for the logarithm.
        let mut state = 7u32;
        let mut rnd = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
        let logs: Vec<f32> = (0..1000)
            .map(|i| {
                if (i / 70) % 2 == 0 {
                    -92.1 - 5.0 * rnd()
                } else {
                    -90.0 * rnd()
                }
            })
            .collect();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for len in [1000, 999, 37, 5] {
            let x = &logs[..len];
            let mut got = vec![0.0; len];
            exp_into(x, 0.5, &mut got);
            let want: Vec<f32> = x.iter().map(|&v| fast_exp(v - 0.5)).collect();
            assert_eq!(bits(&got), bits(&want));
            let lin: Vec<f32> = want
                .iter()
                .map(|&v| if v < 1e-30 { 0.0 } else { v })
                .collect();
            let mut got = lin.clone();
            ln_in_place_floored(&mut got, -92.1);
            let want: Vec<f32> = lin.iter().map(|&v| fast_ln(v).max(-92.1)).collect();
            assert_eq!(bits(&got), bits(&want));
            // row_sums: one loop over the 8-value chunks, then the rest.
            let (mut p, mut cp) = ([0.0f32; LANES], [0.0f32; LANES]);
            let full = len / LANES * LANES;
            for (i, &v) in x[..full].iter().enumerate() {
                let e = fast_exp(v - 0.5);
                p[i % LANES] += e;
                cp[i % LANES] += e * ((i / LANES * LANES) as f32 + (i % LANES) as f32);
            }
            let mut sp: f64 = p.iter().map(|&a| a as f64).sum();
            let mut scp: f64 = cp.iter().map(|&a| a as f64).sum();
            for (i, &v) in x[full..].iter().enumerate() {
                let e = fast_exp(v - 0.5) as f64;
                sp += e;
                scp += e * (full + i) as f64;
            }
            let (gp, gcp) = row_sums(x, 0.5);
            assert_eq!(
                (gp.to_bits(), gcp.to_bits()),
                (sp.to_bits(), scp.to_bits()),
                "{len}"
            );
        }
    }

    #[test]
    fn ln_matches_std() {
        let mut worst = 0.0_f64;
        let mut x = 1.2e-38_f32;
        while x < 1e30 {
            let (a, b) = (fast_ln(x) as f64, (x as f64).ln());
            worst = worst.max((a - b).abs() / b.abs().max(1.0));
            x *= 1.0173;
        }
        assert!(worst < 3e-7, "worst error {worst}");
        assert_eq!(fast_ln(0.0), f32::NEG_INFINITY);
        assert_eq!(fast_ln(1.0), 0.0);
    }
}

// The kernels below are compiled twice by `multiversion`, for AVX2+FMA and for the baseline,
// and dispatched once at run time on the CPU's features (the macro's generated dispatch is
// the only unsafe code in this crate).

/// Values per block that the kernels below skip whole when every value in it gives a known
/// result (an `exp` that underflows to 0, an `ln` of 0 that the floor replaces): a converged
/// belief sits at the floor almost everywhere. A skipped block gets exactly what the
/// per-value code would give (the same test on the same expression), so results are the same
/// bits either way (tested).
const SKIP_BLOCK: usize = 32;

/// Below this argument [`fast_exp`] returns 0.
const EXP_ZERO_BELOW: f32 = -87.33;

/// Whether `v − shift < bound` for every value of `c` (no early exit: it vectorises).
#[inline(always)]
fn all_below(c: &[f32], shift: f32, bound: f32) -> bool {
    c.iter().fold(true, |a, &v| a & (v - shift < bound))
}

/// e^(x − shift) for every element of `src` into `dst` (over the common length).
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn exp_into(src: &[f32], shift: f32, dst: &mut [f32]) {
    let n = src.len().min(dst.len());
    let (src, dst) = (&src[..n], &mut dst[..n]);
    let mut d_blocks = dst.chunks_exact_mut(SKIP_BLOCK);
    let s_blocks = src.chunks_exact(SKIP_BLOCK);
    let s_rest = s_blocks.remainder();
    for (o, s) in (&mut d_blocks).zip(s_blocks) {
        if all_below(s, shift, EXP_ZERO_BELOW) {
            o.fill(0.0);
            continue;
        }
        for (o, &l) in o.iter_mut().zip(s) {
            *o = fast_exp(l - shift);
        }
    }
    for (o, &l) in d_blocks.into_remainder().iter_mut().zip(s_rest) {
        *o = fast_exp(l - shift);
    }
}

/// max(ln x, floor) in place (a zero or subnormal x gives `floor`).
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn ln_in_place_floored(xs: &mut [f32], floor: f32) {
    let mut blocks = xs.chunks_exact_mut(SKIP_BLOCK);
    for b in &mut blocks {
        if all_below(b, 0.0, f32::MIN_POSITIVE) {
            b.fill(fast_ln(0.0).max(floor));
            continue;
        }
        for v in b.iter_mut() {
            *v = fast_ln(*v).max(floor);
        }
    }
    for v in blocks.into_remainder() {
        *v = fast_ln(*v).max(floor);
    }
}

/// dst = a + b.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn add_into(a: &[f32], b: &[f32], dst: &mut [f32]) {
    for ((o, &x), &y) in dst.iter_mut().zip(a).zip(b) {
        *o = x + y;
    }
}

/// xs −= c.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn sub_in_place(xs: &mut [f32], c: f32) {
    for v in xs {
        *v -= c;
    }
}

/// dst += w · src (element-wise over the common length).
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn axpy(dst: &mut [f32], w: f32, src: &[f32]) {
    for (o, &v) in dst.iter_mut().zip(src) {
        *o += w * v;
    }
}

/// Width of the manual accumulators below; wide enough for AVX and a multiple of SSE.
const LANES: usize = 8;

/// Maximum of `xs` (−∞ for an empty slice; NaN inputs are ignored), vectorised.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn max(xs: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; LANES];
    let chunks = xs.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a = if v > *a { v } else { *a };
        }
    }
    let mut m = rest
        .iter()
        .fold(f32::NEG_INFINITY, |a, &v| if v > a { v } else { a });
    for a in acc {
        m = if a > m { a } else { m };
    }
    m
}

/// Σ xs, accumulated in `f32` lanes and returned as `f64`.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn sum(xs: &[f32]) -> f64 {
    let mut acc = [0.0f32; LANES];
    let chunks = xs.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    acc.iter().map(|&a| a as f64).sum::<f64>() + rest.iter().map(|&v| v as f64).sum::<f64>()
}

/// Σ e^(x − shift) over `xs`, vectorised.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn sum_exp(xs: &[f32], shift: f32) -> f64 {
    let mut acc = [0.0f32; LANES];
    let chunks = xs.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += fast_exp(v - shift);
        }
    }
    acc.iter().map(|&a| a as f64).sum::<f64>()
        + rest
            .iter()
            .map(|&v| fast_exp(v - shift) as f64)
            .sum::<f64>()
}

/// For one row of log-weights: (Σ p, Σ c·p) with p = e^(w − shift) and c the column index.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn row_sums(row: &[f32], shift: f32) -> (f64, f64) {
    let mut acc_p = [0.0f32; LANES];
    let mut acc_cp = [0.0f32; LANES];
    let chunks = row.chunks_exact(LANES);
    let rest = chunks.remainder();
    // Lane by lane in the same order as one loop over the 8-value chunks; a block whose every
    // e^(v − shift) underflows adds exactly 0 to every lane and is skipped.
    let per_block = SKIP_BLOCK / LANES;
    let mut k = 0;
    let full = row.len() / LANES;
    while k < full {
        let end = (k + per_block).min(full);
        let block = &row[k * LANES..end * LANES];
        if end - k == per_block && all_below(block, shift, EXP_ZERO_BELOW) {
            k = end;
            continue;
        }
        for (i, c) in block.chunks_exact(LANES).enumerate() {
            let base = ((k + i) * LANES) as f32;
            for (j, &v) in c.iter().enumerate() {
                let p = fast_exp(v - shift);
                acc_p[j] += p;
                acc_cp[j] += p * (base + j as f32);
            }
        }
        k = end;
    }
    let mut sp: f64 = acc_p.iter().map(|&a| a as f64).sum();
    let mut scp: f64 = acc_cp.iter().map(|&a| a as f64).sum();
    let n0 = row.len() - rest.len();
    for (j, &v) in rest.iter().enumerate() {
        let p = fast_exp(v - shift) as f64;
        sp += p;
        scp += p * (n0 + j) as f64;
    }
    (sp, scp)
}

/// True for NaN and +∞, the values a log-likelihood may not take.
#[inline(always)]
pub fn is_invalid_log(v: f32) -> bool {
    v.is_nan() || v == f32::INFINITY
}

/// True when some value is NaN or +∞ (not a valid log-likelihood), vectorised.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn any_invalid(xs: &[f32]) -> bool {
    let mut acc = [false; LANES];
    let chunks = xs.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a |= is_invalid_log(v);
        }
    }
    acc.iter().any(|&a| a) || rest.iter().any(|&v| is_invalid_log(v))
}

#[cfg(test)]
mod reduction_tests {
    use super::*;

    #[test]
    fn reductions_match_scalar_code() {
        let xs: Vec<f32> = (0..1003).map(|i| ((i * 37 % 101) as f32) * -0.3).collect();
        assert_eq!(max(&xs), 0.0);
        assert_eq!(max(&[]), f32::NEG_INFINITY);
        let s: f64 = xs.iter().map(|&v| v as f64).sum();
        assert!((sum(&xs) - s).abs() < 1e-3);
        let se: f64 = xs.iter().map(|&v| ((v + 1.0) as f64).exp()).sum();
        assert!((sum_exp(&xs, -1.0) / se - 1.0).abs() < 1e-6);
        assert!(!any_invalid(&xs));
        let mut bad = xs.clone();
        bad[1001] = f32::NAN;
        assert!(any_invalid(&bad));
        bad[1001] = f32::INFINITY;
        assert!(any_invalid(&bad));
        bad[1001] = f32::NEG_INFINITY;
        assert!(!any_invalid(&bad));
    }
}
