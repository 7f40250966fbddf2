//! The far-field expert's plugin options: `loci-plugin-bearing` (`experts/bearing/plugin`)
//! exports the expert through the loci-plugin ABI (`libloci_plugin_bearing.so`), so the
//! framework can load it like any third-party expert; the parsing lives here, beside the
//! expert. Options (strict), with the built-in `bearing`'s defaults: `matcher` (`"learned"` —
//! the shipped model —, `"tag-similarity"` or `"coarse"`), `model` and `embeddings` (the
//! learned matcher's), `kappa`, `floor`, `threshold`, `max_candidates`; the context must name
//! the map file and the patch grid.

use crate::{BearingExpert, BearingExpertOptions, BearingOptions};
use loci_plugin::{Configure, PluginConfig};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// Matchers the plugin build can use (the MSM plugin's).
pub use loci_expert_msm::plugin::PLUGIN_MATCHERS;

/// Options of the bearing plugin, with the built-in's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct BearingPluginOptions {
    /// learned (the built-in's default, the shipped model), tag-similarity or coarse.
    pub matcher: String,
    /// The learned matcher's model (.safetensors with its .json header; default: the shipped
    /// loci-matcher-helsinki.safetensors).
    pub model: Option<PathBuf>,
    /// Value embeddings (JSONL) for a model trained with a file encoder.
    pub embeddings: Option<PathBuf>,
    /// Von Mises concentration κ of the bearing error, in (0, 1e5].
    pub kappa: f64,
    /// Probability in (0, 1) that a far annotation is none of its candidates.
    pub floor: f64,
    /// Matcher score a candidate needs, in (0, 1].
    pub threshold: f32,
    /// Most candidates per far annotation, 1..=4096.
    pub max_candidates: usize,
}

impl Default for BearingPluginOptions {
    fn default() -> Self {
        let d = BearingExpertOptions::default();
        BearingPluginOptions {
            matcher: d.matcher.type_name,
            model: None,
            embeddings: None,
            kappa: d.kappa,
            floor: d.floor,
            threshold: d.threshold,
            max_candidates: d.max_candidates,
        }
    }
}

impl Configure for BearingExpert {
    fn options_schema() -> Result<String, String> {
        loci_plugin::options_schema::<BearingPluginOptions>()
    }
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: BearingPluginOptions = config.options()?;
        let map = config.context.load_map()?;
        let patches = config.context.patch_grid()?;
        let matcher = loci_expert_msm::plugin::plugin_matcher(
            &o.matcher,
            o.model.as_deref(),
            o.embeddings.as_deref(),
            &map,
            config.context.map_path.as_deref(),
        )?;
        let bundles = Arc::new(map.bundles().to_vec());
        BearingExpert::new(
            &map,
            &patches,
            bundles,
            matcher,
            BearingOptions {
                kappa: o.kappa,
                floor: o.floor,
                threshold: o.threshold,
                max_candidates: o.max_candidates,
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
            serde_json::from_str(&<BearingExpert as Configure>::options_schema().unwrap()).unwrap();
        let built_in = BearingExpertOptions::default();
        assert_eq!(v["matcher"]["default"], built_in.matcher.type_name.as_str());
        assert_eq!(v["kappa"]["default"].as_f64().unwrap(), built_in.kappa);
        assert_eq!(v["floor"]["default"].as_f64().unwrap(), built_in.floor);
        assert_eq!(v.as_object().unwrap().len(), 7);
    }
}
