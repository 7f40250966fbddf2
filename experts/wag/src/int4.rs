//! 4-bit patch storage ([`crate::Storage::Int4`]): half of int8's bytes per patch.
//!
//! Key decision: before rounding, every row — and each query — goes through one fixed
//! orthogonal map: random signs, then an orthonormal Walsh–Hadamard transform on blocks of
//! the coordinates. Backbone embeddings carry much of their norm in a few coordinates; with
//! one scale per row those would set the step and leave every other coordinate two or three
//! of the fifteen levels. After the map each coordinate is a signed mix of a whole block, so
//! the row's largest value is close to its typical one. Cosine similarity is unchanged by an
//! orthogonal map; only the rounding sees it.
//!
//! Layout: the rotated dimension is padded to a multiple of 64 with zeros; each group of 64
//! values is 32 bytes, byte k holding value k in its low nibble and value 32 + k in its high
//! one, as `code + 8` (`code ∈ [−7, 7]`, one scale per row: `value ≈ scale · code`). The query
//! is quantised to i16 and the products summed exactly in integers, then scaled.

use crate::{CHUNK_ROWS, Embeddings, EmbeddingsError, check_shapes, quantised_levels};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// Values per 32-byte group.
const GROUP: usize = 64;
/// Largest Walsh–Hadamard block.
const MAX_BLOCK: usize = 256;
/// Seed of the fixed random signs (part of the storage's definition).
const SIGN_SEED: u64 = 0x1417_4b17;

/// The fixed orthogonal map applied before rounding.
#[derive(Clone, Debug)]
struct Rotation {
    dim: usize,
    padded: usize,
    block: usize,
    signs: Vec<f32>,
}

impl Rotation {
    fn new(dim: usize) -> Rotation {
        let padded = dim.div_ceil(GROUP).max(1) * GROUP;
        // The largest power of two dividing `padded` (≥ 64, since `padded` is a multiple of
        // 64), at most MAX_BLOCK.
        let block = (1usize << padded.trailing_zeros()).min(MAX_BLOCK);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SIGN_SEED);
        let signs = (0..padded)
            .map(|_| if rng.random::<bool>() { 1.0 } else { -1.0 })
            .collect();
        Rotation {
            dim,
            padded,
            block,
            signs,
        }
    }

    /// `x` (length `dim`) mapped into `y` (length `padded`).
    fn apply(&self, x: &[f32], y: &mut [f32]) {
        y.fill(0.0);
        for ((v, &a), &s) in y.iter_mut().zip(x).zip(&self.signs) {
            *v = a * s;
        }
        let norm = 1.0 / (self.block as f32).sqrt();
        for b in y.chunks_exact_mut(self.block) {
            let mut h = 1;
            while h < b.len() {
                for pair in b.chunks_exact_mut(2 * h) {
                    let (lo, hi) = pair.split_at_mut(h);
                    for (p, q) in lo.iter_mut().zip(hi.iter_mut()) {
                        let (a, c) = (*p, *q);
                        *p = a + c;
                        *q = a - c;
                    }
                }
                h *= 2;
            }
            for v in b.iter_mut() {
                *v *= norm;
            }
        }
    }
}

/// The mean of the rows that are not missing (zeros when every row is).
fn mean_row(e: &Embeddings) -> Vec<f32> {
    let mut sum = vec![0.0f64; e.dim];
    let mut n = 0usize;
    for (i, row) in e.data.chunks_exact(e.dim).enumerate() {
        if e.missing.binary_search(&i).is_ok() {
            continue;
        }
        n += 1;
        for (s, &v) in sum.iter_mut().zip(row) {
            *s += f64::from(v);
        }
    }
    let n = n.max(1) as f64;
    sum.iter().map(|s| (s / n) as f32).collect()
}

/// Patch embeddings in 4 bits per value with one scale per row (see the module docs).
#[derive(Clone, Debug)]
pub struct Int4Embeddings {
    rows: usize,
    rotation: Rotation,
    /// The rows' mean (missing rows left out): codes hold each row less the mean.
    mean: Vec<f32>,
    codes: Vec<u8>,
    scales: Vec<f32>,
    missing: Vec<usize>,
}

