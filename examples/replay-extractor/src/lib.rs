//! An extractor plugin that replays stored annotations (the annotation JSONL format that
//! `loci simulate` and VLM extraction write), looked up by panorama id — the shape a VLM
//! backend plugin takes, without the network.
//!
//! Options (strict): `annotations` (path of the JSONL file), `missing` (`"error"` or
//! `"empty"`: what a panorama absent from the file gets; default `"error"`).

use loci_core::{Annotation, ComponentError, Extractor, Panorama};
use loci_extractor_replay::{ReplayExtractor, ReplayOptions};
use loci_plugin::{Configure, PluginConfig};

/// The plugin: the replay extractor of the framework, configured from options.
pub struct ReplayPlugin(ReplayExtractor);

impl Configure for ReplayPlugin {
    // The built-in replay's own options type: the same keys, defaults and docs.
    fn options_schema() -> Result<String, String> {
        loci_plugin::options_schema::<ReplayOptions>()
    }
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: ReplayOptions = config.options()?;
        let Some(annotations) = o.annotations else {
            return Err("replay-plugin needs `annotations`, an annotation JSONL file".into());
        };
        ReplayExtractor::from_file(&annotations, o.missing)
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
