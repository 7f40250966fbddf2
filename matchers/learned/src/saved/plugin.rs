//! The learned matcher as the plugin builds of the experts make it.

use super::{LearnedMatcher, SHIPPED_MODEL_FILE, load, read_header, shipped_model};
use crate::encoder::{FileEncoder, HashedNgramEncoder, ValueEncoder};
use loci_core::Matcher;
use std::path::Path;
use std::sync::Arc;

/// The learned matcher of `model` (or the shipped one), its map side prepared for `map`
/// and cached next to `map_file` like the built-in's — what the plugin builds of the MSM and
/// bearing experts use (they cannot reach the registry). Reads models with hashed n-gram
/// value encoders (the shipped one) or, with `embeddings`, a file encoder; a MiniLM model
/// needs the built-in experts (ONNX Runtime is not linked into plugins).
pub fn plugin_matcher(
    model: Option<&Path>,
    embeddings: Option<&Path>,
    map: &loci_core::LandmarkMap,
    map_file: Option<&Path>,
) -> Result<Arc<dyn Matcher>, String> {
    let weights = match model {
        Some(m) => m.to_owned(),
        None => shipped_model().ok_or_else(|| {
            format!(
                "learned matcher: no `model` given and the shipped model {} was not found (set LOCI_MODELS_DIR, or give `model`)",
                SHIPPED_MODEL_FILE
            )
        })?,
    };
    let header = read_header(&weights).map_err(|e| e.to_string())?;
    let id = header.encoder.id.as_str();
    let encoder: Arc<dyn ValueEncoder> = match (id.strip_prefix("hashed-ngrams-v1-"), embeddings) {
        (Some(dim), _) => {
            Arc::new(HashedNgramEncoder::new(dim.parse().map_err(|_| {
                format!("{}: bad encoder id {id:?}", weights.display())
            })?))
        }
        (None, Some(file)) => Arc::new(FileEncoder::read(file, None).map_err(|e| e.to_string())?),
        (None, None) => {
            return Err(format!(
                "{}: the model uses value encoder `{id}`; give its embeddings with the `embeddings` option (a MiniLM model needs the built-in msm)",
                weights.display()
            ));
        }
    };
    let loaded = load(&weights, encoder.as_ref()).map_err(|e| e.to_string())?;
    let mut m = LearnedMatcher::new(loaded, encoder).map_err(|e| e.to_string())?;
    if let Some(f) = map_file {
        m = m.with_map_cache(LearnedMatcher::cache_file_for(f));
    }
    m.prepare(map.bundles()).map_err(|e| e.to_string())?;
    Ok(Arc::new(m))
}
