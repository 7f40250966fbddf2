//! The MSM expert's options: [`MsmExpertOptions`] for the built-in `msm` (the registry, Lua
//! `{ type = "msm", … }`, the `--threshold`/`--sigma-l`/`--aggregation` flags) and
//! [`MsmPluginOptions`] for its plugin build, which cannot reach the registry and so names
//! its matcher (one of [`PLUGIN_MATCHERS`]) with the learned matcher's two options beside it.
//! Each field's doc comment is its documentation line.

use crate::{Aggregation, DEFAULT_SIGMA_L, DEFAULT_THRESHOLD, MsmOptions, Vetting};
use loci_config::{ComponentConfig, names};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Matchers the plugin build can use.
pub const PLUGIN_MATCHERS: [&str; 3] = [names::LEARNED, names::TAG_SIMILARITY, names::COARSE];

/// Options of `{ type = "msm", … }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct MsmExpertOptions {
    /// The matcher, a component table `{ type = NAME, … }` (default learned, the shipped
    /// model).
    pub matcher: ComponentConfig,
    /// Hungarian matching threshold in (0, 1] (paper §Approach Details: 0.8; the reference
    /// code 0.3).
    #[serde(serialize_with = "loci_config::f32_shortest")]
    pub threshold: f32,
    /// σ_l of the landmark likelihood, eq. 5, in [0.01, 100] (paper: 0.4673, fit on Seattle).
    pub sigma_l: f64,
    /// How kept matches make a patch score: sum (paper), max, log-odds.
    pub aggregation: Aggregation,
    /// Vetting over time, `{ window_m = M, unseen_weight = W }`: an annotation whose landmark
    /// was not reported in the last M metres weighs W (window 0: off, the default;
    /// docs/far-field.md "Vetting").
    pub vetting: Vetting,
}

impl Default for MsmExpertOptions {
    fn default() -> Self {
        MsmExpertOptions {
            matcher: ComponentConfig::new(loci_config::DEFAULT_MATCHER),
            threshold: DEFAULT_THRESHOLD,
            sigma_l: DEFAULT_SIGMA_L,
            aggregation: Aggregation::Sum,
            vetting: Vetting::default(),
        }
    }
}

impl MsmExpertOptions {
    /// The expert's numeric options (the matcher is built by the caller).
    pub fn msm_options(&self) -> MsmOptions {
        MsmOptions {
            threshold: self.threshold,
            sigma_l: self.sigma_l,
            aggregation: self.aggregation,
            vetting: self.vetting,
        }
    }
}

/// Options of the MSM plugin (`libloci_plugin_msm.so`), with the built-in's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct MsmPluginOptions {
    /// learned (the built-in's default, the shipped model), tag-similarity or coarse.
    pub matcher: String,
    /// The learned matcher's model (.safetensors with its .json header; default: the shipped
    /// loci-matcher-helsinki.safetensors).
    pub model: Option<PathBuf>,
    /// Value embeddings (JSONL) for a model trained with a file encoder.
    pub embeddings: Option<PathBuf>,
    /// Hungarian matching threshold in (0, 1] (paper §Approach Details: 0.8).
    #[serde(serialize_with = "loci_config::f32_shortest")]
    pub threshold: f32,
    /// σ_l of eq. 5, in [0.01, 100] (paper: 0.4673, fit on Seattle).
    pub sigma_l: f64,
    /// How kept matches make a patch score: sum (paper), max, log-odds.
    pub aggregation: Aggregation,
    /// Vetting over time (the built-in's `vetting`; off by default).
    pub vetting: Vetting,
}

impl Default for MsmPluginOptions {
    fn default() -> Self {
        let d = MsmExpertOptions::default();
        MsmPluginOptions {
            matcher: d.matcher.type_name,
            model: None,
            embeddings: None,
            threshold: d.threshold,
            sigma_l: d.sigma_l,
            aggregation: d.aggregation,
            vetting: d.vetting,
        }
    }
}
