//! City-wide scoring for inference: the classifier's head evaluated for K annotations
//! against every map bundle, exactly where it matters and bounded everywhere else.
//!
//! Key design decision: **exact scores only at or above the threshold**. The MSM expert
//! keeps only scores ≥ its matching threshold (0.8), so a pair whose score provably lies
//! below it needs no exact value. Per pair the head's first layer is
//! `z = v(p) + u(o) + M(p)·o + W_c·c` with `M = W_po ⊙ p` (BatchNorm folded in), and the
//! logit is `b₂ + Σⱼ w₂ⱼ·relu(zⱼ)`. The map descriptors are split once per map by a PCA
//! basis, `o = μ + Bᵀy + r` (rank `rank`, `r ⟂ B`), so
//! `M·o = M·μ + (M·Bᵀ)·y + M·r` with `|(M·r)ⱼ| ≤ ‖P⊥mⱼ‖·‖r‖` (Cauchy–Schwarz, `P⊥` the
//! projection off the basis). That bounds every `zⱼ` in an interval for `rank + 2`
//! multiply-adds per hidden unit instead of 128; `relu` is monotone, so the logit's upper
//! bound takes the interval's upper end where `w₂ⱼ > 0` and its lower end where `w₂ⱼ < 0`.
//! Pairs whose upper bound is below the threshold's logit (less a safety margin for f32
//! rounding, [`PRUNE_MARGIN_LOGIT`]) are written as 0; every other pair is evaluated exactly
//! (the full 128 × 128 product).
//!
//! The cross features are sparse: they are 0 unless the two bundles share a key. An
//! inverted index (key → the map's distinct values of that key → the bundles holding each)
//! gives, per annotation, exactly the bundles sharing one of its keys, and each distinct
//! map value is compared with the annotation's value once.
//!
//! Invariant: for every pair that is not pruned the score equals the per-pair forward pass
//! ([`crate::model::Classifier::probabilities`]) up to f32 rounding (tested within 1e-5).

use crate::encoder::{CachedEncoder, ValueEncoder};
use crate::features::CROSS_FEATURES;
use crate::model::{Classifier, ModelError};
use candle_core::Tensor;
use loci_core::TagBundle;
use loci_core::tags::{VOCABULARY, housenumbers_compatible};
use multiversion::multiversion;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

mod kernels;

use kernels::*;

/// Safety margin (logits) below the threshold before a pair is pruned. f32 rounding in the
/// bound's `rank + 6` terms per hidden unit is below 1e-3 logits for weights of the size
/// training produces; this margin is 50× that.
pub const PRUNE_MARGIN_LOGIT: f32 = 0.05;

/// Default rank of the PCA basis of the map descriptors. The bound's cost grows with the
/// rank, and so does the share of pairs it prunes; measured with `loci bench matcher --rank`
/// on the Helsinki-trained model (B = 28,582, threshold 0.8): rank 0 leaves 57 % of pairs to
/// the exact pass, rank 2 about 4–5 %, rank 16 4.3 %, rank 32 4.0 % — rank 2 is the fastest,
/// and ranks ≤ 2 take the fused single-pass kernel.
pub const DEFAULT_RANK: usize = 2;

/// Bundles per parallel work item of the bound.
const CHUNK: usize = 512;

/// Surviving pairs per matrix product of the exact pass.
const EXACT_BLOCK: usize = 8192;

/// The folded head as plain row-major arrays.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlainHead {
    /// Descriptor width d.
    pub d: usize,
    /// Hidden width h.
    pub h: usize,
    /// `W_p` `[h, d]`.
    pub w_p: Vec<f32>,
    /// `W_o` `[h, d]`.
    pub w_o: Vec<f32>,
    /// `W_po` `[h, d]`.
    pub w_po: Vec<f32>,
    /// `W_cᵀ` `[4, h]`.
    pub w_c_t: Vec<f32>,
    /// Bias `[h]`.
    pub bias: Vec<f32>,
    /// Output weights `[h]`.
    pub w2: Vec<f32>,
    /// Output bias.
    pub b2: f32,
}

