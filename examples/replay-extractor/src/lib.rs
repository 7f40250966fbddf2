//! An extractor plugin that replays stored annotations (the annotation JSONL format that
//! `loci simulate` and VLM extraction write), looked up by panorama id — the shape a VLM
//! backend plugin takes, without the network.
//!
//! Options (strict): `annotations` (path of the JSONL file), `missing` (`"error"` or
//! `"empty"`: what a panorama absent from the file gets; default `"error"`).

use loci_core::{Annotation, ComponentError, Extractor, Panorama};
use loci_extractor_replay::{Missing, ReplayExtractor};
use loci_plugin::{Configure, PluginConfig};
use serde::Deserialize;
use std::path::PathBuf;

/// The plugin: the replay extractor of the framework, configured from options.
pub struct ReplayPlugin(ReplayExtractor);

fn default_missing() -> String {
    "error".into()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    annotations: PathBuf,
    #[serde(default = "default_missing")]
    missing: String,
}

impl Configure for ReplayPlugin {
    const OPTIONS_SCHEMA: &'static str = r#"{
        "annotations": {"default": null, "doc": "the annotation JSONL file (required)"},
        "missing": {"default": "error", "doc": "panoramas missing from the file: error or empty"}
    }"#;
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: Options = config.options()?;
        let missing = match o.missing.as_str() {
            "error" => Missing::Error,
            "empty" => Missing::Empty,
            other => return Err(format!("missing = {other:?}; known: error, empty")),
        };
        ReplayExtractor::from_file(&o.annotations, missing)
            .map(ReplayPlugin)
            .map_err(|e| e.to_string())
    }
}

impl Extractor for ReplayPlugin {
    fn name(&self) -> &str {
        "replay-plugin"
    }
    fn extract(&self, panorama: &Panorama) -> Result<Vec<Annotation>, ComponentError> {
        self.0.extract(panorama)
    }
}

loci_plugin::export_extractor!(
    ReplayPlugin,
    "replay-plugin",
    env!("CARGO_PKG_VERSION"),
    "replays stored annotations (annotation JSONL) by panorama id"
);
