//! The VLM extraction stage as an extractor plugin: swap VLM backends without rebuilding
//! the framework — the library is configured entirely by its options.
//!
//! Options (strict):
//! - `backend`: the backend config object of `loci extract --config` (`backend`, `model`,
//!   `base_url`, `api_key_env`, `timeout_s`, `max_in_flight`, `requests_per_minute`,
//!   `max_retries`, `max_answer_retries`, prices, …);
//! - `panoramas` (optional): the panorama directory or CSV, to find each panorama's image
//!   by id;
//! - `prompt_dir` (optional): an extraction prompt directory (default: the shipped one);
//! - `view_px` (optional): side of the pinhole views.

use loci_core::{Annotation, ComponentError, Extractor, Panorama};
use loci_extractor_vlm::VlmExtractor;
use loci_extractor_vlm::client::BackendConfig;
use loci_extractor_vlm::extract::ViewOptions;
use loci_extractor_vlm::prompt::{Prompt, Stage};
use loci_plugin::{Configure, PluginConfig};
use serde::Deserialize;
use std::path::PathBuf;

/// The plugin.
pub struct VlmPlugin(VlmExtractor);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    backend: BackendConfig,
    #[serde(default)]
    panoramas: Option<PathBuf>,
    #[serde(default)]
    prompt_dir: Option<PathBuf>,
    #[serde(default)]
    view_px: Option<u32>,
}

impl Configure for VlmPlugin {
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: Options = config.options()?;
        let prompt = match &o.prompt_dir {
            Some(d) => Prompt::load(Stage::Extraction, d).map_err(|e| e.to_string())?,
            None => Prompt::extraction(),
        };
        let views = ViewOptions {
            side_px: o.view_px,
            ..ViewOptions::default()
        };
        VlmExtractor::new(o.backend, prompt, o.panoramas.as_deref(), views)
            .map(VlmPlugin)
            .map_err(|e| e.to_string())
    }
}

impl Extractor for VlmPlugin {
    fn name(&self) -> &str {
        "vlm-plugin"
    }
    fn extract(&self, panorama: &Panorama) -> Result<Vec<Annotation>, ComponentError> {
        self.0.extract(panorama)
    }
}

loci_plugin::export_extractor!(
    VlmPlugin,
    "vlm-plugin",
    env!("CARGO_PKG_VERSION"),
    "VLM landmark extraction over an OpenAI-compatible or Gemini HTTP API"
);