impl PlainHead {
    /// Folds `model`'s head (evaluation mode): BatchNorm's running statistics go into the
    /// first layer, which is split by input block `[p, o, p⊙o, cross]`.
    pub fn fold(model: &Classifier) -> Result<PlainHead, ModelError> {
        let (w, b, scale, shift, w2, b2) = model.head_parts()?;
        let w = w.broadcast_mul(&scale.unsqueeze(1)?)?;
        let bias = ((b * &scale)? + shift)?;
        let d = model.dims().pooled();
        let h = model.dims().head;
        let flat = |t: Tensor| -> Result<Vec<f32>, ModelError> {
            Ok(t.contiguous()?.flatten_all()?.to_vec1::<f32>()?)
        };
        Ok(PlainHead {
            d,
            h,
            w_p: flat(w.narrow(1, 0, d)?)?,
            w_o: flat(w.narrow(1, d, d)?)?,
            w_po: flat(w.narrow(1, 2 * d, d)?)?,
            w_c_t: flat(w.narrow(1, 3 * d, CROSS_FEATURES)?.t()?)?,
            bias: flat(bias)?,
            w2: flat(w2)?,
            b2,
        })
    }
}

/// The distinct values of one key in the map and the bundles holding each.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct KeyPostings {
    /// Distinct values.
    values: Vec<String>,
    /// Their value embeddings `[values, D]`.
    emb: Vec<f32>,
    /// The same embeddings as sparse rows (`offsets` `[values + 1]`, column indices,
    /// values) when they are mostly zeros (hashed n-grams are), else empty.
    sparse_offsets: Vec<u32>,
    sparse_cols: Vec<u16>,
    sparse_vals: Vec<f32>,
    /// `(bundle, value id)`, ordered by bundle.
    postings: Vec<(u32, u32)>,
}

/// The map side, computed once per map: pooled descriptors, their share of the head's first
/// layer, their PCA split and the inverted key index.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FastMap {
    n: usize,
    d: usize,
    h: usize,
    rank: usize,
    /// Descriptors `[n, d]`.
    o: Vec<f32>,
    /// `W_o·o + bias` `[n, h]`.
    u: Vec<f32>,
    /// PCA mean `[d]`.
    mu: Vec<f32>,
    /// PCA basis rows `[rank, d]` (orthonormal).
    basis: Vec<f32>,
    /// Coefficients `[n, rank]`.
    y: Vec<f32>,
    /// Residual norms `[n]` (rounded up).
    rho: Vec<f32>,
    /// Per key index.
    keys: Vec<KeyPostings>,
}

/// Counts from one call, for benchmarks and logs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ScoreStats {
    /// Wall time preparing the annotations (descriptor share, sparse cross features), ms.
    pub annotations_ms: f64,
    /// Wall time of the bound over every pair, ms.
    pub bound_ms: f64,
    /// Wall time of the exact pass over the survivors, ms.
    pub exact_ms: f64,
    /// Pairs scored.
    pub pairs: usize,
    /// Pairs evaluated exactly (not pruned).
    pub exact: usize,
    /// Pairs with at least one shared key (non-zero cross features possible).
    pub sharing_a_key: usize,
}

