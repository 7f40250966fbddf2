//! The correspondence classifier, exactly as the paper and docs/method.md describe it.
//!
//! Shared tag-bundle encoder: per tag, a key embedding (108 × 32) concatenated with a linear
//! projection of the value embedding (D → 128, no activation) → Linear(160 → 64) → ReLU →
//! Linear(64 → 64); masked mean and masked max over the tags (an empty bundle gives zeros)
//! → 128. Head: [p, o, p⊙o, cross] (388) → Linear(388 → 128) → BatchNorm → ReLU →
//! Dropout(0.1) → Linear(128 → 1); the sigmoid of the logit is the match probability.
//!
//! Weights are initialised from a seeded ChaCha stream (candle's CPU generator cannot be
//! seeded), so training is reproducible.

use crate::encoder::{CachedEncoder, EncoderError, ValueEncoder};
use crate::features::{CROSS_FEATURES, cross_features};
use candle_core::{D, DType, Device, Tensor, Var};
use candle_nn::{Module, ModuleT, VarBuilder, VarMap};
use loci_core::TagBundle;
use loci_core::tags::VOCABULARY;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Layer widths (docs/method.md; `value_in` follows the value encoder).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dims {
    /// Key vocabulary size (108).
    pub keys: usize,
    /// Key embedding width (32).
    pub key_emb: usize,
    /// Value embedding width from the encoder (768 in the paper).
    pub value_in: usize,
    /// Value projection width (128).
    pub value_proj: usize,
    /// Tag MLP hidden and output width (64).
    pub tag: usize,
    /// Head hidden width (128).
    pub head: usize,
}

/// The widest layer a saved model may declare (the paper's widest is 128).
pub const MAX_WIDTH: usize = 4096;

impl Dims {
    /// The paper's widths for value embeddings of width `value_in`.
    pub fn paper(value_in: usize) -> Dims {
        Dims {
            keys: VOCABULARY.len(),
            key_emb: 32,
            value_in,
            value_proj: 128,
            tag: 64,
            head: 128,
        }
    }

    /// Checks widths read from a file before anything is allocated from them: `keys` is the
    /// vocabulary's size, `value_in` the encoder's width, and every other width in
    /// `1..=MAX_WIDTH` (the paper's are 32–128).
    pub fn check(&self, encoder_dim: usize) -> Result<(), loci_core::ValueError> {
        use loci_core::ValueError;
        if self.keys != VOCABULARY.len() {
            return Err(ValueError::out_of_range(
                "dims.keys",
                self.keys,
                format!("the vocabulary has {} keys", VOCABULARY.len()),
            ));
        }
        if self.value_in != encoder_dim {
            return Err(ValueError::out_of_range(
                "dims.value_in",
                self.value_in,
                format!("the encoder's width is {encoder_dim}"),
            ));
        }
        for (name, w) in [
            ("key_emb", self.key_emb),
            ("value_proj", self.value_proj),
            ("tag", self.tag),
            ("head", self.head),
        ] {
            if !(1..=MAX_WIDTH).contains(&w) {
                return Err(ValueError::out_of_range(
                    format!("dims.{name}"),
                    w,
                    format!("widths must be 1..={MAX_WIDTH}"),
                ));
            }
        }
        Ok(())
    }

    /// Width of a pooled bundle descriptor (mean ‖ max).
    pub fn pooled(&self) -> usize {
        2 * self.tag
    }

    /// Width of the head's input: [p, o, p⊙o, cross].
    pub fn head_in(&self) -> usize {
        3 * self.pooled() + CROSS_FEATURES
    }

    /// Number of trainable parameters (BatchNorm running statistics excluded).
    pub fn parameters(&self) -> usize {
        let lin = |i: usize, o: usize| i * o + o;
        self.keys * self.key_emb
            + lin(self.value_in, self.value_proj)
            + lin(self.key_emb + self.value_proj, self.tag)
            + lin(self.tag, self.tag)
            + lin(self.head_in(), self.head)
            + 2 * self.head
            + lin(self.head, 1)
    }
}

