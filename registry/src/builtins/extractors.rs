//! The built-in extractors: the VLM simulator, replay, the live VLM and OCR — their options,
//! flags and constructors.

use super::names;
use super::plugin_ref::{ExtractorKind, register_plugin_ref};
use crate::error::{Context, Result, bail};
use crate::{Built, ComponentOptions, Registry, Spec};
use loci_core::Extractor;
use loci_extractor_replay::ReplayExtractor;
use loci_extractor_sim::SimulatedExtractor;
use loci_plugin::abi::Kind;
use std::sync::Arc;

/// Registers every built-in extractor.
pub(super) fn register(r: &mut Registry) {
    simulated(r);
    replay(r);
    vlm(r);
    ocr(r);
    plugin_ref(r);
}

/// The VLM simulator (a simulator).
fn simulated(r: &mut Registry) {
    r.register::<SimulatedOptions, _>(
        Spec {
            kind: Kind::Extractor,
            name: loci_config::DEFAULT_EXTRACTOR,
            summary: "the VLM simulator (paper human-evaluation rates; needs true positions)",
            needs_annotations: false,
            simulator: true,
        },
        |o, ctx| {
            Ok(Built::Extractor(Arc::new(SimulatedExtractor::new(
                ctx.map.clone(),
                o.to_sim_options(ctx.patches.side_m())?,
            )?)))
        },
    );
}

/// The replay extractor.
fn replay(r: &mut Registry) {
    r.register::<ReplayOptions, _>(
        Spec {
            kind: Kind::Extractor,
            name: names::REPLAY,
            summary: "stored annotations from an annotation JSONL file, by panorama id",
            needs_annotations: false,
            simulator: false,
        },
        |o, _ctx| {
            let Some(file) = &o.annotations else {
                bail!("replay needs `annotations` (--annotations FILE)");
            };
            let r = ReplayExtractor::from_file(file, o.missing)?;
            eprintln!(
                "{}: annotations for {} panoramas ({} annotations without vocabulary tags dropped){}",
                file.display(),
                r.panoramas(),
                r.dropped_empty(),
                if r.replays_simulation() {
                    format!(
                        "; {} of {} records were written by the VLM simulator, so this run's observations count as simulated",
                        r.simulated_records(),
                        r.records()
                    )
                } else {
                    String::new()
                }
            );
            Ok(Built::Extractor(Arc::new(r)))
        },
    );
}

/// The live VLM extractor.
fn vlm(r: &mut Registry) {
    r.register::<VlmOptions, _>(
        Spec {
            kind: Kind::Extractor,
            name: names::VLM,
            summary: "a VLM over an OpenAI-compatible or Gemini HTTP API, asked live (loci extract + replay for evaluations)",
            needs_annotations: false,
            simulator: false,
        },
        |o, _ctx| {
            let Some(file) = &o.config else {
                bail!("vlm needs `config`, a backend config JSON file (--vlm-config FILE)");
            };
            let text = std::fs::read_to_string(file)
                .with_context(|| format!("cannot read {}", file.display()))?;
            let cfg: loci_extractor_vlm::client::BackendConfig = serde_json::from_str(&text)
                .with_context(|| format!("{}: bad backend config", file.display()))?;
            eprintln!(
                "extractor: VLM {} over {} (asked live at every step)",
                cfg.model,
                cfg.backend.name()
            );
            Ok(Built::Extractor(Arc::new(
                loci_extractor_vlm::VlmExtractor::new(
                    cfg,
                    if o.distant {
                        loci_extractor_vlm::prompt::Prompt::extraction_with_distant()
                    } else {
                        loci_extractor_vlm::prompt::Prompt::extraction()
                    },
                    o.panoramas.as_deref(),
                    loci_extractor_vlm::extract::ViewOptions {
                        side_px: o.view_px,
                        ..Default::default()
                    },
                )?,
            )))
        },
    );
}

/// The offline OCR extractor.
fn ocr(r: &mut Registry) {
    r.register::<loci_extractor_ocr::OcrOptions, _>(
        Spec {
            kind: Kind::Extractor,
            name: names::OCR,
            summary: "offline OCR of signs and house numbers (PP-OCRv4 through ONNX Runtime): names, house numbers, lexicon categories",
            needs_annotations: false,
            simulator: false,
        },
        |o, _ctx| {
            let x = loci_extractor_ocr::OcrExtractor::new(o, &crate::models::models_dir())?;
            eprintln!(
                "extractor: OCR {} {} (read live at every step)",
                loci_extractor_ocr::extractor::MODEL,
                x.version()
            );
            Ok(Built::Extractor(Arc::new(x)))
        },
    );
}

/// The `plugin` component of this kind.
fn plugin_ref(r: &mut Registry) {
    register_plugin_ref::<ExtractorKind>(r, "an extractor plugin given by library path or name");
}

/// The simulated extractor's options (defined in `loci-extractor-sim`).
pub use loci_extractor_sim::SimulatedOptions;

impl ComponentOptions for SimulatedOptions {
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        loci_extractor_sim::DescribeStyle::by_name(&self.style)
            .map_err(|m| crate::error::invalid!("at `{at}.style`: {m}"))?;
        Ok(())
    }
}

/// The replay extractor's options (defined in `loci-extractor-replay`).
pub use loci_extractor_replay::ReplayOptions;

impl ComponentOptions for ReplayOptions {
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        if self.annotations.is_none() {
            bail!("at `{at}`: replay needs `annotations`, an annotation JSONL file");
        }
        Ok(())
    }
}

impl ComponentOptions for loci_extractor_ocr::OcrOptions {
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        self.validate().with_context(|| format!("at `{at}`"))
    }
}

/// The VLM extractor's options (defined in `loci-extractor-vlm`).
pub use loci_extractor_vlm::VlmOptions;

impl ComponentOptions for VlmOptions {
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        if self.config.is_none() {
            bail!("at `{at}`: vlm needs `config`, a backend config JSON file");
        }
        Ok(())
    }
}