impl FastMap {
    /// Prepares `bundles` whose pooled descriptors are `o` (`[n, d]`, row-major), values
    /// embedded with `enc`.
    pub fn new(
        head: &PlainHead,
        bundles: &[TagBundle],
        o: Vec<f32>,
        enc: &CachedEncoder,
        rank: usize,
    ) -> Result<FastMap, ModelError> {
        let (n, d, h) = (bundles.len(), head.d, head.h);
        if o.len() != n * d {
            return Err(ModelError::Store(format!(
                "{} descriptor entries for {n} bundles of width {d}",
                o.len()
            )));
        }
        let rank = rank.min(d);
        let mut u = vec![0.0f32; n * h];
        u.par_chunks_mut(h).zip(o.par_chunks(d)).for_each(|(u, o)| {
            for (j, uj) in u.iter_mut().enumerate() {
                *uj = head.bias[j] + dot(&head.w_o[j * d..(j + 1) * d], o);
            }
        });
        let (mu, basis) = pca(&o, n, d, rank);
        let split: Vec<(Vec<f32>, f32)> = o
            .par_chunks(d)
            .map(|o| {
                let c: Vec<f64> = o
                    .iter()
                    .zip(&mu)
                    .map(|(&x, &m)| f64::from(x) - f64::from(m))
                    .collect();
                let mut r = c.clone();
                let mut y = vec![0.0f32; rank];
                for (t, yt) in y.iter_mut().enumerate() {
                    let bt = &basis[t * d..(t + 1) * d];
                    *yt = c
                        .iter()
                        .zip(bt)
                        .map(|(&x, &b)| x * f64::from(b))
                        .sum::<f64>() as f32;
                    for (ri, &b) in r.iter_mut().zip(bt) {
                        *ri -= f64::from(*yt) * f64::from(b);
                    }
                }
                let norm = r.iter().map(|x| x * x).sum::<f64>().sqrt();
                (y, (norm * (1.0 + 1e-6) + 1e-7) as f32)
            })
            .collect();
        let y: Vec<f32> = split.iter().flat_map(|(y, _)| y.iter().copied()).collect();
        let rho: Vec<f32> = split.iter().map(|&(_, r)| r).collect();
        let mut keys = vec![KeyPostings::default(); VOCABULARY.len()];
        let mut ids: Vec<std::collections::HashMap<&str, u32>> =
            vec![Default::default(); VOCABULARY.len()];
        for (bi, b) in bundles.iter().enumerate() {
            for tag in b.tags() {
                let k = usize::from(tag.key_index);
                let kp = &mut keys[k];
                let id = *ids[k].entry(tag.value.as_str()).or_insert_with(|| {
                    kp.values.push(tag.value.clone());
                    (kp.values.len() - 1) as u32
                });
                kp.postings.push((bi as u32, id));
            }
        }
        let dim = enc.dim();
        for kp in &mut keys {
            kp.emb = Vec::with_capacity(kp.values.len() * dim);
            for v in &kp.values {
                kp.emb.extend_from_slice(&enc.get(v)?);
            }
            let nonzero = kp.emb.iter().filter(|&&x| x != 0.0).count();
            if dim <= usize::from(u16::MAX) && nonzero * 4 < kp.emb.len() {
                kp.sparse_offsets.push(0);
                for row in kp.emb.chunks_exact(dim.max(1)) {
                    for (c, &x) in row.iter().enumerate() {
                        if x != 0.0 {
                            kp.sparse_cols.push(c as u16);
                            kp.sparse_vals.push(x);
                        }
                    }
                    kp.sparse_offsets.push(kp.sparse_cols.len() as u32);
                }
                kp.emb = Vec::new();
            }
        }
        Ok(FastMap {
            n,
            d,
            h,
            rank,
            o,
            u,
            mu,
            basis,
            y,
            rho,
            keys,
        })
    }