/// Errors of the model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A tensor operation failed.
    #[error("model: {0}")]
    Tensor(#[from] candle_core::Error),
    /// A value could not be embedded.
    #[error(transparent)]
    Encoder(#[from] EncoderError),
    /// The variable store is poisoned or inconsistent.
    #[error("model: {0}")]
    Store(String),
}

/// Value strings → rows of one embedding table (row 0 is the zero padding row).
#[derive(Default)]
pub struct ValueTable {
    index: HashMap<String, u32>,
    rows: Vec<f32>,
    dim: usize,
}

impl ValueTable {
    /// An empty table for embeddings of width `dim`.
    pub fn new(dim: usize) -> ValueTable {
        ValueTable {
            index: HashMap::new(),
            rows: vec![0.0; dim],
            dim,
        }
    }

    /// The row of `value`, embedding it on first use.
    pub fn row(&mut self, value: &str, enc: &CachedEncoder) -> Result<u32, EncoderError> {
        if let Some(&i) = self.index.get(value) {
            return Ok(i);
        }
        self.rows.extend_from_slice(&enc.get(value)?);
        let i = (self.rows.len() / self.dim - 1) as u32;
        self.index.insert(value.to_owned(), i);
        Ok(i)
    }

    /// The table as a tensor [rows, dim].
    pub fn tensor(&self, dev: &Device) -> Result<Tensor, ModelError> {
        Ok(Tensor::from_slice(
            &self.rows,
            (self.rows.len() / self.dim, self.dim),
            dev,
        )?)
    }
}

/// A bundle as model input: key indices and value rows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EncodedBundle {
    /// Key index per tag.
    pub keys: Vec<u32>,
    /// Value-table row per tag.
    pub values: Vec<u32>,
}

impl EncodedBundle {
    /// Encodes `b`, adding its values to `table`.
    pub fn new(
        b: &TagBundle,
        table: &mut ValueTable,
        enc: &CachedEncoder,
    ) -> Result<Self, EncoderError> {
        let mut out = EncodedBundle::default();
        for t in b.tags() {
            out.keys.push(u32::from(t.key_index));
            out.values.push(table.row(&t.value, enc)?);
        }
        Ok(out)
    }
}

/// One encoded pair.
#[derive(Clone, Debug, PartialEq)]
pub struct EncodedPair {
    /// Panorama side.
    pub pano: EncodedBundle,
    /// Map side.
    pub map: EncodedBundle,
    /// Cross features.
    pub cross: [f32; CROSS_FEATURES],
}

impl EncodedPair {
    /// Encodes a pair of bundles.
    pub fn new(
        a: &TagBundle,
        b: &TagBundle,
        table: &mut ValueTable,
        enc: &CachedEncoder,
    ) -> Result<Self, EncoderError> {
        Ok(EncodedPair {
            pano: EncodedBundle::new(a, table, enc)?,
            map: EncodedBundle::new(b, table, enc)?,
            cross: cross_features(a, b, enc)?,
        })
    }
}

/// Padded tensors of one side of a batch: key indices [n, t], value embeddings
/// [n, t, D], mask [n, t].
pub struct Side {
    keys: Tensor,
    values: Tensor,
    mask: Tensor,
}

/// A side from encoded bundles whose values are rows of `table` ([rows, D]).
pub fn side(bundles: &[&EncodedBundle], table: &Tensor) -> Result<Side, ModelError> {
    let dev = table.device();
    let dim = table.dim(1)?;
    let n = bundles.len();
    let t = bundles
        .iter()
        .map(|b| b.keys.len())
        .max()
        .unwrap_or(0)
        .max(1);
    let (mut keys, mut values, mut mask) =
        (vec![0u32; n * t], vec![0u32; n * t], vec![0f32; n * t]);
    for (i, b) in bundles.iter().enumerate() {
        for (j, (&k, &v)) in b.keys.iter().zip(&b.values).enumerate() {
            keys[i * t + j] = k;
            values[i * t + j] = v;
            mask[i * t + j] = 1.0;
        }
    }
    let values = Tensor::from_vec(values, n * t, dev)?;
    Ok(Side {
        keys: Tensor::from_vec(keys, (n, t), dev)?,
        values: table.index_select(&values, 0)?.reshape((n, t, dim))?,
        mask: Tensor::from_vec(mask, (n, t), dev)?,
    })
}

