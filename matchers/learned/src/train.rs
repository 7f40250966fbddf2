//! Training on CPU with candle (docs/method.md "Training"): binary cross-entropy on logits,
//! AdamW (weight decay 0.01), batch 512, 20 epochs, lr 3e-4 with 5 % linear warm-up then
//! cosine decay, gradient clipping at global norm 1.0, dropout 0.1, the checkpoint with the
//! best validation ROC-AUC kept. Seeded: initialisation, shuffling and dropout masks come
//! from one ChaCha stream.

use crate::encoder::{CachedEncoder, EncoderError};
use crate::metrics::roc_auc;
use crate::model::{
    Classifier, Dims, EncodedPair, ModelError, ValueTable, bce_with_logits, init_vars,
};
use crate::pairs::PairRecord;
use candle_core::{Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use loci_core::TagBundle;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Training hyper-parameters (paper §Approach Details and docs/method.md defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Epochs (20).
    pub epochs: usize,
    /// Batch size (512).
    pub batch_size: usize,
    /// Peak learning rate (3e-4).
    pub lr: f64,
    /// Share of steps in linear warm-up (0.05).
    pub warmup_fraction: f64,
    /// AdamW weight decay (0.01).
    pub weight_decay: f64,
    /// Global gradient-norm clip (1.0).
    pub clip_norm: f64,
    /// Dropout in the head (0.1).
    pub dropout: f32,
    /// Seed.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            epochs: 20,
            batch_size: 512,
            lr: 3e-4,
            warmup_fraction: 0.05,
            weight_decay: 0.01,
            clip_norm: 1.0,
            dropout: 0.1,
            seed: 0,
        }
    }
}

/// One epoch's log line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss.
    pub loss: f64,
    /// ROC-AUC on (up to 20,000 of) the training pairs.
    pub train_roc_auc: Option<f64>,
    /// ROC-AUC on the validation pairs.
    pub val_roc_auc: Option<f64>,
    /// Learning rate at the end of the epoch.
    pub lr: f64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Encoded pairs with their labels.
pub struct Dataset {
    /// Model inputs.
    pub pairs: Vec<EncodedPair>,
    /// Labels (0/1).
    pub labels: Vec<u8>,
}

/// Encodes pair records (tags pruned to the vocabulary), adding values to `table`.
pub fn encode_pairs(
    records: &[PairRecord],
    table: &mut ValueTable,
    enc: &CachedEncoder,
) -> Result<Dataset, EncoderError> {
    let mut pairs = Vec::with_capacity(records.len());
    let mut labels = Vec::with_capacity(records.len());
    for r in records {
        let a = TagBundle::pruned(r.pano_tags.iter());
        let b = TagBundle::pruned(r.map_tags.iter());
        pairs.push(EncodedPair::new(&a, &b, table, enc)?);
        labels.push(r.label);
    }
    Ok(Dataset { pairs, labels })
}

/// A trained classifier and its history.
pub struct Trained {
    /// The variables (weights and BatchNorm statistics of the best epoch).
    pub varmap: VarMap,
    /// The modules over `varmap`.
    pub model: Classifier,
    /// Per-epoch logs.
    pub epochs: Vec<EpochLog>,
    /// 1-based epoch kept.
    pub best_epoch: usize,
}

fn lr_at(step: usize, total: usize, cfg: &TrainConfig) -> f64 {
    let warm = ((total as f64 * cfg.warmup_fraction).ceil() as usize).max(1);
    if step < warm {
        cfg.lr * (step + 1) as f64 / warm as f64
    } else {
        let t = (step - warm) as f64 / (total - warm).max(1) as f64;
        cfg.lr * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
    }
}

fn named_vars(varmap: &VarMap) -> Result<Vec<(String, Var)>, ModelError> {
    let data = varmap
        .data()
        .lock()
        .map_err(|e| ModelError::Store(e.to_string()))?;
    let mut v: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(v)
}

/// Scores a dataset in evaluation mode.
pub fn predict(model: &Classifier, data: &Dataset, table: &Tensor) -> Result<Vec<f32>, ModelError> {
    model.probabilities(&data.pairs, table, 4096)
}

/// Inverted dropout on the head: `rows × head` entries, each kept (scaled by 1 / keep) with
/// probability 1 − `dropout`, drawn from `rng` in row-major order.
fn dropout_mask(
    rng: &mut rand_chacha::ChaCha8Rng,
    rows: usize,
    head: usize,
    dropout: f32,
    dev: &Device,
) -> Result<Tensor, ModelError> {
    let keep = 1.0 - dropout;
    let mask: Vec<f32> = (0..rows * head)
        .map(|_| {
            if rng.random::<f32>() < keep {
                1.0 / keep
            } else {
                0.0
            }
        })
        .collect();
    Ok(Tensor::from_vec(mask, (rows, head), dev)?)
}

