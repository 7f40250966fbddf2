//! The MSM expert as a dynamic plugin: this crate also builds as a `cdylib` exporting it
//! through the loci-plugin ABI (`libloci_expert_msm.so`), so the framework can load it like
//! any third-party expert. Options (strict): `matcher` (`"tag-similarity"` or `"coarse"`),
//! `threshold`, `sigma_l`, `aggregation` (`"sum"`, `"max"`, `"log-odds"`); the context must
//! name the map file and the patch grid.

use crate::{Aggregation, DEFAULT_SIGMA_L, DEFAULT_THRESHOLD, MsmExpert, MsmOptions};
use loci_core::Matcher;
use loci_matcher_baseline::{CoarseClassMatcher, TagSimilarityMatcher};
use loci_plugin::{Configure, PluginConfig};
use serde::Deserialize;
use std::sync::Arc;

/// Matchers the plugin build can use.
pub const PLUGIN_MATCHERS: [&str; 2] = ["tag-similarity", "coarse"];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    #[serde(default = "default_matcher")]
    matcher: String,
    #[serde(default = "default_threshold")]
    threshold: f32,
    #[serde(default = "default_sigma_l")]
    sigma_l: f64,
    #[serde(default = "default_aggregation")]
    aggregation: String,
}

fn default_matcher() -> String {
    "tag-similarity".into()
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
        "matcher": {"default": "tag-similarity", "doc": "tag-similarity or coarse (the plugin build has no learned matcher)"},
        "threshold": {"default": 0.8, "doc": "Hungarian matching threshold in (0, 1] (paper §Approach Details: 0.8)"},
        "sigma_l": {"default": 0.4673, "doc": "σ_l of eq. 5 (paper: 0.4673, fit on Seattle)"},
        "aggregation": {"default": "sum", "doc": "how kept matches make a patch score: sum (paper), max, log-odds"}
    }"#;
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: Options = config.options()?;
        let map = config.context.load_map()?;
        let patches = config.context.patch_grid()?;
        let matcher: Arc<dyn Matcher> = match o.matcher.as_str() {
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

loci_plugin::export_expert!(
    MsmExpert,
    "msm",
    env!("CARGO_PKG_VERSION"),
    "MSM expert: matcher scores → per-patch Hungarian assignment with dummies, uniqueness weights, Gaussian likelihood (eq. 5)"
);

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
        assert_eq!(v.as_object().unwrap().len(), 4);
    }
}