/// A side straight from tag bundles, values embedded with `enc` (no shared table).
pub fn side_of_bundles(
    bundles: &[&TagBundle],
    enc: &CachedEncoder,
    dev: &Device,
) -> Result<Side, ModelError> {
    let dim = enc.dim();
    let n = bundles.len();
    let t = bundles.iter().map(|b| b.len()).max().unwrap_or(0).max(1);
    let (mut keys, mut values, mut mask) = (
        vec![0u32; n * t],
        vec![0f32; n * t * dim],
        vec![0f32; n * t],
    );
    for (i, b) in bundles.iter().enumerate() {
        for (j, tag) in b.tags().iter().enumerate() {
            keys[i * t + j] = u32::from(tag.key_index);
            values[(i * t + j) * dim..(i * t + j + 1) * dim].copy_from_slice(&enc.get(&tag.value)?);
            mask[i * t + j] = 1.0;
        }
    }
    Ok(Side {
        keys: Tensor::from_vec(keys, (n, t), dev)?,
        values: Tensor::from_vec(values, (n, t, dim), dev)?,
        mask: Tensor::from_vec(mask, (n, t), dev)?,
    })
}

/// The classifier's modules.
pub struct Classifier {
    dims: Dims,
    key_emb: candle_nn::Embedding,
    value_proj: candle_nn::Linear,
    tag1: candle_nn::Linear,
    tag2: candle_nn::Linear,
    head1: candle_nn::Linear,
    bn: candle_nn::BatchNorm,
    head2: candle_nn::Linear,
}

/// Fills `varmap` with seeded initial values for every parameter of `dims` (uniform
/// ±1/√fan_in for linear layers as in PyTorch, N(0, 1) for the key embedding, BatchNorm at
/// identity) unless present.
pub fn init_vars(
    varmap: &VarMap,
    dims: &Dims,
    rng: &mut impl Rng,
    dev: &Device,
) -> Result<(), ModelError> {
    let mut data = varmap
        .data()
        .lock()
        .map_err(|e| ModelError::Store(e.to_string()))?;
    let mut put =
        |name: &str, shape: &[usize], f: &mut dyn FnMut() -> f32| -> Result<(), ModelError> {
            if data.contains_key(name) {
                return Ok(());
            }
            let n: usize = shape.iter().product();
            let v: Vec<f32> = (0..n).map(|_| f()).collect();
            let t = Tensor::from_vec(v, shape, dev)?;
            data.insert(name.to_owned(), Var::from_tensor(&t)?);
            Ok(())
        };
    let mut normal = || {
        let x: f32 = StandardNormal.sample(&mut *rng);
        x
    };
    put("key_emb.weight", &[dims.keys, dims.key_emb], &mut normal)?;
    let lins = [
        ("value_proj", dims.value_in, dims.value_proj),
        ("tag1", dims.key_emb + dims.value_proj, dims.tag),
        ("tag2", dims.tag, dims.tag),
        ("head1", dims.head_in(), dims.head),
        ("head2", dims.head, 1),
    ];
    for (name, i, o) in lins {
        let bound = 1.0 / (i as f32).sqrt();
        let mut u = || rng.random_range(-bound..bound);
        put(&format!("{name}.weight"), &[o, i], &mut u)?;
        put(&format!("{name}.bias"), &[o], &mut u)?;
    }
    put("bn.weight", &[dims.head], &mut || 1.0)?;
    put("bn.bias", &[dims.head], &mut || 0.0)?;
    put("bn.running_mean", &[dims.head], &mut || 0.0)?;
    put("bn.running_var", &[dims.head], &mut || 1.0)?;
    Ok(())
}

impl Classifier {
    /// Builds the modules over the variables of `varmap` (see [`init_vars`]).
    pub fn new(varmap: &VarMap, dims: Dims, dev: &Device) -> Result<Classifier, ModelError> {
        let vb = VarBuilder::from_varmap(varmap, DType::F32, dev);
        Ok(Classifier {
            dims,
            key_emb: candle_nn::embedding(dims.keys, dims.key_emb, vb.pp("key_emb"))?,
            value_proj: candle_nn::linear(dims.value_in, dims.value_proj, vb.pp("value_proj"))?,
            tag1: candle_nn::linear(dims.key_emb + dims.value_proj, dims.tag, vb.pp("tag1"))?,
            tag2: candle_nn::linear(dims.tag, dims.tag, vb.pp("tag2"))?,
            head1: candle_nn::linear(dims.head_in(), dims.head, vb.pp("head1"))?,
            bn: candle_nn::batch_norm(dims.head, 1e-5, vb.pp("bn"))?,
            head2: candle_nn::linear(dims.head, 1, vb.pp("head2"))?,
        })
    }

