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

use crate::options::MsmPluginOptions;
use crate::{MsmExpert, MsmOptions};
use loci_config::names;
use loci_core::Matcher;
use loci_matcher_baseline::{CoarseClassMatcher, TagSimilarityMatcher};
use loci_matcher_learned::saved;
use loci_plugin::{Configure, PluginConfig};
use std::sync::Arc;

pub use crate::options::PLUGIN_MATCHERS;

/// The matcher a plugin build names (`matcher`, one of [`PLUGIN_MATCHERS`]) with the learned
/// matcher's `model` and `embeddings` — refused for the others —, its map side prepared for
/// `map` (shared by the MSM and bearing plugins, which cannot reach the registry).
pub fn plugin_matcher(
    matcher: &str,
    model: Option<&std::path::Path>,
    embeddings: Option<&std::path::Path>,
    map: &loci_core::LandmarkMap,
    map_file: Option<&std::path::Path>,
) -> Result<Arc<dyn Matcher>, String> {
    if matcher != names::LEARNED && (model.is_some() || embeddings.is_some()) {
        return Err(format!(
            "`model` and `embeddings` are options of the learned matcher, not of `{matcher}`"
        ));
    }
    Ok(match matcher {
        names::LEARNED => saved::plugin_matcher(model, embeddings, map, map_file)?,
        names::TAG_SIMILARITY => Arc::new(TagSimilarityMatcher::new()),
        names::COARSE => Arc::new(CoarseClassMatcher),
        other => {
            return Err(format!(
                "unknown matcher `{other}` (known: {})",
                PLUGIN_MATCHERS.join(", ")
            ));
        }
    })
}

impl Configure for MsmExpert {
    fn options_schema() -> Result<String, String> {
        loci_plugin::options_schema::<MsmPluginOptions>()
    }
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: MsmPluginOptions = config.options()?;
        let map = config.context.load_map()?;
        let patches = config.context.patch_grid()?;
        let matcher = plugin_matcher(
            &o.matcher,
            o.model.as_deref(),
            o.embeddings.as_deref(),
            &map,
            config.context.map_path.as_deref(),
        )?;
        MsmExpert::new(
            &map,
            &patches,
            matcher,
            MsmOptions {
                threshold: o.threshold,
                sigma_l: o.sigma_l,
                aggregation: o.aggregation,
                vetting: o.vetting,
            },
        )
        .map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod schema_tests {
    use super::*;

    #[test]
    fn the_schema_is_the_options_type_with_the_built_ins_defaults() {
        let v: serde_json::Value =
            serde_json::from_str(&<MsmExpert as Configure>::options_schema().unwrap()).unwrap();
        let built_in = crate::MsmExpertOptions::default();
        assert_eq!(v["matcher"]["default"], built_in.matcher.type_name.as_str());
        assert_eq!(v["aggregation"]["default"], "sum");
        assert_eq!(v["threshold"]["default"], serde_json::json!(0.8));
        assert_eq!(v["sigma_l"]["default"].as_f64().unwrap(), built_in.sigma_l);
        assert!(v["model"]["default"].is_null() && v["embeddings"]["default"].is_null());
        assert_eq!(v.as_object().unwrap().len(), 7);
    }
}