/// Scales the gradients of `trainable` so their global L2 norm is at most `clip_norm`.
fn clip_gradients(
    grads: &mut candle_core::backprop::GradStore,
    trainable: &[Var],
    clip_norm: f64,
) -> Result<(), ModelError> {
    let mut norm2 = 0.0f64;
    for v in trainable {
        if let Some(g) = grads.get(v.as_tensor()) {
            norm2 += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
        }
    }
    let norm = norm2.sqrt();
    if norm > clip_norm {
        let scale = clip_norm / norm;
        for v in trainable {
            if let Some(g) = grads.get(v.as_tensor()) {
                let g = (g * scale)?;
                grads.insert(v.as_tensor(), g);
            }
        }
    }
    Ok(())
}

/// A copy of every variable's current value, by name.
fn snapshot(varmap: &VarMap) -> Result<HashMap<String, Tensor>, ModelError> {
    Ok(named_vars(varmap)?
        .into_iter()
        .map(|(k, v)| Ok((k, v.as_tensor().copy()?)))
        .collect::<Result<HashMap<_, _>, candle_core::Error>>()?)
}

/// ROC-AUC on the training sample and on the validation set (when given).
fn aucs(
    model: &Classifier,
    train_sample: &Dataset,
    val: Option<&Dataset>,
    table: &Tensor,
) -> Result<(Option<f64>, Option<f64>), ModelError> {
    let train_auc = roc_auc(&train_sample.labels, &predict(model, train_sample, table)?);
    let val_auc = match val {
        Some(v) => roc_auc(&v.labels, &predict(model, v, table)?),
        None => None,
    };
    Ok((train_auc, val_auc))
}

/// Sets every variable of `varmap` that `snapshot` holds back to its value there.
fn restore(varmap: &VarMap, snapshot: &HashMap<String, Tensor>) -> Result<(), ModelError> {
    for (name, var) in named_vars(varmap)? {
        if let Some(t) = snapshot.get(&name) {
            var.set(t)?;
        }
    }
    Ok(())
}

/// Every k-th pair of `data`, about `at_most` of them (the training ROC-AUC's sample).
fn subsample(data: &Dataset, at_most: usize) -> Dataset {
    let n = data.pairs.len();
    let sample: Vec<usize> = (0..n).step_by((n / at_most).max(1)).collect();
    Dataset {
        pairs: sample.iter().map(|&i| data.pairs[i].clone()).collect(),
        labels: sample.iter().map(|&i| data.labels[i]).collect(),
    }
}