    /// The widths.
    pub fn dims(&self) -> &Dims {
        &self.dims
    }

    /// Pooled descriptors [n, 128] of one side.
    pub fn encode_side(&self, s: &Side) -> Result<Tensor, ModelError> {
        let keys = self.key_emb.forward(&s.keys)?; // [n, t, 32]
        let vals = self.value_proj.forward(&s.values)?; // [n, t, 128]
        let x = Tensor::cat(&[keys, vals], D::Minus1)?;
        let x = self.tag2.forward(&self.tag1.forward(&x)?.relu()?)?; // [n, t, 64]
        let mask = s.mask.unsqueeze(D::Minus1)?; // [n, t, 1]
        let count = mask.sum(1)?; // [n, 1]
        let any = count.clamp(0.0, 1.0)?; // 1 when the bundle has a tag
        let mean = x
            .broadcast_mul(&mask)?
            .sum(1)?
            .broadcast_div(&count.clamp(1.0, f64::MAX)?)?;
        // Padded positions get −1e4 before the max; empty bundles are zeroed afterwards.
        let masked = x.broadcast_add(&((mask - 1.0)? * 1e4)?)?;
        let max = masked.max(1)?.broadcast_mul(&any)?;
        Ok(Tensor::cat(&[mean, max], D::Minus1)?)
    }

    /// Logits `[n]` of a batch of pairs. `dropout_mask` (same shape as the head's hidden
    /// layer, already scaled by 1/(1 − p)) is applied in training; `train` also switches
    /// BatchNorm to batch statistics.
    pub fn logits(
        &self,
        pairs: &[&EncodedPair],
        table: &Tensor,
        train: bool,
        dropout_mask: Option<&Tensor>,
    ) -> Result<Tensor, ModelError> {
        let dev = table.device();
        let pano: Vec<&EncodedBundle> = pairs.iter().map(|p| &p.pano).collect();
        let map: Vec<&EncodedBundle> = pairs.iter().map(|p| &p.map).collect();
        let p = self.encode_side(&side(&pano, table)?)?;
        let o = self.encode_side(&side(&map, table)?)?;
        let cross: Vec<f32> = pairs.iter().flat_map(|p| p.cross).collect();
        let cross = Tensor::from_vec(cross, (pairs.len(), CROSS_FEATURES), dev)?;
        self.head(&p, &o, &cross, train, dropout_mask)
    }

    /// The head on pooled descriptors p, o `[n, 128]` and cross features `[n, 4]`: logits `[n]`.
    pub fn head(
        &self,
        p: &Tensor,
        o: &Tensor,
        cross: &Tensor,
        train: bool,
        dropout_mask: Option<&Tensor>,
    ) -> Result<Tensor, ModelError> {
        let po = (p * o)?;
        let (p, o, cross) = (p.clone(), o.clone(), cross.clone());
        let x = Tensor::cat(&[p, o, po, cross], D::Minus1)?;
        let h = self.head1.forward(&x)?;
        let h = self.bn.forward_t(&h, train)?.relu()?;
        let h = match dropout_mask {
            Some(m) if train => (h * m)?,
            _ => h,
        };
        Ok(self.head2.forward(&h)?.squeeze(D::Minus1)?)
    }

    /// The head's parameters for folding (evaluation mode): the first layer's weight
    /// `[h, head_in]` and bias `[h]`, BatchNorm's per-unit scale γ/√(σ²+ε) and shift
    /// β − μ·scale, the output weights `[h]` and bias.
    #[allow(clippy::type_complexity)]
    pub fn head_parts(&self) -> Result<(Tensor, Tensor, Tensor, Tensor, Tensor, f32), ModelError> {
        let w = self.head1.weight().clone();
        let b = self
            .head1
            .bias()
            .ok_or_else(|| ModelError::Store("head1 has no bias".into()))?
            .clone();
        let (gamma, beta) = self
            .bn
            .weight_and_bias()
            .ok_or_else(|| ModelError::Store("batch norm has no affine parameters".into()))?;
        let scale = (gamma / (self.bn.running_var() + self.bn.eps())?.sqrt()?)?;
        let shift = (beta - (self.bn.running_mean() * &scale)?)?;
        let w2 = self.head2.weight().flatten_all()?;
        let b2 = self
            .head2
            .bias()
            .ok_or_else(|| ModelError::Store("head2 has no bias".into()))?
            .to_vec1::<f32>()?[0];
        Ok((w, b, scale, shift, w2, b2))
    }

