//! [`LearnedMatcher`]: the saved classifier as a [`Matcher`] for city-wide scoring.

use super::cache::{
    MapCacheStatus, SliceKey, content_key, model_key, read_cache, slice_key, write_cache,
};
use super::{LoadedModel, ModelHeader, NAME};
use crate::encoder::{CachedEncoder, ValueEncoder};
use crate::fast::{FastMap, PlainHead, ScoreStats};
use crate::model::{ModelError, side_of_bundles};
use candle_core::Device;
use loci_core::{ComponentError, Matcher, TagBundle};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The learned classifier as a [`Matcher`], built for city-wide scoring ([`crate::fast`]):
/// the map side (pooled bundle descriptors, their share of the head's first layer, a PCA
/// split and an inverted key index) is computed once per set of map bundles, optionally
/// cached in a file next to the map ([`LearnedMatcher::with_map_cache`], keyed by the model's
/// weights and the bundles' content); per panorama only the annotations are encoded.
/// [`Matcher::score_at_least`] skips pairs that provably score below the threshold.
pub struct LearnedMatcher {
    pub(super) loaded: LoadedModel,
    encoder: CachedEncoder,
    head: PlainHead,
    model_key: u64,
    rank: usize,
    cache_file: Option<PathBuf>,
    prepared: Mutex<Option<(SliceKey, Arc<FastMap>)>>,
    status: Mutex<MapCacheStatus>,
    last: Mutex<ScoreStats>,
}

impl LearnedMatcher {
    /// A matcher from a loaded model and the encoder it was trained with.
    pub fn new(
        loaded: LoadedModel,
        encoder: Arc<dyn ValueEncoder>,
    ) -> Result<LearnedMatcher, ModelError> {
        let head = PlainHead::fold(&loaded.model)?;
        let rank = crate::fast::DEFAULT_RANK;
        let model_key = model_key(&loaded, encoder.as_ref(), rank);
        Ok(LearnedMatcher {
            loaded,
            encoder: CachedEncoder::new(encoder),
            head,
            model_key,
            rank,
            cache_file: None,
            prepared: Mutex::new(None),
            status: Mutex::new(MapCacheStatus::None),
            last: Mutex::new(ScoreStats::default()),
        })
    }

    /// Sets the rank of the map descriptors' PCA split used by the bound
    /// ([`crate::fast::DEFAULT_RANK`] by default); clears any prepared map side.
    pub fn with_rank(mut self, rank: usize) -> LearnedMatcher {
        self.rank = rank;
        self.model_key = model_key(&self.loaded, self.encoder.inner(), rank);
        self.prepared = Mutex::new(None);
        self
    }

    /// Caches the map side in `file` (read when its keys match the model and the bundles,
    /// rewritten atomically otherwise).
    pub fn with_map_cache(mut self, file: PathBuf) -> LearnedMatcher {
        self.cache_file = Some(file);
        self
    }

    /// The conventional cache file of a map file: `<map>.matcher-cache`.
    pub fn cache_file_for(map: &Path) -> PathBuf {
        let mut s = map.as_os_str().to_owned();
        s.push(".matcher-cache");
        PathBuf::from(s)
    }

    /// Where the map side came from on its last preparation.
    pub fn cache_status(&self) -> MapCacheStatus {
        self.status
            .lock()
            .map(|s| s.clone())
            .unwrap_or(MapCacheStatus::None)
    }

    /// Counts from the last scoring call.
    pub fn last_stats(&self) -> ScoreStats {
        self.last.lock().map(|s| *s).unwrap_or_default()
    }

    /// The model header.
    pub fn header(&self) -> &ModelHeader {
        &self.loaded.header
    }

    fn set_status(&self, s: MapCacheStatus) {
        if let Ok(mut slot) = self.status.lock() {
            *slot = s;
        }
    }

    /// The map side of `bundles` (prepared, read from the cache file, or reused).
    pub fn prepare(&self, bundles: &[TagBundle]) -> Result<Arc<FastMap>, ModelError> {
        let key = slice_key(bundles);
        let mut slot = self
            .prepared
            .lock()
            .map_err(|e| ModelError::Store(e.to_string()))?;
        if let Some((k, p)) = slot.as_ref()
            && *k == key
        {
            return Ok(p.clone());
        }
        let content = content_key(bundles);
        if let Some(file) = &self.cache_file
            && let Some(map) = read_cache(file, self.model_key, content)
        {
            let map = Arc::new(map);
            *slot = Some((key, map.clone()));
            self.set_status(MapCacheStatus::Loaded(file.clone()));
            return Ok(map);
        }
        let dev = Device::Cpu;
        let mut o = Vec::with_capacity(bundles.len() * self.head.d);
        for chunk in bundles.chunks(4096) {
            let refs: Vec<&TagBundle> = chunk.iter().collect();
            let t = self
                .loaded
                .model
                .encode_side(&side_of_bundles(&refs, &self.encoder, &dev)?)?;
            o.extend(t.flatten_all()?.to_vec1::<f32>()?);
        }
        let map = Arc::new(FastMap::new(
            &self.head,
            bundles,
            o,
            &self.encoder,
            self.rank,
        )?);
        let status = match &self.cache_file {
            None => MapCacheStatus::Computed,
            Some(file) => match write_cache(file, self.model_key, content, &map) {
                Ok(()) => MapCacheStatus::Written(file.clone()),
                Err(e) => MapCacheStatus::WriteFailed(file.clone(), e),
            },
        };
        self.set_status(status);
        *slot = Some((key, map.clone()));
        Ok(map)
    }

    fn score_inner(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        threshold: f32,
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        let map = self.prepare(bundles)?;
        // One annotation per forward pass: a batched product rounds differently with the
        // batch's size, and a row must not depend on its batch (`rows_are_independent`).
        let mut p = Vec::new();
        for a in annotations {
            let side = side_of_bundles(&[a], &self.encoder, &Device::Cpu)?;
            p.extend(
                self.loaded
                    .model
                    .encode_side(&side)?
                    .flatten_all()?
                    .to_vec1::<f32>()?,
            );
        }
        let stats = map.score(&self.head, annotations, &p, &self.encoder, threshold, out)?;
        if let Ok(mut last) = self.last.lock() {
            *last = stats;
        }
        Ok(())
    }
}

impl Matcher for LearnedMatcher {
    fn name(&self) -> &str {
        NAME
    }

    fn score(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        self.score_at_least(annotations, bundles, 0.0, scores)
    }

    fn score_at_least(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        threshold: f32,
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        loci_core::traits::check_scores_len(NAME, annotations.len(), bundles.len(), scores)?;
        if annotations.is_empty() || bundles.is_empty() {
            return Ok(());
        }
        self.score_inner(annotations, bundles, threshold, scores)
            .map_err(|e| ComponentError::new(NAME, e.to_string()))
    }

    /// Each annotation is prepared, bounded and scored on its own (its survivors and their
    /// blocks depend on it alone; `fast::FastMap::score`), so its row is the same in any batch.
    fn rows_are_independent(&self) -> bool {
        true
    }
}
