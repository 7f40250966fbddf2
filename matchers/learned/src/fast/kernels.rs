//! The arithmetic of the fast scorer: the PCA basis of the map descriptors, the interval
//! bound of a chunk of pairs, the exact logit, and the small vector kernels under them.

use super::*;

/// PCA of the rows of `o` (`[n, d]`) on at most 16,384 evenly spaced rows: the mean and the
/// top `rank` eigenvectors of the covariance as rows.
pub(super) fn pca(o: &[f32], n: usize, d: usize, rank: usize) -> (Vec<f32>, Vec<f32>) {
    let mut mu = vec![0.0f64; d];
    if n == 0 || rank == 0 {
        return (vec![0.0; d], Vec::new());
    }
    let step = n.div_ceil(16_384).max(1);
    let rows: Vec<&[f32]> = (0..n)
        .step_by(step)
        .map(|i| &o[i * d..(i + 1) * d])
        .collect();
    for row in &rows {
        for (m, &x) in mu.iter_mut().zip(*row) {
            *m += f64::from(x);
        }
    }
    let m = rows.len() as f64;
    mu.iter_mut().for_each(|x| *x /= m);
    let mut cov = nalgebra::DMatrix::<f64>::zeros(d, d);
    let mut c = vec![0.0f64; d];
    for row in &rows {
        for (ci, (&x, &mm)) in c.iter_mut().zip(row.iter().zip(&mu)) {
            *ci = f64::from(x) - mm;
        }
        for i in 0..d {
            for j in i..d {
                cov[(i, j)] += c[i] * c[j];
            }
        }
    }
    for i in 0..d {
        for j in 0..i {
            cov[(i, j)] = cov[(j, i)];
        }
    }
    let eig = nalgebra::SymmetricEigen::new(cov);
    let mut order: Vec<usize> = (0..d).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let mut basis = vec![0.0f32; rank * d];
    for (t, &col) in order.iter().take(rank).enumerate() {
        for i in 0..d {
            basis[t * d + i] = eig.eigenvectors[(i, col)] as f32;
        }
    }
    // Re-orthonormalise in f32 (Gram–Schmidt) so the residual really is orthogonal.
    for t in 0..rank {
        for s in 0..t {
            let (head, tail) = basis.split_at_mut(t * d);
            let bs = &head[s * d..(s + 1) * d];
            let bt = &mut tail[..d];
            let proj: f64 = bs
                .iter()
                .zip(bt.iter())
                .map(|(&x, &y)| f64::from(x) * f64::from(y))
                .sum();
            for (y, &x) in bt.iter_mut().zip(bs) {
                *y -= (proj * f64::from(x)) as f32;
            }
        }
        let bt = &mut basis[t * d..(t + 1) * d];
        let norm = bt
            .iter()
            .map(|&x| f64::from(x) * f64::from(x))
            .sum::<f64>()
            .sqrt();
        if norm > 0.0 {
            bt.iter_mut()
                .for_each(|x| *x = (f64::from(*x) / norm) as f32);
        }
    }
    (mu.iter().map(|&x| x as f32).collect(), basis)
}

/// Survivors per annotation (bundle indices in `lo..hi` whose logit's upper bound reaches
/// `prune_below`). One dispatch per chunk: the slice helpers below inline into it and are
/// vectorised for the selected instruction set.
#[multiversion(targets("x86_64+avx2+fma"))]
pub(super) fn bound_chunk(
    map: &FastMap,
    head: &PlainHead,
    anns: &[PreparedAnnotation],
    prune_below: f32,
    lo: usize,
    hi: usize,
) -> Vec<Vec<u32>> {
    let (h, r) = (map.h, map.rank);
    let mut keep = vec![Vec::new(); anns.len()];
    let mut tmp = vec![0.0f32; h];
    let zero = vec![0.0f32; h];
    for b in lo..hi {
        let u = &map.u[b * h..(b + 1) * h];
        let y = &map.y[b * r..(b + 1) * r];
        let rho = map.rho[b];
        for (i, a) in anns.iter().enumerate() {
            let cross = if a.shared[b] {
                &a.cross[b * CROSS_FEATURES..(b + 1) * CROSS_FEATURES]
            } else {
                &[]
            };
            let ub = if r <= 2 {
                // The common case in one fused pass (no stores).
                let (y0, y1) = (
                    y.first().copied().unwrap_or(0.0),
                    y.get(1).copied().unwrap_or(0.0),
                );
                let a0 = if r > 0 { &a.a_mat[..h] } else { &zero[..] };
                let a1 = if r > 1 { &a.a_mat[h..2 * h] } else { &zero[..] };
                let fma = multiversion::target::target_cfg_f!(target_feature = "fma");
                let rows = Rows {
                    u,
                    base: &a.base,
                    a0,
                    a1,
                    e: &a.e,
                    w2: &head.w2,
                };
                if cross.is_empty() {
                    fused_bound::<false>(&rows, y0, y1, rho, [0.0; 4], &head.w_c_t, fma)
                } else {
                    let c = [cross[0], cross[1], cross[2], cross[3]];
                    fused_bound::<true>(&rows, y0, y1, rho, c, &head.w_c_t, fma)
                }
            } else {
                add2(&mut tmp, &a.base, u);
                for (t, &yt) in y.iter().enumerate() {
                    axpy(&mut tmp, yt, &a.a_mat[t * h..(t + 1) * h]);
                }
                add_cross(&mut tmp, cross, &head.w_c_t, h);
                relu_out(&tmp, &a.e, rho, &head.w2)
            } + head.b2;
            if ub >= prune_below {
                keep[i].push(b as u32);
            }
        }
    }
    keep
}

