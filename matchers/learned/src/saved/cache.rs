//! The learned matcher's map-side cache: one bincode file next to the map
//! (`<map>.matcher-cache`), keyed by a hash of the model's weights, encoder and rank and by a
//! hash of the bundles' content. A missing, stale or garbage file is recomputed and rewritten.

use super::LoadedModel;
use crate::encoder::ValueEncoder;
use crate::fast::FastMap;
use loci_core::TagBundle;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where the map side came from on its last preparation (for logs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MapCacheStatus {
    /// Not prepared yet.
    None,
    /// Computed; no cache file configured.
    Computed,
    /// Read from the cache file.
    Loaded(PathBuf),
    /// Computed and written to the cache file.
    Written(PathBuf),
    /// Computed; the cache file could not be written (the reason).
    WriteFailed(PathBuf, String),
}

/// Cache file format.
const CACHE_MAGIC: &str = "loci-matcher-map-cache-v2";

#[derive(Serialize, Deserialize)]
pub(super) struct CacheFile {
    magic: String,
    model: u64,
    bundles: u64,
    map: FastMap,
}
/// Identifies a bundle slice cheaply: address, length and a content hash of up to 256
/// evenly spaced bundles (the full content hash keys the cache file).
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) struct SliceKey {
    ptr: usize,
    len: usize,
    sample: u64,
}

/// The workspace's stable hash (cache keys), with the bundle encoding of the cache.
struct Fnv(loci_core::hash::StableHash);

impl Fnv {
    fn new() -> Fnv {
        Fnv(loci_core::hash::StableHash::new())
    }
    fn bytes(&mut self, b: &[u8]) {
        self.0.bytes(b);
    }
    fn bundle(&mut self, b: &TagBundle) {
        for t in b.tags() {
            self.bytes(&[t.key_index]);
            self.bytes(t.value.as_bytes());
            self.bytes(&[0xff]);
        }
        self.bytes(&[0xfe]);
    }
}

pub(super) fn slice_key(bundles: &[TagBundle]) -> SliceKey {
    let mut h = Fnv::new();
    let step = bundles.len().div_ceil(256).max(1);
    for b in bundles.iter().step_by(step) {
        h.bundle(b);
    }
    SliceKey {
        ptr: bundles.as_ptr() as usize,
        len: bundles.len(),
        sample: h.0.finish(),
    }
}

pub(super) fn content_key(bundles: &[TagBundle]) -> u64 {
    let mut h = Fnv::new();
    h.bytes(&(bundles.len() as u64).to_le_bytes());
    for b in bundles {
        h.bundle(b);
    }
    h.0.finish()
}

pub(super) fn model_key(loaded: &LoadedModel, encoder: &dyn ValueEncoder, rank: usize) -> u64 {
    let mut h = Fnv::new();
    h.bytes(encoder.id().as_bytes());
    h.bytes(&(rank as u64).to_le_bytes());
    if let Ok(data) = loaded.varmap.data().lock() {
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        for name in names {
            h.bytes(name.as_bytes());
            if let Ok(v) = data[name]
                .as_tensor()
                .flatten_all()
                .and_then(|t| t.to_vec1::<f32>())
            {
                for x in v {
                    h.bytes(&x.to_bits().to_le_bytes());
                }
            }
        }
    }
    h.0.finish()
}

pub(super) fn read_cache(file: &Path, model: u64, bundles: u64) -> Option<FastMap> {
    let f = std::fs::File::open(file).ok()?;
    let c: CacheFile = bincode::deserialize_from(std::io::BufReader::new(f)).ok()?;
    (c.magic == CACHE_MAGIC && c.model == model && c.bundles == bundles).then_some(c.map)
}

pub(super) fn write_cache(
    file: &Path,
    model: u64,
    bundles: u64,
    map: &FastMap,
) -> Result<(), String> {
    let c = CacheFile {
        magic: CACHE_MAGIC.into(),
        model,
        bundles,
        map: map.clone(),
    };
    loci_core::io::write_atomically(file, |w| {
        bincode::serialize_into(&mut *w, &c).map_err(std::io::Error::other)
    })
    .map_err(|e| e.to_string())
}
