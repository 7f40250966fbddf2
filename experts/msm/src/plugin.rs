//! The MSM expert's plugin options: `loci-plugin-msm` (`experts/msm/plugin`) exports the
//! expert through the loci-plugin ABI (`libloci_plugin_msm.so`), so the framework can load it
//! like any third-party expert; the parsing lives here, beside the expert. Options (strict),
//! with the built-in `msm`'s defaults: `matcher` (`"learned"` — the shipped model —,
//! `"tag-similarity"` or `"coarse"`), `model` and `embeddings` (the learned matcher's),
//! `threshold`, `sigma_l`, `aggregation` (`"sum"`, `"max"`, `"log-odds"`); the context must
//! name the map file and the patch grid.
//!
//! The learned matcher's default model is the shipped `loci-matcher-helsinki.safetensors`,
//! found by the built-in's own lookup (`loci_matcher_learned::saved::shipped_model`). The plugin
//! reads models with hashed n-gram value encoders (the shipped one) or, with `embeddings`,
//! a file encoder; a MiniLM model needs the built-in `msm` (ONNX Runtime is not linked here).

use crate::{Aggregation, DEFAULT_SIGMA_L, DEFAULT_THRESHOLD, MsmExpert, MsmOptions};
use loci_core::Matcher;
use loci_matcher_baseline::{CoarseClassMatcher, TagSimilarityMatcher};
use loci_matcher_learned::encoder::{FileEncoder, HashedNgramEncoder, ValueEncoder};
use loci_matcher_learned::saved::{self, LearnedMatcher};
use loci_plugin::{Configure, PluginConfig};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Matchers the plugin build can use.
pub const PLUGIN_MATCHERS: [&str; 3] = ["learned", "tag-similarity", "coarse"];

/// The learned matcher of `model` (or the shipped one), its map side prepared for `map`
/// and cached next to `map_file` like the built-in's.
fn learned(
    model: Option<&Path>,
    embeddings: Option<&Path>,
    map: &loci_core::LandmarkMap,
    map_file: Option<&Path>,
) -> Result<Arc<dyn Matcher>, String> {
    let weights = match model {
        Some(m) => m.to_owned(),
        None => saved::shipped_model().ok_or_else(|| {
            format!(
                "learned matcher: no `model` given and the shipped model {} was not found (set LOCI_MODELS_DIR, or give `model`)",
                saved::SHIPPED_MODEL_FILE
            )
        })?,
    };
    let header = saved::read_header(&weights).map_err(|e| e.to_string())?;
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
    let loaded = saved::load(&weights, encoder.as_ref()).map_err(|e| e.to_string())?;
    let mut m = LearnedMatcher::new(loaded, encoder).map_err(|e| e.to_string())?;
    if let Some(f) = map_file {
        m = m.with_map_cache(LearnedMatcher::cache_file_for(f));
    }
    m.prepare(map.bundles()).map_err(|e| e.to_string())?;
    Ok(Arc::new(m))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    #[serde(default = "default_matcher")]
    matcher: String,
    #[serde(default)]
    model: Option<PathBuf>,
    #[serde(default)]
    embeddings: Option<PathBuf>,
    #[serde(default = "default_threshold")]
    threshold: f32,
    #[serde(default = "default_sigma_l")]
    sigma_l: f64,
    #[serde(default = "default_aggregation")]
    aggregation: String,
}

fn default_matcher() -> String {
    "learned".into()
}
fn default_threshold() -> f32 {
    DEFAULT_THRESHOLD
}
fn default_sigma_l() -> f64 {
    DEFAULT_SIGMA_L
}
fn default_aggregation() -> String {
    "sum".into()
}

impl Configure for MsmExpert {
    // The defaults are the crate's constants (a test checks they agree).
    const OPTIONS_SCHEMA: &'static str = r#"{
        "matcher": {"default": "learned", "doc": "learned (the built-in's default, the shipped model), tag-similarity or coarse"},
        "model": {"default": null, "doc": "the learned matcher's model (.safetensors with its .json header; default: the shipped loci-matcher-helsinki.safetensors)"},
        "embeddings": {"default": null, "doc": "value embeddings (JSONL) for a model trained with a file encoder"},
        "threshold": {"default": 0.8, "doc": "Hungarian matching threshold in (0, 1] (paper §Approach Details: 0.8)"},
        "sigma_l": {"default": 0.4673, "doc": "σ_l of eq. 5 (paper: 0.4673, fit on Seattle)"},
        "aggregation": {"default": "sum", "doc": "how kept matches make a patch score: sum (paper), max, log-odds"}
    }"#;
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: Options = config.options()?;
        let map = config.context.load_map()?;
        let patches = config.context.patch_grid()?;
        if o.matcher != "learned" && (o.model.is_some() || o.embeddings.is_some()) {
            return Err(format!(
                "`model` and `embeddings` are options of the learned matcher, not of `{}`",
                o.matcher
            ));
        }
        let matcher: Arc<dyn Matcher> = match o.matcher.as_str() {
            "learned" => learned(
                o.model.as_deref(),
                o.embeddings.as_deref(),
                &map,
                config.context.map_path.as_deref(),
            )?,
            "tag-similarity" => Arc::new(TagSimilarityMatcher::new()),
            "coarse" => Arc::new(CoarseClassMatcher),
            other => {
                return Err(format!(
                    "unknown matcher `{other}` (known: {})",
                    PLUGIN_MATCHERS.join(", ")
                ));
            }
        };
        let aggregation: Aggregation = o
            .aggregation
            .parse()
            .map_err(|e| format!("aggregation: {e}"))?;
        MsmExpert::new(
            &map,
            &patches,
            matcher,
            MsmOptions {
                threshold: o.threshold,
                sigma_l: o.sigma_l,
                aggregation,
            },
        )
        .map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod schema_tests {
    use super::*;

    #[test]
    fn the_declared_defaults_are_the_crates() {
        let v: serde_json::Value =
            serde_json::from_str(<MsmExpert as Configure>::OPTIONS_SCHEMA).unwrap();
        assert_eq!(v["matcher"]["default"], default_matcher());
        assert_eq!(v["aggregation"]["default"], default_aggregation());
        assert_eq!(
            v["threshold"]["default"].as_f64().unwrap() as f32,
            DEFAULT_THRESHOLD
        );
        assert_eq!(v["sigma_l"]["default"].as_f64().unwrap(), DEFAULT_SIGMA_L);
        assert!(v["model"]["default"].is_null() && v["embeddings"]["default"].is_null());
        assert_eq!(v.as_object().unwrap().len(), 6);
    }
}
