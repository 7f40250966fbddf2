//! Saved models: weights as safetensors plus a JSON header beside them (same stem,
//! `.json`): format and version, the key vocabulary, the layer widths, the value encoder's
//! id and width, the training configuration and the per-epoch metrics. Loading checks the
//! header against the encoder in use; a model trained with another encoder is an error.
//!
//! Modules: this one is the file format; `matcher` is [`LearnedMatcher`], the classifier as a
//! [`loci_core::Matcher`]; `cache` is its map-side cache file next to the map.

use crate::encoder::ValueEncoder;
use crate::model::{Classifier, Dims, ModelError, init_vars};
use crate::train::{EpochLog, TrainConfig, Trained};
use candle_core::Device;
use candle_nn::VarMap;
use loci_core::tags::VOCABULARY;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Registry name of the learned matcher.
pub const NAME: &str = loci_config::names::LEARNED;
/// Format name in the header.
pub const MODEL_FORMAT: &str = "loci-matcher";
/// Header version.
pub const MODEL_VERSION: u32 = 1;

/// The value encoder a model was trained with.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EncoderInfo {
    /// Encoder id.
    pub id: String,
    /// Embedding width.
    pub dim: usize,
}

/// The JSON header of a saved model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelHeader {
    /// [`MODEL_FORMAT`].
    pub format: String,
    /// [`MODEL_VERSION`].
    pub version: u32,
    /// The key vocabulary, in index order.
    pub vocabulary: Vec<String>,
    /// Layer widths.
    pub dims: Dims,
    /// Trainable parameters.
    pub parameters: usize,
    /// The value encoder.
    pub encoder: EncoderInfo,
    /// Training configuration.
    pub training: TrainConfig,
    /// Per-epoch metrics.
    pub epochs: Vec<EpochLog>,
    /// The epoch whose weights were kept.
    pub best_epoch: usize,
    /// Free-form description of the training data.
    pub data: String,
    /// The source names of the maps the training pairs were generated from
    /// (`LandmarkMap::source`, e.g. `helsinki.osm.pbf`; from the pairs' `.source.json`),
    /// so `matcher eval --map` can say when it evaluates on one of them. Empty when unknown.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trained_on_maps: Vec<String>,
}