    /// Number of bundles.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for an empty map.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The PCA rank.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Scores annotations (tag bundles `annotations`, pooled descriptors `p` `[K, d]`)
    /// against every bundle into `out` (`[K, n]`, row-major). Pairs whose score is provably
    /// below `threshold` are written as 0; all others exactly. `threshold ≤ 0` scores every
    /// pair exactly.
    pub fn score(
        &self,
        head: &PlainHead,
        annotations: &[TagBundle],
        p: &[f32],
        enc: &CachedEncoder,
        threshold: f32,
        out: &mut [f32],
    ) -> Result<ScoreStats, ModelError> {
        let (n, d, h) = (self.n, self.d, self.h);
        let k = annotations.len();
        if p.len() != k * d || out.len() != k * n || head.d != d || head.h != h {
            return Err(ModelError::Store(format!(
                "fast scoring: {k} annotations, {} descriptor entries, {} output entries for {n} bundles",
                p.len(),
                out.len()
            )));
        }
        let prune_below = if threshold > 0.0 && threshold < 1.0 {
            (threshold / (1.0 - threshold)).ln() - PRUNE_MARGIN_LOGIT
        } else if threshold >= 1.0 {
            f32::INFINITY
        } else {
            f32::NEG_INFINITY
        };
        let t0 = std::time::Instant::now();
        let anns: Vec<PreparedAnnotation> = annotations
            .par_iter()
            .enumerate()
            .map(|(i, a)| self.prepare_annotation(head, a, &p[i * d..(i + 1) * d], enc))
            .collect::<Result<_, _>>()?;
        let sharing: usize = anns
            .iter()
            .map(|a| a.shared.iter().filter(|&&s| s).count())
            .sum();
        let t1 = t0.elapsed();
        // Stage 1: the bound over every pair; survivors per annotation.
        let n_chunks = n.div_ceil(CHUNK);
        let survivors: Vec<Vec<Vec<u32>>> = (0..n_chunks)
            .into_par_iter()
            .map(|c| {
                let lo = c * CHUNK;
                let hi = (lo + CHUNK).min(n);
                if prune_below == f32::NEG_INFINITY {
                    return vec![(lo as u32..hi as u32).collect(); k];
                }
                bound_chunk(self, head, &anns, prune_below, lo, hi)
            })
            .collect();
        let t2 = t0.elapsed();
        // Stage 2: the survivors exactly, as one matrix product per annotation and block.
        out.fill(0.0);
        let mut exact = 0;
        for (i, a) in anns.iter().enumerate() {
            let list: Vec<u32> = survivors
                .iter()
                .flat_map(|c| c[i].iter().copied())
                .collect();
            exact += list.len();
            let mt = Tensor::from_slice(&a.mt, (d, h), &candle_core::Device::Cpu)?;
            let row = &mut out[i * n..(i + 1) * n];
            for block in list.chunks(EXACT_BLOCK) {
                let mut gathered = Vec::with_capacity(block.len() * d);
                for &b in block {
                    let b = b as usize;
                    gathered.extend_from_slice(&self.o[b * d..(b + 1) * d]);
                }
                let os = Tensor::from_vec(gathered, (block.len(), d), &candle_core::Device::Cpu)?;
                let z = os.matmul(&mt)?.flatten_all()?.to_vec1::<f32>()?; // [m, h]
                let logits: Vec<f32> = block
                    .par_iter()
                    .zip(z.par_chunks_exact(h))
                    .map(|(&b, z)| exact_logit(self, head, a, b as usize, z))
                    .collect();
                for (&b, l) in block.iter().zip(logits) {
                    row[b as usize] = sigmoid(l);
                }
            }
        }
        let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
        Ok(ScoreStats {
            annotations_ms: ms(t1),
            bound_ms: ms(t2 - t1),
            exact_ms: ms(t0.elapsed() - t2),
            pairs: k * n,
            exact,
            sharing_a_key: sharing,
        })
    }