/// Trains a classifier of `dims` (see the module docs). `on_batch` is called after every
/// batch, `on_epoch` after every epoch.
pub fn train(
    train: &Dataset,
    val: Option<&Dataset>,
    table: &ValueTable,
    dims: Dims,
    cfg: &TrainConfig,
    on_batch: &dyn Fn(),
    on_epoch: &mut dyn FnMut(&EpochLog),
) -> Result<Trained, ModelError> {
    if cfg.epochs == 0 || cfg.batch_size == 0 {
        return Err(ModelError::Store(format!(
            "epochs ({}) and batch size ({}) must be at least 1",
            cfg.epochs, cfg.batch_size
        )));
    }
    let dev = Device::Cpu;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let varmap = VarMap::new();
    init_vars(&varmap, &dims, &mut rng, &dev)?;
    let model = Classifier::new(&varmap, dims, &dev)?;
    let table_t = table.tensor(&dev)?;
    let trainable: Vec<Var> = named_vars(&varmap)?
        .into_iter()
        .filter(|(n, _)| !n.contains("running_"))
        .map(|(_, v)| v)
        .collect();
    let mut opt = AdamW::new(
        trainable.clone(),
        ParamsAdamW {
            lr: cfg.lr,
            weight_decay: cfg.weight_decay,
            ..Default::default()
        },
    )?;
    let n = train.pairs.len();
    let batch = cfg.batch_size.max(2);
    let per_epoch = n.div_ceil(batch);
    let total = (per_epoch * cfg.epochs).max(1);
    let mut order: Vec<usize> = (0..n).collect();
    let mut step = 0;
    let mut logs = Vec::new();
    let mut best: Option<(f64, usize, HashMap<String, Tensor>)> = None;
    let train_sample = subsample(train, 20_000);
    for epoch in 1..=cfg.epochs {
        let t0 = std::time::Instant::now();
        order.shuffle(&mut rng);
        let (mut loss_sum, mut loss_n) = (0.0f64, 0usize);
        for chunk in order.chunks(batch) {
            if chunk.len() < 2 {
                continue; // BatchNorm needs two samples
            }
            let pairs: Vec<&EncodedPair> = chunk.iter().map(|&i| &train.pairs[i]).collect();
            let y: Vec<f32> = chunk.iter().map(|&i| f32::from(train.labels[i])).collect();
            let mask = dropout_mask(&mut rng, chunk.len(), dims.head, cfg.dropout, &dev)?;
            let logits = model.logits(&pairs, &table_t, true, Some(&mask))?;
            let loss = bce_with_logits(&logits, &Tensor::from_vec(y, chunk.len(), &dev)?)?;
            let mut grads = loss.backward()?;
            clip_gradients(&mut grads, &trainable, cfg.clip_norm)?;
            opt.set_learning_rate(lr_at(step, total, cfg));
            opt.step(&grads)?;
            step += 1;
            loss_sum += f64::from(loss.to_scalar::<f32>()?) * chunk.len() as f64;
            loss_n += chunk.len();
            on_batch();
        }
        let (train_auc, val_auc) = aucs(&model, &train_sample, val, &table_t)?;
        let log = EpochLog {
            epoch,
            loss: loss_sum / loss_n.max(1) as f64,
            train_roc_auc: train_auc,
            val_roc_auc: val_auc,
            lr: opt.learning_rate(),
            seconds: t0.elapsed().as_secs_f64(),
        };
        on_epoch(&log);
        let key = val_auc.or(train_auc).unwrap_or(0.0);
        if best.as_ref().is_none_or(|b| key > b.0) {
            best = Some((key, epoch, snapshot(&varmap)?));
        }
        logs.push(log);
    }
    let best_epoch = match best {
        Some((_, epoch, snapshot)) => {
            restore(&varmap, &snapshot)?;
            epoch
        }
        None => 0,
    };
    // Rebuild so the modules read the restored BatchNorm statistics.
    let model = Classifier::new(&varmap, dims, &dev)?;
    Ok(Trained {
        varmap,
        model,
        epochs: logs,
        best_epoch,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::HashedNgramEncoder;
    use crate::testutil::town;
    use loci_extractor_sim::pairs::{GenOptions, generate_pairs, split_west_east};
    use std::sync::Arc;

    #[test]
    fn training_reduces_loss_and_beats_chance_on_a_spatially_disjoint_split() {
        let map = town();
        let (west, east) = split_west_east(&map.extent_m(), 0.3);
        let make = |region, seed| {
            generate_pairs(
                &map,
                &GenOptions {
                    positives: 700,
                    region: Some(region),
                    seed,
                    ..Default::default()
                },
            )
        };
        let (tr, va) = (make(west, 1), make(east, 2));
        let enc = CachedEncoder::new(Arc::new(HashedNgramEncoder::new(64)));
        let mut table = ValueTable::new(64);
        let tr = encode_pairs(&tr, &mut table, &enc).unwrap();
        let va = encode_pairs(&va, &mut table, &enc).unwrap();
        let cfg = TrainConfig {
            epochs: 6,
            batch_size: 128,
            lr: 3e-3,
            seed: 5,
            ..Default::default()
        };
        let mut logs = Vec::new();
        let t = train(
            &tr,
            Some(&va),
            &table,
            Dims::paper(64),
            &cfg,
            &|| {},
            &mut |l| logs.push(l.clone()),
        )
        .unwrap();
        assert_eq!(logs.len(), 6);
        assert!(
            logs[5].loss < 0.8 * logs[0].loss,
            "loss {} → {}",
            logs[0].loss,
            logs[5].loss
        );
        let best = logs
            .iter()
            .filter_map(|l| l.val_roc_auc)
            .fold(0.0, f64::max);
        assert!(best > 0.85, "validation ROC-AUC {best}");
        // The kept checkpoint is the best epoch's, BatchNorm statistics included.
        let auc = roc_auc(
            &va.labels,
            &predict(&t.model, &va, &table.tensor(&Device::Cpu).unwrap()).unwrap(),
        )
        .unwrap();
        assert!((auc - best).abs() < 1e-6, "{auc} vs {best}");
        // Deterministic per seed.
        let again = train(
            &tr,
            Some(&va),
            &table,
            Dims::paper(64),
            &cfg,
            &|| {},
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(
            again.epochs.iter().map(|l| l.loss).collect::<Vec<_>>(),
            logs.iter().map(|l| l.loss).collect::<Vec<_>>()
        );
    }
}