/// Errors saving or loading models.
#[derive(Debug, thiserror::Error)]
pub enum SavedModelError {
    /// A file could not be read or written.
    #[error("{}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The model does not fit the encoder in use.
    #[error("{}: model was trained with value encoder `{trained}` (width {trained_dim}) but `{given}` (width {given_dim}) is in use", path.display())]
    EncoderMismatch {
        /// The header file.
        path: PathBuf,
        /// Encoder id in the header.
        trained: String,
        /// Its width.
        trained_dim: usize,
        /// Encoder id in use.
        given: String,
        /// Its width.
        given_dim: usize,
    },
    /// A model error.
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// The header path of a weights path (`model.safetensors` → `model.json`).
pub fn header_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

/// The shipped model's file name (`models/`, trained on the bundled Helsinki extract).
pub const SHIPPED_MODEL_FILE: &str = "loci-matcher-helsinki.safetensors";

/// The shipped model, when it is there: in the models folder of
/// `loci_core::install::models_dir` (`$LOCI_MODELS_DIR`, else the install root found from
/// the executable; never the working directory). The one lookup of the built-in learned
/// matcher and the MSM plugin's.
pub fn shipped_model() -> Option<PathBuf> {
    let p = loci_core::install::models_dir().join(SHIPPED_MODEL_FILE);
    p.is_file().then_some(p)
}

/// Saves a trained model: weights to `weights`, the header beside it; both atomically.
pub fn save(
    trained: &Trained,
    encoder: &dyn ValueEncoder,
    training: &TrainConfig,
    data: &str,
    trained_on_maps: &[String],
    weights: &Path,
) -> Result<ModelHeader, SavedModelError> {
    let file_err = |path: &Path, e: &dyn std::fmt::Display| SavedModelError::File {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let dims = *trained.model.dims();
    let header = ModelHeader {
        format: MODEL_FORMAT.into(),
        version: MODEL_VERSION,
        vocabulary: VOCABULARY.iter().map(|s| s.to_string()).collect(),
        dims,
        parameters: dims.parameters(),
        encoder: EncoderInfo {
            id: encoder.id().to_owned(),
            dim: encoder.dim(),
        },
        training: training.clone(),
        epochs: trained.epochs.clone(),
        best_epoch: trained.best_epoch,
        data: data.to_owned(),
        trained_on_maps: trained_on_maps.to_vec(),
    };
    // candle writes the file itself: write to a temporary name, then rename.
    let dir = weights
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let tmp = dir.join(format!(
        ".loci-tmp-{}",
        weights
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    ));
    trained.varmap.save(&tmp).map_err(|e| file_err(&tmp, &e))?;
    std::fs::rename(&tmp, weights).map_err(|e| file_err(weights, &e))?;
    let hp = header_path(weights);
    loci_core::io::write_atomically(&hp, |w| {
        serde_json::to_writer_pretty(&mut *w, &header).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })
    .map_err(|e| file_err(&hp, &e))?;
    Ok(header)
}

/// A loaded model.
pub struct LoadedModel {
    /// The header.
    pub header: ModelHeader,
    /// The classifier.
    pub model: Classifier,
    /// Its variables (kept alive with the modules).
    pub varmap: VarMap,
}

/// Reads the JSON header beside `weights` (it names the value encoder the model needs).
pub fn read_header(weights: &Path) -> Result<ModelHeader, SavedModelError> {
    let hp = header_path(weights);
    let file_err = |message: String| SavedModelError::File {
        path: hp.clone(),
        message,
    };
    let text = std::fs::read_to_string(&hp).map_err(|e| file_err(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| file_err(format!("not a model header: {e}")))
}

/// Loads `weights` and its header, checking the header against `encoder`.
pub fn load(weights: &Path, encoder: &dyn ValueEncoder) -> Result<LoadedModel, SavedModelError> {
    let hp = header_path(weights);
    let file_err = |path: &Path, message: String| SavedModelError::File {
        path: path.to_owned(),
        message,
    };
    let header = read_header(weights)?;
    if header.format != MODEL_FORMAT || header.version != MODEL_VERSION {
        return Err(file_err(
            &hp,
            format!(
                "format {:?} version {} (this build reads {MODEL_FORMAT} v{MODEL_VERSION})",
                header.format, header.version
            ),
        ));
    }
    if header
        .vocabulary
        .iter()
        .map(String::as_str)
        .ne(VOCABULARY.iter().copied())
    {
        return Err(file_err(
            &hp,
            "the model's key vocabulary differs from this build's".into(),
        ));
    }
    if header.encoder.id != encoder.id() || header.encoder.dim != encoder.dim() {
        return Err(SavedModelError::EncoderMismatch {
            path: hp,
            trained: header.encoder.id.clone(),
            trained_dim: header.encoder.dim,
            given: encoder.id().to_owned(),
            given_dim: encoder.dim(),
        });
    }
    header
        .dims
        .check(encoder.dim())
        .map_err(|e| file_err(&hp, e.to_string()))?;
    let dev = Device::Cpu;
    let mut varmap = VarMap::new();
    init_vars(
        &varmap,
        &header.dims,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
        &dev,
    )?;
    varmap
        .load(weights)
        .map_err(|e| file_err(weights, format!("cannot read weights: {e}")))?;
    let model = Classifier::new(&varmap, header.dims, &dev)?;
    Ok(LoadedModel {
        header,
        model,
        varmap,
    })
}

mod cache;
mod matcher;
mod plugin;

pub use cache::MapCacheStatus;
pub use matcher::LearnedMatcher;
pub use plugin::plugin_matcher;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::{CachedEncoder, HashedNgramEncoder};
    use crate::model::ValueTable;
    use crate::train::{encode_pairs, predict, train};
    use loci_core::{Matcher, TagBundle};
    use loci_extractor_sim::pairs::{GenOptions, generate_pairs};
    use std::sync::Arc;

    #[test]
    fn save_load_round_trip_encoder_check_and_matcher_agreement() {
        let map = crate::testutil::town();
        let records = generate_pairs(
            &map,
            &GenOptions {
                positives: 300,
                seed: 4,
                ..Default::default()
            },
        );
        let enc: Arc<dyn ValueEncoder> = Arc::new(HashedNgramEncoder::new(32));
        let cached = CachedEncoder::new(enc.clone());
        let mut table = ValueTable::new(32);
        let data = encode_pairs(&records, &mut table, &cached).unwrap();
        let cfg = TrainConfig {
            epochs: 2,
            batch_size: 128,
            seed: 1,
            ..Default::default()
        };
        let trained = train(
            &data,
            None,
            &table,
            Dims::paper(32),
            &cfg,
            &|| {},
            &mut |_| {},
        )
        .unwrap();
        let table_t = table.tensor(&Device::Cpu).unwrap();
        let want = predict(&trained.model, &data, &table_t).unwrap();

        let dir = tempfile::tempdir().unwrap();
        let w = dir.path().join("m.safetensors");
        save(&trained, enc.as_ref(), &cfg, "town", &[], &w).unwrap();
        let loaded = load(&w, enc.as_ref()).unwrap();
        assert_eq!(loaded.header.encoder.id, "hashed-ngrams-v1-32");
        let got = predict(&loaded.model, &data, &table_t).unwrap();
        for (a, b) in want.iter().zip(&got) {
            assert!((a - b).abs() < 1e-6);
        }
        // The matcher path (each side encoded once, head on all combinations) agrees with
        // the per-pair forward pass.
        let m = LearnedMatcher::new(loaded, enc.clone()).unwrap();
        let bundle = |t: &std::collections::BTreeMap<String, String>| TagBundle::pruned(t.iter());
        let anns: Vec<TagBundle> = records
            .iter()
            .take(3)
            .map(|r| bundle(&r.pano_tags))
            .collect();
        let maps: Vec<TagBundle> = records
            .iter()
            .take(40)
            .map(|r| bundle(&r.map_tags))
            .collect();
        let mut scores = vec![0.0; 3 * 40];
        m.score(&anns, &maps, &mut scores).unwrap();
        let mut t2 = ValueTable::new(32);
        for (i, a) in anns.iter().enumerate() {
            for (j, b) in maps.iter().enumerate() {
                let pair = crate::model::EncodedPair::new(a, b, &mut t2, &cached).unwrap();
                let tt = t2.tensor(&Device::Cpu).unwrap();
                let p = m.loaded.model.probabilities(&[pair], &tt, 1).unwrap()[0];
                assert!(
                    (p - scores[i * 40 + j]).abs() < 1e-5,
                    "{p} vs {}",
                    scores[i * 40 + j]
                );
            }
        }

        // The promise of `rows_are_independent`: each row is the same bits alone as in the
        // batch (the MSM expert keeps rows across panoramas).
        assert!(m.rows_are_independent());
        for thr in [0.0, 0.5] {
            let mut batch = vec![0.0; 3 * 40];
            m.score_at_least(&anns, &maps, thr, &mut batch).unwrap();
            for (i, a) in anns.iter().enumerate() {
                let mut row = vec![0.0; 40];
                m.score_at_least(std::slice::from_ref(a), &maps, thr, &mut row)
                    .unwrap();
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&row), bits(&batch[i * 40..(i + 1) * 40]), "row {i}");
            }
        }

        // The map side cached next to the map: written once, read back by a fresh matcher
        // with identical scores, rewritten when the model (here: the rank) or the bundles
        // change.
        let cache = dir.path().join("town.lmap.matcher-cache");
        let fresh = || LearnedMatcher::new(load(&w, enc.as_ref()).unwrap(), enc.clone()).unwrap();
        let m1 = fresh().with_map_cache(cache.clone());
        let mut s1 = vec![0.0; 3 * 40];
        m1.score_at_least(&anns, &maps, 0.5, &mut s1).unwrap();
        assert_eq!(m1.cache_status(), MapCacheStatus::Written(cache.clone()));
        let m2 = fresh().with_map_cache(cache.clone());
        let mut s2 = vec![0.0; 3 * 40];
        m2.score_at_least(&anns, &maps, 0.5, &mut s2).unwrap();
        assert_eq!(m2.cache_status(), MapCacheStatus::Loaded(cache.clone()));
        assert_eq!(s1, s2);
        for (a, b) in s1.iter().zip(&scores) {
            assert!(*a == 0.0 && *b < 0.5 || (a - b).abs() < 1e-6, "{a} vs {b}");
        }
        let m3 = fresh().with_rank(3).with_map_cache(cache.clone());
        m3.score_at_least(&anns, &maps, 0.5, &mut s2).unwrap();
        assert_eq!(m3.cache_status(), MapCacheStatus::Written(cache.clone()));
        let m4 = fresh().with_rank(3).with_map_cache(cache.clone());
        m4.score_at_least(&anns, &maps[1..], 0.5, &mut s2[..3 * 39])
            .unwrap();
        assert_eq!(m4.cache_status(), MapCacheStatus::Written(cache.clone()));
        std::fs::write(&cache, b"garbage").unwrap();
        let m5 = fresh().with_map_cache(cache.clone());
        m5.score_at_least(&anns, &maps, 0.5, &mut s2).unwrap();
        assert_eq!(m5.cache_status(), MapCacheStatus::Written(cache.clone()));
        assert_eq!(s1, s2);

        // Another encoder: a clear error. A truncated weights file: a clear error.
        let other = HashedNgramEncoder::new(64);
        let err = load(&w, &other).err().unwrap().to_string();
        assert!(
            err.contains("hashed-ngrams-v1-32") && err.contains("hashed-ngrams-v1-64"),
            "{err}"
        );
        let bytes = std::fs::read(&w).unwrap();
        std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
        let err = load(&w, enc.as_ref()).err().unwrap().to_string();
        assert!(
            err.contains("m.safetensors") && err.contains("cannot read weights"),
            "{err}"
        );
    }
}