    /// Match probabilities of pairs, in evaluation mode, in batches of `batch`.
    pub fn probabilities(
        &self,
        pairs: &[EncodedPair],
        table: &Tensor,
        batch: usize,
    ) -> Result<Vec<f32>, ModelError> {
        let mut out = Vec::with_capacity(pairs.len());
        for chunk in pairs.chunks(batch.max(1)) {
            let refs: Vec<&EncodedPair> = chunk.iter().collect();
            let l = self.logits(&refs, table, false, None)?;
            out.extend(candle_nn::ops::sigmoid(&l)?.to_vec1::<f32>()?);
        }
        Ok(out)
    }
}

/// Numerically stable binary cross-entropy on logits, averaged:
/// max(x, 0) − x·y + ln(1 + e^(−|x|)).
pub fn bce_with_logits(logits: &Tensor, targets: &Tensor) -> Result<Tensor, ModelError> {
    let a = logits.relu()?;
    let b = (logits * targets)?;
    let c = (logits.abs()?.neg()?.exp()? + 1.0)?.log()?;
    Ok(((a - b)? + c)?.mean_all()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::HashedNgramEncoder;
    use rand::SeedableRng;
    use std::sync::Arc;

    #[test]
    fn the_paper_dims_give_about_166k_parameters() {
        // 768-d text-embedding-005 values, as in the paper.
        let n = Dims::paper(768).parameters();
        assert!((165_000..168_000).contains(&n), "{n}");
        assert_eq!(Dims::paper(768).head_in(), 388);
    }

    #[test]
    fn shapes_masking_and_pooling() {
        let dev = Device::Cpu;
        let dims = Dims::paper(32);
        let varmap = VarMap::new();
        init_vars(
            &varmap,
            &dims,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
            &dev,
        )
        .unwrap();
        let model = Classifier::new(&varmap, dims, &dev).unwrap();
        let enc = CachedEncoder::new(Arc::new(HashedNgramEncoder::new(32)));
        let mut table = ValueTable::new(32);
        let bundle = |pairs: &[(&str, &str)]| TagBundle::pruned(pairs.iter().copied());
        let a = bundle(&[("amenity", "cafe"), ("name", "Sävy")]);
        let long = bundle(&[
            ("amenity", "cafe"),
            ("name", "Sävy"),
            ("cuisine", "coffee"),
            ("outdoor_seating", "yes"),
        ]);
        let p1 = EncodedPair::new(&a, &a, &mut table, &enc).unwrap();
        let p2 = EncodedPair::new(&a, &long, &mut table, &enc).unwrap();
        let empty = EncodedPair::new(&TagBundle::default(), &a, &mut table, &enc).unwrap();
        let t = table.tensor(&dev).unwrap();
        let l = model.logits(&[&p1, &p2, &empty], &t, false, None).unwrap();
        assert_eq!(l.dims(), &[3]);
        // Padding does not change a pair's output: p1 alone equals p1 batched with a longer one.
        let alone = model
            .logits(&[&p1], &t, false, None)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()[0];
        let batched = l.to_vec1::<f32>().unwrap()[0];
        assert!((alone - batched).abs() < 1e-5, "{alone} vs {batched}");
        // An empty bundle pools to zeros.
        let s = side(&[&empty.pano], &t).unwrap();
        let pooled = model
            .encode_side(&s)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert!(pooled.iter().all(|v| *v == 0.0));
        let probs = model.probabilities(&[p1, p2, empty], &t, 2).unwrap();
        assert!(probs.iter().all(|p| (0.0..=1.0).contains(p)));
    }

    #[test]
    fn stable_bce_matches_the_formula() {
        let dev = Device::Cpu;
        let x = Tensor::new(&[-30.0f32, 0.0, 2.0], &dev).unwrap();
        let y = Tensor::new(&[0.0f32, 1.0, 1.0], &dev).unwrap();
        let got = bce_with_logits(&x, &y).unwrap().to_scalar::<f32>().unwrap();
        let want =
            ((1.0f32 + (-30.0f32).exp()).ln() + 2f32.ln() + (1.0 + (-2.0f32).exp()).ln()) / 3.0;
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }
}
