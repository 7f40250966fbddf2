//! Value encoders: a value string → a unit vector. The classifier embeds every tag value
//! by its string alone (docs/method.md: the key is not part of the text).
//!
//! * [`HashedNgramEncoder`] (`hashed-ngrams-v1-<dim>`): deterministic and model-free —
//!   character 3-grams (with word-boundary marks) and whole words of the lower-cased,
//!   diacritics-folded value, feature-hashed with signs into `dim` buckets and
//!   L2-normalised. The fallback when no sentence-encoder model files are present, and the
//!   encoder of the tests.
//! * [`FileEncoder`] (`file:<name>`): precomputed embeddings (e.g. the paper's
//!   `text-embedding-005` vectors) from a JSONL file of `{"value": …, "embedding": […]}`.
//! * [`CachedEncoder`]: wraps any encoder with a cache keyed by the value string.
//!
//! An encoder's [`ValueEncoder::id`] and [`ValueEncoder::dim`] are stored with a trained
//! model; loading a model with another encoder is an error.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};

/// Errors of value encoders.
#[derive(Debug, thiserror::Error)]
pub enum EncoderError {
    /// The encoder's model or runtime failed.
    #[error("encoder `{encoder}`: {message}")]
    Backend {
        /// Encoder id.
        encoder: String,
        /// What went wrong.
        message: String,
    },
    /// A value has no embedding and the encoder cannot make one.
    #[error("encoder `{encoder}` has no embedding for value {value:?}")]
    Unknown {
        /// Encoder id.
        encoder: String,
        /// The value.
        value: String,
    },
    /// An embedding file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// An embedding file has a bad line.
    #[error("{}:{line}: {message}", path.display())]
    BadLine {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The output buffer has the wrong length.
    #[error("encoder `{encoder}`: output has {found} floats, expected {expected}")]
    Length {
        /// Encoder id.
        encoder: String,
        /// Expected length.
        expected: usize,
        /// Given length.
        found: usize,
    },
}

/// Turns value strings into unit vectors of a fixed width.
pub trait ValueEncoder: Send + Sync {
    /// Identifier stored with trained models, e.g. `"hashed-ngrams-v1-256"`.
    fn id(&self) -> &str;
    /// Embedding width.
    fn dim(&self) -> usize;
    /// Writes the embedding of each value into `out` (row-major, `values.len() × dim`).
    fn encode(&self, values: &[&str], out: &mut [f32]) -> Result<(), EncoderError>;
}

fn check_len(e: &dyn ValueEncoder, n: usize, out: &[f32]) -> Result<(), EncoderError> {
    if out.len() != n * e.dim() {
        return Err(EncoderError::Length {
            encoder: e.id().to_owned(),
            expected: n * e.dim(),
            found: out.len(),
        });
    }
    Ok(())
}

fn l2_normalize(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 0.0 {
        v.iter_mut().for_each(|x| *x /= n);
    }
}

/// The workspace's stable hash (FNV-1a), seeded.
fn fnv(bytes: &[u8], seed: u64) -> u64 {
    loci_core::hash::StableHash::seeded(seed)
        .bytes(bytes)
        .finish()
}

/// The hashed character n-gram encoder (see the module docs).
#[derive(Clone, Debug)]
pub struct HashedNgramEncoder {
    dim: usize,
    id: String,
}

impl HashedNgramEncoder {
    /// An encoder of width `dim` (at least 8).
    pub fn new(dim: usize) -> HashedNgramEncoder {
        let dim = dim.max(8);
        HashedNgramEncoder {
            dim,
            id: format!("hashed-ngrams-v1-{dim}"),
        }
    }

    fn embed(&self, value: &str, out: &mut [f32]) {
        out.fill(0.0);
        let mut folded = String::with_capacity(value.len());
        for c in value.chars().flat_map(char::to_lowercase) {
            loci_matcher_baseline::names::fold_diacritics(c, &mut folded);
        }
        let mut add = |bytes: &[u8], seed: u64, w: f32| {
            let h = fnv(bytes, seed);
            let i = (h % self.dim as u64) as usize;
            let sign = if (h >> 63) == 1 { -1.0 } else { 1.0 };
            out[i] += sign * w;
        };
        for word in folded
            .split(|c: char| !c.is_alphanumeric())
            .filter(|w| !w.is_empty())
        {
            add(word.as_bytes(), 1, 1.0);
            let marked: Vec<u8> = std::iter::once(b'<')
                .chain(word.bytes())
                .chain(std::iter::once(b'>'))
                .collect();
            for g in marked.windows(3) {
                add(g, 2, 0.5);
            }
        }
        l2_normalize(out);
    }
}

impl ValueEncoder for HashedNgramEncoder {
    fn id(&self) -> &str {
        &self.id
    }

    fn dim(&self) -> usize {
        self.dim
    }