/// The per-unit rows the fused bound reads (all `[h]`).
pub(super) struct Rows<'a> {
    u: &'a [f32],
    base: &'a [f32],
    a0: &'a [f32],
    a1: &'a [f32],
    e: &'a [f32],
    w2: &'a [f32],
}

/// `Σⱼ w₂ⱼ·relu(uⱼ + baseⱼ + y₀a₀ⱼ + y₁a₁ⱼ + Σ_f c_f·W_c[f]ⱼ + eⱼρ)` in 8 lanes, the cross
/// term only when `CROSS`.
#[inline(always)]
pub(super) fn fused_bound<const CROSS: bool>(
    r: &Rows<'_>,
    y0: f32,
    y1: f32,
    rho: f32,
    c: [f32; 4],
    w_c_t: &[f32],
    fma: bool,
) -> f32 {
    // Fused multiply-adds where the selected target has them (one rounding instead of
    // two; `f32::mul_add` without hardware FMA would be a slow library call).
    let madd = |a: f32, b: f32, acc: f32| if fma { a.mul_add(b, acc) } else { a * b + acc };
    let h = r.u.len();
    let (wc0, wc1, wc2, wc3) = if CROSS && w_c_t.len() >= 4 * h {
        (
            &w_c_t[..h],
            &w_c_t[h..2 * h],
            &w_c_t[2 * h..3 * h],
            &w_c_t[3 * h..4 * h],
        )
    } else {
        (r.u, r.u, r.u, r.u)
    };
    let mut acc = [0.0f32; 8];
    let n8 = h / 8 * 8;
    for s in (0..n8).step_by(8) {
        let (u, b, a0, a1, e, w) = (
            &r.u[s..s + 8],
            &r.base[s..s + 8],
            &r.a0[s..s + 8],
            &r.a1[s..s + 8],
            &r.e[s..s + 8],
            &r.w2[s..s + 8],
        );
        let (q0, q1, q2, q3) = (
            &wc0[s..s + 8],
            &wc1[s..s + 8],
            &wc2[s..s + 8],
            &wc3[s..s + 8],
        );
        for l in 0..8 {
            let mut z = madd(y1, a1[l], madd(y0, a0[l], u[l] + b[l]));
            if CROSS {
                z = madd(
                    c[3],
                    q3[l],
                    madd(c[2], q2[l], madd(c[1], q1[l], madd(c[0], q0[l], z))),
                );
            }
            let z = madd(e[l], rho, z);
            acc[l] = madd(w[l], z.max(0.0), acc[l]);
        }
    }
    let mut tail = 0.0;
    for j in n8..h {
        let mut z = r.u[j] + r.base[j] + y0 * r.a0[j] + y1 * r.a1[j];
        if CROSS {
            z += c[0] * wc0[j] + c[1] * wc1[j] + c[2] * wc2[j] + c[3] * wc3[j];
        }
        tail += r.w2[j] * (z + r.e[j] * rho).max(0.0);
    }
    acc.iter().sum::<f32>() + tail
}

/// The exact logit of annotation `a` and bundle `b` given `z = M·o_b` (`[h]`).
pub(super) fn exact_logit(
    map: &FastMap,
    head: &PlainHead,
    a: &PreparedAnnotation,
    b: usize,
    z: &[f32],
) -> f32 {
    let h = map.h;
    let u = &map.u[b * h..(b + 1) * h];
    let mut tmp = vec![0.0f32; h];
    add2(&mut tmp, &a.v, u);
    for (t, &zj) in tmp.iter_mut().zip(z) {
        *t += zj;
    }
    if a.shared[b] {
        add_cross(
            &mut tmp,
            &a.cross[b * CROSS_FEATURES..(b + 1) * CROSS_FEATURES],
            &head.w_c_t,
            h,
        );
    }
    relu_out(&tmp, &a.zero, 0.0, &head.w2) + head.b2
}

#[inline(always)]
pub(super) fn add_cross(tmp: &mut [f32], cross: &[f32], w_c_t: &[f32], h: usize) {
    for (f, &cf) in cross.iter().enumerate() {
        if cf != 0.0 {
            axpy(tmp, cf, &w_c_t[f * h..(f + 1) * h]);
        }
    }
}

/// `Σⱼ w₂ⱼ·relu(xⱼ + eⱼ·ρ)` with `x` in `tmp`, in 8 lanes.
#[inline(always)]
pub(super) fn relu_out(tmp: &[f32], e: &[f32], rho: f32, w2: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    for ((x, e), w) in tmp
        .chunks_exact(8)
        .zip(e.chunks_exact(8))
        .zip(w2.chunks_exact(8))
    {
        for l in 0..8 {
            acc[l] += w[l] * (x[l] + e[l] * rho).max(0.0);
        }
    }
    let n8 = tmp.len() / 8 * 8;
    let mut tail = 0.0;
    for ((x, e), w) in tmp[n8..].iter().zip(&e[n8..]).zip(&w2[n8..]) {
        tail += w * (x + e * rho).max(0.0);
    }
    acc.iter().sum::<f32>() + tail
}

#[inline(always)]
pub(super) fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

#[inline(always)]
pub(super) fn add2(out: &mut [f32], a: &[f32], b: &[f32]) {
    for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
        *o = a + b;
    }
}

#[multiversion(targets("x86_64+avx2+fma"))]
pub(super) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f32 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}

pub(super) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}