    fn prepare_annotation(
        &self,
        head: &PlainHead,
        a: &TagBundle,
        p: &[f32],
        enc: &CachedEncoder,
    ) -> Result<PreparedAnnotation, ModelError> {
        let (n, d, h, r) = (self.n, self.d, self.h, self.rank);
        // v = W_p·p; M = W_po ⊙ p, kept transposed for the exact product.
        let v: Vec<f32> = (0..h)
            .map(|j| dot(&head.w_p[j * d..(j + 1) * d], p))
            .collect();
        let mut mt = vec![0.0f32; d * h];
        for j in 0..h {
            for kk in 0..d {
                mt[kk * h + j] = head.w_po[j * d + kk] * p[kk];
            }
        }
        // base = v + M·μ; A = M·Bᵀ; e = sign(w₂)·‖P⊥ mⱼ‖.
        let mut base = v.clone();
        let mut a_mat = vec![0.0f32; r * h];
        let mut e = vec![0.0f32; h];
        for j in 0..h {
            let m: Vec<f64> = (0..d).map(|kk| f64::from(mt[kk * h + j])).collect();
            base[j] += m
                .iter()
                .zip(&self.mu)
                .map(|(x, &y)| x * f64::from(y))
                .sum::<f64>() as f32;
            let mut res = m.clone();
            for t in 0..r {
                let bt = &self.basis[t * d..(t + 1) * d];
                let at: f64 = m.iter().zip(bt).map(|(x, &y)| x * f64::from(y)).sum();
                a_mat[t * h + j] = at as f32;
                for (ri, &bv) in res.iter_mut().zip(bt) {
                    *ri -= at * f64::from(bv);
                }
            }
            let s = res.iter().map(|x| x * x).sum::<f64>().sqrt() * (1.0 + 1e-6);
            e[j] = if head.w2[j] >= 0.0 {
                s as f32
            } else {
                -(s as f32)
            };
        }
        // Sparse cross features over the bundles sharing a key with the annotation.
        let mut cmax = vec![0.0f32; n];
        let mut csum = vec![0.0f32; n];
        let mut cnt = vec![0u16; n];
        let mut cross = vec![0.0f32; n * CROSS_FEATURES];
        let mut shared = vec![false; n];
        for tag in a.tags() {
            let kp = &self.keys[usize::from(tag.key_index)];
            if kp.postings.is_empty() {
                continue;
            }
            let ea = enc.get(&tag.value)?;
            let cos = kp.cosines(&ea);
            let is_name = tag.key() == "name";
            let hn: Option<Vec<bool>> = (tag.key() == "addr:housenumber").then(|| {
                kp.values
                    .iter()
                    .map(|val| housenumbers_compatible(&tag.value, val))
                    .collect()
            });
            for &(b, id) in &kp.postings {
                let (b, id) = (b as usize, id as usize);
                let c = cos[id];
                cmax[b] = if cnt[b] == 0 { c } else { cmax[b].max(c) };
                csum[b] += c;
                cnt[b] += 1;
                shared[b] = true;
                if is_name {
                    cross[b * CROSS_FEATURES + 2] = c;
                }
                if let Some(hn) = &hn {
                    cross[b * CROSS_FEATURES + 3] = f32::from(u8::from(hn[id]));
                }
            }
        }
        for b in 0..n {
            if cnt[b] > 0 {
                cross[b * CROSS_FEATURES] = cmax[b];
                cross[b * CROSS_FEATURES + 1] = csum[b] / f32::from(cnt[b]);
            }
        }
        Ok(PreparedAnnotation {
            v,
            mt,
            base,
            a_mat,
            e,
            cross,
            shared,
            zero: vec![0.0; h],
        })
    }
}

/// One annotation's share of the head.
struct PreparedAnnotation {
    v: Vec<f32>,
    mt: Vec<f32>,
    base: Vec<f32>,
    a_mat: Vec<f32>,
    e: Vec<f32>,
    cross: Vec<f32>,
    shared: Vec<bool>,
    /// Zeros `[h]` (the exact pass's `e`).
    zero: Vec<f32>,
}