    fn encode(&self, values: &[&str], out: &mut [f32]) -> Result<(), EncoderError> {
        check_len(self, values.len(), out)?;
        for (v, o) in values.iter().zip(out.chunks_mut(self.dim)) {
            self.embed(v, o);
        }
        Ok(())
    }
}

/// Precomputed embeddings from a file (see the module docs); values not in the file go to
/// the optional fallback of the same width, else are an error.
pub struct FileEncoder {
    id: String,
    dim: usize,
    table: HashMap<String, Vec<f32>>,
    fallback: Option<Arc<dyn ValueEncoder>>,
}

impl FileEncoder {
    /// Reads `{"value": "...", "embedding": [...]}` lines; every embedding must have the
    /// same width (vectors are L2-normalised on reading).
    pub fn read(
        path: &Path,
        fallback: Option<Arc<dyn ValueEncoder>>,
    ) -> Result<FileEncoder, EncoderError> {
        #[derive(serde::Deserialize)]
        struct Line {
            value: String,
            embedding: Vec<f32>,
        }
        let text = std::fs::read_to_string(path).map_err(|source| EncoderError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mut table = HashMap::new();
        let mut dim = None;
        for (i, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let bad = |message: String| EncoderError::BadLine {
                path: path.to_owned(),
                line: i + 1,
                message,
            };
            let mut l: Line = serde_json::from_str(line).map_err(|e| bad(e.to_string()))?;
            let d = *dim.get_or_insert(l.embedding.len());
            if l.embedding.len() != d || d == 0 {
                return Err(bad(format!(
                    "embedding has {} values, expected {d}",
                    l.embedding.len()
                )));
            }
            l2_normalize(&mut l.embedding);
            table.insert(l.value, l.embedding);
        }
        let dim = dim.unwrap_or(0);
        if let Some(f) = &fallback
            && f.dim() != dim
        {
            return Err(EncoderError::BadLine {
                path: path.to_owned(),
                line: 0,
                message: format!(
                    "fallback encoder `{}` has width {}, the file {dim}",
                    f.id(),
                    f.dim()
                ),
            });
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(FileEncoder {
            id: format!("file:{name}"),
            dim,
            table,
            fallback,
        })
    }
}

impl ValueEncoder for FileEncoder {
    fn id(&self) -> &str {
        &self.id
    }

    fn dim(&self) -> usize {
        self.dim
    }

    fn encode(&self, values: &[&str], out: &mut [f32]) -> Result<(), EncoderError> {
        check_len(self, values.len(), out)?;
        for (v, o) in values.iter().zip(out.chunks_mut(self.dim.max(1))) {
            match (self.table.get(*v), &self.fallback) {
                (Some(e), _) => o.copy_from_slice(e),
                (None, Some(f)) => f.encode(&[v], o)?,
                (None, None) => {
                    return Err(EncoderError::Unknown {
                        encoder: self.id.clone(),
                        value: (*v).to_owned(),
                    });
                }
            }
        }
        Ok(())
    }
}

/// What a [`CachedEncoder`] may hold, bytes (embeddings, keys and a per-entry allowance):
/// 64 MB, about 60,000 values at dimension 256.
pub const MAX_CACHE_BYTES: usize = 64 << 20;

/// Bytes one cached value is counted as: its embedding, its key and 64 for the map's entry,
/// the key's and the embedding's allocations.
fn entry_bytes(value: &str, dim: usize) -> usize {
    value.len() + dim * std::mem::size_of::<f32>() + 64
}

#[derive(Default)]
struct Cache {
    values: HashMap<String, Arc<[f32]>>,
    bytes: usize,
}

/// Any encoder with a cache keyed by the value string (values repeat across bundles and
/// panoramas). The cache is bounded by [`MAX_CACHE_BYTES`]: a value that would pass the
/// bound empties it first. An extractor keeps naming values no map holds (misspelt names,
/// descriptions), so without a bound a long run or a live localizer would keep every one;
/// an embedding is a function of its value, so what is cached changes only the time, never
/// a number.
pub struct CachedEncoder {
    inner: Arc<dyn ValueEncoder>,
    cache: RwLock<Cache>,
}

impl CachedEncoder {
    /// Wraps `inner`.
    pub fn new(inner: Arc<dyn ValueEncoder>) -> CachedEncoder {
        CachedEncoder {
            inner,
            cache: RwLock::new(Cache::default()),
        }
    }

    /// The wrapped encoder.
    pub fn inner(&self) -> &dyn ValueEncoder {
        self.inner.as_ref()
    }

    /// The embedding of one value.
    pub fn get(&self, value: &str) -> Result<Arc<[f32]>, EncoderError> {
        if let Ok(c) = self.cache.read()
            && let Some(e) = c.values.get(value)
        {
            return Ok(e.clone());
        }
        let dim = self.inner.dim();
        let mut v = vec![0.0; dim];
        self.inner.encode(&[value], &mut v)?;
        let e: Arc<[f32]> = v.into();
        let cost = entry_bytes(value, dim);
        if cost <= MAX_CACHE_BYTES
            && let Ok(mut c) = self.cache.write()
            && !c.values.contains_key(value)
        {
            if c.bytes + cost > MAX_CACHE_BYTES {
                c.values = HashMap::new();
                c.bytes = 0;
            }
            c.values.insert(value.to_owned(), e.clone());
            c.bytes += cost;
        }
        Ok(e)
    }

    /// Number of cached values.
    pub fn len(&self) -> usize {
        self.cache.read().map_or(0, |c| c.values.len())
    }

    /// Bytes the cache holds, as counted against [`MAX_CACHE_BYTES`].
    pub fn cached_bytes(&self) -> usize {
        self.cache.read().map_or(0, |c| c.bytes)
    }

    /// True when nothing is cached.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl ValueEncoder for CachedEncoder {
    fn id(&self) -> &str {
        self.inner.id()
    }

    fn dim(&self) -> usize {
        self.inner.dim()
    }

    fn encode(&self, values: &[&str], out: &mut [f32]) -> Result<(), EncoderError> {
        check_len(self, values.len(), out)?;
        for (v, o) in values.iter().zip(out.chunks_mut(self.dim().max(1))) {
            o.copy_from_slice(&self.get(v)?);
        }
        Ok(())
    }
}

/// Cosine similarity of two unit vectors (their dot product).
pub fn cosine(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hashed_ngrams_are_unit_deterministic_and_similar_for_similar_strings() {
        let e = HashedNgramEncoder::new(256);
        let mut out = vec![0.0; 3 * 256];
        e.encode(
            &["Kahvila Sävy", "kahvila savy", "Mannerheimintie"],
            &mut out,
        )
        .unwrap();
        let (a, rest) = out.split_at(256);
        let (b, c) = rest.split_at(256);
        assert!((cosine(a, a) - 1.0).abs() < 1e-5);
        assert!(cosine(a, b) > 0.99, "case and diacritics are folded");
        assert!(cosine(a, c) < 0.3);
        let mut again = vec![0.0; 256];
        e.encode(&["Kahvila Sävy"], &mut again).unwrap();
        assert_eq!(&again[..], a);
        assert_eq!(e.id(), "hashed-ngrams-v1-256");
        assert!(e.encode(&["x"], &mut [0.0; 3]).is_err());
    }

    #[test]
    fn file_encoder_uses_the_file_then_the_fallback_and_names_unknown_values() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("emb.jsonl");
        std::fs::write(
            &f,
            "{\"value\":\"cafe\",\"embedding\":[3,4]}\n{\"value\":\"bar\",\"embedding\":[1,0]}\n",
        )
        .unwrap();
        let e = FileEncoder::read(&f, None).unwrap();
        let mut out = vec![0.0; 2];
        e.encode(&["cafe"], &mut out).unwrap();
        assert_eq!(out, vec![0.6, 0.8]);
        let err = e.encode(&["pub"], &mut out).unwrap_err().to_string();
        assert!(
            err.contains("pub") && err.contains("file:emb.jsonl"),
            "{err}"
        );
        std::fs::write(
            &f,
            "{\"value\":\"cafe\",\"embedding\":[3,4]}\n{\"value\":\"bar\",\"embedding\":[1]}\n",
        )
        .unwrap();
        assert!(
            FileEncoder::read(&f, None)
                .err()
                .unwrap()
                .to_string()
                .contains("emb.jsonl:2")
        );
        let cached = CachedEncoder::new(Arc::new(HashedNgramEncoder::new(32)));
        let a = cached.get("Stockmann").unwrap();
        let b = cached.get("Stockmann").unwrap();
        assert!(Arc::ptr_eq(&a, &b));
        assert_eq!(cached.len(), 1);
    }

    #[test]
    fn the_cache_stays_within_its_bound_and_gives_the_same_embeddings() {
        let dim = 4096;
        let cached = CachedEncoder::new(Arc::new(HashedNgramEncoder::new(dim)));
        let plain = HashedNgramEncoder::new(dim);
        let per = entry_bytes("name 00000", dim);
        let fits = MAX_CACHE_BYTES / per;
        let mut most = 0;
        for i in 0..fits + 100 {
            let value = format!("name {i:05}");
            let got = cached.get(&value).unwrap();
            let mut want = vec![0.0; dim];
            plain.encode(&[value.as_str()], &mut want).unwrap();
            assert_eq!(&got[..], &want[..], "{value}");
            assert!(cached.cached_bytes() <= MAX_CACHE_BYTES);
            most = most.max(cached.len());
        }
        // Full once, then emptied for the value past the bound.
        assert_eq!(most, fits);
        assert_eq!(cached.len(), 100);
    }
}