impl Int4Embeddings {
    /// Rotates and quantises unit rows.
    pub fn from_f32(e: &Embeddings) -> Int4Embeddings {
        let rotation = Rotation::new(e.dim);
        let mean = mean_row(e);
        let row_bytes = rotation.padded / 2;
        let mut codes = vec![0x88u8; e.rows * row_bytes];
        let mut scales = vec![0.0f32; e.rows];
        codes
            .par_chunks_mut(row_bytes)
            .zip(e.data.par_chunks(e.dim))
            .zip(scales.par_iter_mut())
            .for_each_init(
                || (vec![0.0f32; e.dim], vec![0.0f32; rotation.padded]),
                |(x, y), ((packed, row), scale)| {
                    for ((v, &a), &m) in x.iter_mut().zip(row).zip(&mean) {
                        *v = a - m;
                    }
                    rotation.apply(x, y);
                    let m = y.iter().fold(0.0f32, |a, v| a.max(v.abs()));
                    if !(m > 0.0 && m.is_finite()) {
                        return;
                    }
                    *scale = m / 7.0;
                    let code = |v: f32| ((v / *scale).round().clamp(-7.0, 7.0) as i8 + 8) as u8;
                    for (g, bytes) in y.chunks_exact(GROUP).zip(packed.chunks_exact_mut(32)) {
                        let (lo, hi) = g.split_at(32);
                        for ((b, &l), &h) in bytes.iter_mut().zip(lo).zip(hi) {
                            *b = code(l) | (code(h) << 4);
                        }
                    }
                },
            );
        Int4Embeddings {
            rows: e.rows,
            rotation,
            mean,
            codes,
            scales,
            missing: e.missing.clone(),
        }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Dimension of the embeddings (before padding).
    pub fn dim(&self) -> usize {
        self.rotation.dim
    }

    /// Bytes held by the codes and scales.
    pub fn bytes(&self) -> usize {
        self.codes.len() + 4 * self.scales.len()
    }
}

/// Values per block of i16 accumulation in the AVX2 kernel: per lane 4 groups × 2 pairs ×
/// 15 · 127 · 2 < 2¹⁵.
const I16_GROUPS: usize = 4;

/// The rotated query as the kernels take it: i8 levels (`value ≈ scale · level`) and the
/// offset `8 · Σ levels` that the stored `code + 8` adds, and the (unrotated) query's dot
/// product with the rows' mean, which the codes leave out.
struct Query {
    levels: Vec<i8>,
    scale: f32,
    offset: i32,
    mean_dot: f32,
}

impl Query {
    fn new(levels: Vec<i8>, scale: f32, mean_dot: f32) -> Query {
        let offset = 8 * levels.iter().map(|&v| i32::from(v)).sum::<i32>();
        Query {
            levels,
            scale,
            offset,
            mean_dot,
        }
    }
}

/// The definition of a row's integer sum: `Σ_k q_k · nibble_k` over the stored nibbles (code
/// + 8), for the rows of `codes`, then `(sum − offset) · scale_row · q_scale + mean_dot`.
fn dot_rows_portable(codes: &[u8], scales: &[f32], query: &Query, out: &mut [f32]) {
    let (q, offset, q_scale) = (query.levels.as_slice(), query.offset, query.scale);
    let row_bytes = q.len() / 2;
    for ((o, row), &scale) in out
        .iter_mut()
        .zip(codes.chunks_exact(row_bytes))
        .zip(scales)
    {
        let mut total = 0i32;
        for (r32, q64) in row.chunks_exact(32).zip(q.chunks_exact(GROUP)) {
            let (ql, qh) = q64.split_at(32);
            for ((&b, &l), &h) in r32.iter().zip(ql).zip(qh) {
                total += i32::from(b & 15) * i32::from(l) + i32::from(b >> 4) * i32::from(h);
            }
        }
        *o = (total - offset) as f32 * scale * q_scale + query.mean_dot;
    }
}

/// [`dot_rows_portable`] with AVX2: per 32 bytes, two `vpmaddubsw` (nibble × i8 query, pairs
/// summed exactly in i16), summed in i16 over [`I16_GROUPS`] groups, widened by `vpmaddwd`.
/// Integer sums, so the same bits as the portable definition (tested).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn dot_rows_avx2(codes: &[u8], scales: &[f32], query: &Query, out: &mut [f32]) {
    use std::arch::x86_64::*;
    let load = |b: &[u8]| -> __m256i {
        let a: [u8; 32] = b.try_into().unwrap_or([0; 32]);
        bytemuck::cast(a)
    };
    let (q, offset, q_scale) = (query.levels.as_slice(), query.offset, query.scale);
    let q_bytes: &[u8] = bytemuck::cast_slice(q);
    let queries: Vec<(__m256i, __m256i)> = q_bytes
        .chunks_exact(GROUP)
        .map(|g| (load(&g[..32]), load(&g[32..])))
        .collect();
    let mask = _mm256_set1_epi8(15);
    let ones = _mm256_set1_epi16(1);
    let row_bytes = q.len() / 2;
    for ((o, row), &scale) in out
        .iter_mut()
        .zip(codes.chunks_exact(row_bytes))
        .zip(scales)
    {
        let mut acc = _mm256_setzero_si256();
        for (rows, qs) in row.chunks(32 * I16_GROUPS).zip(queries.chunks(I16_GROUPS)) {
            let mut sum16 = _mm256_setzero_si256();
            for (r32, &(ql, qh)) in rows.chunks_exact(32).zip(qs) {
                let b = load(r32);
                let lo = _mm256_and_si256(b, mask);
                let hi = _mm256_and_si256(_mm256_srli_epi16::<4>(b), mask);
                sum16 = _mm256_add_epi16(sum16, _mm256_maddubs_epi16(lo, ql));
                sum16 = _mm256_add_epi16(sum16, _mm256_maddubs_epi16(hi, qh));
            }
            acc = _mm256_add_epi32(acc, _mm256_madd_epi16(sum16, ones));
        }
        let lanes: [i32; 8] = bytemuck::cast(acc);
        let total: i32 = lanes.iter().sum();
        *o = (total - offset) as f32 * scale * q_scale + query.mean_dot;
    }
}