impl KeyPostings {
    /// The cosine of the unit embedding `ea` with each of this key's values (dense rows in
    /// parallel, or the sparse rows in column order: the same sum as the dense sequential
    /// cosine).
    fn cosines(&self, ea: &[f32]) -> Vec<f32> {
        let dim = ea.len();
        if self.sparse_offsets.is_empty() {
            self.emb
                .par_chunks_exact(dim.max(1))
                .with_min_len(4096)
                .map(|e| dot(ea, e))
                .collect()
        } else {
            self.sparse_offsets
                .windows(2)
                .map(|w| {
                    let (lo, hi) = (w[0] as usize, w[1] as usize);
                    self.sparse_cols[lo..hi]
                        .iter()
                        .zip(&self.sparse_vals[lo..hi])
                        .map(|(&c, &x)| ea.get(usize::from(c)).copied().unwrap_or(0.0) * x)
                        .sum()
                })
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::{HashedNgramEncoder, ValueEncoder};
    use crate::model::{Dims, EncodedPair, ValueTable, init_vars, side_of_bundles};
    use candle_core::{Device, Var};
    use candle_nn::VarMap;
    use rand::{Rng, SeedableRng};
    use std::sync::Arc;

    fn b(pairs: &[(&str, &str)]) -> TagBundle {
        TagBundle::pruned(pairs.iter().copied())
    }

    /// Bundles with varied keys: the synthetic town plus objects sharing no key with it.
    fn bundles() -> Vec<TagBundle> {
        let mut v: Vec<TagBundle> = crate::testutil::town().bundles().to_vec();
        v.truncate(150);
        v.extend([
            b(&[("building", "yes")]),
            b(&[("building", "apartments"), ("building:levels", "5")]),
            b(&[("highway", "bus_stop"), ("name", "Aalto Dora")]),
            b(&[("amenity", "bench")]),
            b(&[("shop", "kiosk"), ("addr:housenumber", "665-667")]),
            b(&[("tourism", "artwork"), ("artwork_type", "statue")]),
        ]);
        v
    }

    fn annotations() -> Vec<TagBundle> {
        vec![
            b(&[("amenity", "cafe"), ("name", "Aalto Bertta")]),
            b(&[("shop", "kiosk"), ("addr:housenumber", "667")]),
            b(&[("building", "yes"), ("building:levels", "4")]),
            b(&[("leisure", "playground")]),
            b(&[("name", "Unseen Name"), ("addr:housenumber", "12A")]),
        ]
    }

    /// A random model whose BatchNorm has non-trivial running statistics.
    fn model(seed: u64) -> (VarMap, crate::model::Classifier) {
        let dev = Device::Cpu;
        let dims = Dims::paper(64);
        let varmap = VarMap::new();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        {
            let mut data = varmap.data().lock().unwrap();
            let mut put = |name: &str, f: &mut dyn FnMut() -> f32| {
                let v: Vec<f32> = (0..dims.head).map(|_| f()).collect();
                let t = Tensor::from_vec(v, dims.head, &dev).unwrap();
                data.insert(name.into(), Var::from_tensor(&t).unwrap());
            };
            let mut r2 = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 100);
            put("bn.running_mean", &mut || r2.random_range(-0.3..0.3));
            put("bn.running_var", &mut || r2.random_range(0.2..2.0));
            put("bn.weight", &mut || r2.random_range(0.5..1.5));
            put("bn.bias", &mut || r2.random_range(-0.2..0.2));
        }
        init_vars(&varmap, &dims, &mut rng, &dev).unwrap();
        let m = crate::model::Classifier::new(&varmap, dims, &dev).unwrap();
        (varmap, m)
    }

    fn descriptors(
        m: &crate::model::Classifier,
        bs: &[TagBundle],
        enc: &CachedEncoder,
    ) -> Vec<f32> {
        let refs: Vec<&TagBundle> = bs.iter().collect();
        m.encode_side(&side_of_bundles(&refs, enc, &Device::Cpu).unwrap())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap()
    }

    #[test]
    fn fast_path_equals_the_per_pair_forward_pass_and_prunes_only_below_the_threshold() {
        let enc =
            CachedEncoder::new(Arc::new(HashedNgramEncoder::new(64)) as Arc<dyn ValueEncoder>);
        let (bs, anns) = (bundles(), annotations());
        for seed in 0..3 {
            let (_vars, m) = model(seed);
            let head = PlainHead::fold(&m).unwrap();
            for rank in [0, 4, 16] {
                let map = FastMap::new(&head, &bs, descriptors(&m, &bs, &enc), &enc, rank).unwrap();
                let p = descriptors(&m, &anns, &enc);
                let mut exact = vec![0.0; anns.len() * bs.len()];
                let stats = map.score(&head, &anns, &p, &enc, 0.0, &mut exact).unwrap();
                assert_eq!(stats.exact, stats.pairs);
                // The slow path: one forward pass per pair.
                let mut table = ValueTable::new(64);
                let mut pairs = Vec::new();
                for a in &anns {
                    for m_b in &bs {
                        pairs.push(EncodedPair::new(a, m_b, &mut table, &enc).unwrap());
                    }
                }
                let tt = table.tensor(&Device::Cpu).unwrap();
                let slow = m.probabilities(&pairs, &tt, 256).unwrap();
                let worst = slow
                    .iter()
                    .zip(&exact)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0f32, f32::max);
                assert!(worst < 1e-5, "seed {seed} rank {rank}: worst {worst}");
                // Cross features are non-zero only for bundles sharing a key.
                assert!(stats.sharing_a_key > 0 && stats.sharing_a_key < stats.pairs);
                // Thresholds across the score distribution: kept pairs exact, pruned pairs
                // truly below.
                let mut sorted = exact.clone();
                sorted.sort_by(f32::total_cmp);
                for q in [0.5, 0.9, 0.99] {
                    let thr = sorted[((sorted.len() - 1) as f64 * q) as usize].clamp(1e-4, 0.9999);
                    let mut got = vec![-1.0; exact.len()];
                    let st = map.score(&head, &anns, &p, &enc, thr, &mut got).unwrap();
                    assert!(st.exact <= st.pairs);
                    for (g, e) in got.iter().zip(&exact) {
                        if *e >= thr {
                            assert!((g - e).abs() < 1e-6, "kept pair changed: {g} vs {e}");
                        } else {
                            assert!(*g == 0.0 || (g - e).abs() < 1e-6, "{g} vs {e}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_bound_prunes_most_pairs_for_a_high_threshold_on_a_peaked_model() {
        // Make the head decisive: scale the output weights so most logits sit far below the
        // threshold; the bound must then skip most pairs.
        let enc =
            CachedEncoder::new(Arc::new(HashedNgramEncoder::new(64)) as Arc<dyn ValueEncoder>);
        let (bs, anns) = (bundles(), annotations());
        let (_vars, m) = model(7);
        let mut head = PlainHead::fold(&m).unwrap();
        head.b2 -= 30.0;
        let map = FastMap::new(&head, &bs, descriptors(&m, &bs, &enc), &enc, 16).unwrap();
        let p = descriptors(&m, &anns, &enc);
        let mut out = vec![0.0; anns.len() * bs.len()];
        let st = map.score(&head, &anns, &p, &enc, 0.8, &mut out).unwrap();
        assert!(st.exact * 2 < st.pairs, "{st:?}");
        let mut full = vec![0.0; out.len()];
        map.score(&head, &anns, &p, &enc, 0.0, &mut full).unwrap();
        for (g, e) in out.iter().zip(&full) {
            if *e >= 0.8 {
                assert_eq!(g, e);
            }
        }
    }

    #[test]
    fn a_row_is_the_same_bits_in_any_batch() {
        // `Matcher::rows_are_independent`: the MSM expert keeps rows across panoramas.
        let enc =
            CachedEncoder::new(Arc::new(HashedNgramEncoder::new(64)) as Arc<dyn ValueEncoder>);
        let (bs, anns) = (bundles(), annotations());
        let (_vars, m) = model(3);
        let head = PlainHead::fold(&m).unwrap();
        let map = FastMap::new(&head, &bs, descriptors(&m, &bs, &enc), &enc, 2).unwrap();
        let n = bs.len();
        for thr in [0.0, 0.5, 0.8] {
            let p = descriptors(&m, &anns, &enc);
            let mut all = vec![0.0; anns.len() * n];
            map.score(&head, &anns, &p, &enc, thr, &mut all).unwrap();
            for (i, a) in anns.iter().enumerate().rev() {
                let one = std::slice::from_ref(a);
                let d = p.len() / anns.len();
                let p1 = &p[i * d..(i + 1) * d];
                let mut row = vec![0.0; n];
                map.score(&head, one, p1, &enc, thr, &mut row).unwrap();
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&row),
                    bits(&all[i * n..(i + 1) * n]),
                    "row {i} at {thr}"
                );
            }
        }
    }

    #[test]
    fn mismatched_buffers_are_errors() {
        let enc =
            CachedEncoder::new(Arc::new(HashedNgramEncoder::new(64)) as Arc<dyn ValueEncoder>);
        let (_vars, m) = model(1);
        let head = PlainHead::fold(&m).unwrap();
        let bs = bundles();
        assert!(FastMap::new(&head, &bs, vec![0.0; 3], &enc, 4).is_err());
        let map = FastMap::new(&head, &bs, descriptors(&m, &bs, &enc), &enc, 4).unwrap();
        let anns = annotations();
        let p = descriptors(&m, &anns, &enc);
        let mut out = vec![0.0; 3];
        assert!(map.score(&head, &anns, &p, &enc, 0.5, &mut out).is_err());
    }
}