/// [`dot_rows_avx2`] where the CPU has AVX2, else [`dot_rows_portable`] (the same bits).
fn dot_rows_i4(codes: &[u8], scales: &[f32], query: &Query, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (detected just above), which is all that calling a
        // `#[target_feature(enable = "avx2")]` function requires; its body is safe code.
        #[allow(unsafe_code)]
        unsafe {
            dot_rows_avx2(codes, scales, query, out)
        };
        return;
    }
    dot_rows_portable(codes, scales, query, out);
}

/// The rotated query quantised to i8 with one scale (`value ≈ scale · q`, q ∈ [−127, 127]).
fn quantise_query_i8(q: &[f32]) -> (Vec<i8>, f32) {
    let (levels, scale) = quantised_levels(q, 127.0);
    (levels.map(|v| v as i8).collect(), scale)
}

/// Cosine similarities of the unit query `q` with every int4 row into `out` (NaN for
/// missing rows); errors on a length mismatch.
pub fn similarities_int4(
    patches: &Int4Embeddings,
    q: &[f32],
    out: &mut [f32],
) -> Result<(), EmbeddingsError> {
    check_shapes(q.len(), out.len(), patches.rotation.dim, patches.rows)?;
    let mut rotated = vec![0.0f32; patches.rotation.padded];
    patches.rotation.apply(q, &mut rotated);
    let (qi, q_scale) = quantise_query_i8(&rotated);
    let mean_dot = q
        .iter()
        .zip(&patches.mean)
        .map(|(&a, &b)| f64::from(a) * f64::from(b))
        .sum::<f64>() as f32;
    let query = Query::new(qi, q_scale, mean_dot);
    let row_bytes = patches.rotation.padded / 2;
    out.par_chunks_mut(CHUNK_ROWS)
        .zip(patches.codes.par_chunks(CHUNK_ROWS * row_bytes))
        .zip(patches.scales.par_chunks(CHUNK_ROWS))
        .for_each(|((o, rows), scales)| dot_rows_i4(rows, scales, &query, o));
    for &m in &patches.missing {
        out[m] = f32::NAN;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rotation_is_orthonormal_and_keeps_dot_products() {
        for dim in [3, 64, 100, 384, 512] {
            let r = Rotation::new(dim);
            assert!(r.padded.is_multiple_of(GROUP));
            assert!(r.padded >= dim && r.padded.is_multiple_of(r.block));
            let a: Vec<f32> = (0..dim)
                .map(|i| ((i * 7 % 13) as f32 - 6.0) / 5.0)
                .collect();
            let b: Vec<f32> = (0..dim)
                .map(|i| ((i * 5 % 11) as f32 - 5.0) / 3.0)
                .collect();
            let (mut ra, mut rb) = (vec![0.0; r.padded], vec![0.0; r.padded]);
            r.apply(&a, &mut ra);
            r.apply(&b, &mut rb);
            let dot = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f32>();
            let (want, got) = (dot(&a, &b), dot(&ra, &rb));
            assert!(
                (want - got).abs() < 1e-3 * (1.0 + want.abs()),
                "{dim}: {want} vs {got}"
            );
            assert!((dot(&a, &a) - dot(&ra, &ra)).abs() < 1e-3 * dot(&a, &a));
        }
    }

    #[test]
    fn int4_similarities_follow_their_definition_and_mark_missing_rows() {
        // The kernel against a direct f64 evaluation of the stored codes.
        let (rows, dim) = (37, 100);
        let mut data: Vec<f32> = (0..rows * dim)
            .map(|i| ((i * 2_654_435_761usize) % 1000) as f32 / 500.0 - 1.0)
            .collect();
        data[5 * dim..6 * dim].fill(f32::NAN);
        let e = Embeddings::new(rows, dim, data).unwrap();
        let q4 = Int4Embeddings::from_f32(&e);
        assert_eq!(q4.bytes(), rows * 64 + 4 * rows);
        let q: Vec<f32> = e.row(3).unwrap().to_vec();
        let mut out = vec![0.0; rows];
        similarities_int4(&q4, &q, &mut out).unwrap();
        assert!(out[5].is_nan());
        let q_mean: f64 = q.iter().zip(&q4.mean).map(|(a, b)| f64::from(a * b)).sum();
        let mut rq = vec![0.0; q4.rotation.padded];
        q4.rotation.apply(&q, &mut rq);
        let (qi, qs) = quantise_query_i8(&rq);
        let rb = q4.rotation.padded / 2;
        for r in (0..rows).filter(|&r| r != 5) {
            let bytes = &q4.codes[r * rb..(r + 1) * rb];
            let mut s = 0.0f64;
            for (g, chunk) in bytes.chunks(32).enumerate() {
                for (k, &b) in chunk.iter().enumerate() {
                    let lo = f64::from(b & 15) - 8.0;
                    let hi = f64::from(b >> 4) - 8.0;
                    s += lo * f64::from(qi[g * 64 + k]) + hi * f64::from(qi[g * 64 + 32 + k]);
                }
            }
            let want = s * f64::from(q4.scales[r]) * f64::from(qs) + q_mean;
            assert!((f64::from(out[r]) - want).abs() < 1e-5, "row {r}");
            let exact: f32 = e.row(r).unwrap().iter().zip(&q).map(|(a, b)| a * b).sum();
            assert!(
                (out[r] - exact).abs() < 0.06,
                "row {r}: {} vs {exact}",
                out[r]
            );
        }
        assert!((out[3] - 1.0).abs() < 0.03);
        assert!(matches!(
            similarities_int4(&q4, &q[..99], &mut out),
            Err(EmbeddingsError::QueryDimension { .. })
        ));
    }

    #[test]
    fn the_dispatched_kernel_gives_the_portable_definitions_bits() {
        // Codes of every nibble value and queries up to ±127, at three dimensions (one, four
        // and seven 64-value groups: the i16 blocks of the AVX2 kernel end inside a row).
        for groups in [1usize, 4, 7] {
            let (rows, d) = (23, groups * GROUP);
            let codes: Vec<u8> = (0..rows * d / 2).map(|i| (i * 37 % 256) as u8).collect();
            let scales: Vec<f32> = (0..rows).map(|r| 0.01 + r as f32 * 1e-3).collect();
            let q: Vec<i8> = (0..d)
                .map(|i| (((i * 91) % 255) as i32 - 127) as i8)
                .collect();
            let query = Query::new(q, 0.5, 0.25);
            let (mut a, mut b) = (vec![0.0f32; rows], vec![0.0f32; rows]);
            dot_rows_i4(&codes, &scales, &query, &mut a);
            dot_rows_portable(&codes, &scales, &query, &mut b);
            assert_eq!(a, b, "{groups} groups");
        }
    }
}
