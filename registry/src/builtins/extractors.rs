//! The built-in extractors: the VLM simulator, replay, the live VLM and OCR — their options,
//! flags and constructors.

use super::names;
use super::plugin_ref::{ExtractorKind, register_plugin_ref};
use crate::error::{Context, Result, bail};
use crate::{Built, ComponentOptions, Registry, Spec};
use loci_core::Extractor;
use loci_extractor_replay::{Missing, ReplayExtractor};
use loci_extractor_sim::{SimOptions, SimulatedExtractor};
use loci_plugin::abi::Kind;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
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
            let missing = match o.missing {
                MissingChoice::Error => Missing::Error,
                MissingChoice::Empty => Missing::Empty,
            };
            let r = ReplayExtractor::from_file(file, missing)?;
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
                    loci_extractor_vlm::prompt::Prompt::extraction(),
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

/// Options of the VLM simulator (defaults: the paper's human evaluation).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulatedOptions {
    /// Seed.
    pub seed: u64,
    /// Mean annotations per panorama.
    pub mean_annotations: f64,
    /// Share of valid annotations.
    pub p_valid: f64,
    /// Share valid with a minor tag mistake.
    pub p_minor: f64,
    /// Share invalid.
    pub p_invalid: f64,
    /// How valid annotations are described: a preset of `loci_extractor_sim::describe`.
    pub style: String,
}

impl Default for SimulatedOptions {
    fn default() -> Self {
        let d = SimOptions::default();
        SimulatedOptions {
            seed: d.seed,
            mean_annotations: d.mean_annotations_per_panorama,
            p_valid: d.p_valid,
            p_minor: d.p_minor,
            p_invalid: d.p_invalid,
            style: d.style.name.to_owned(),
        }
    }
}

impl ComponentOptions for SimulatedOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        ("seed", "seed of the simulated observations"),
        (
            "mean_annotations",
            "mean annotations per panorama, Poisson (paper dataset table, Chicago: 2.5)",
        ),
        (
            "p_valid",
            "share of valid annotations (paper human evaluation: 0.809)",
        ),
        (
            "p_minor",
            "share valid with a minor tag mistake (paper human evaluation: 0.046)",
        ),
        (
            "p_invalid",
            "share invalid, hallucinated or not present (paper human evaluation: 0.145)",
        ),
        (
            "style",
            "how a valid annotation describes its landmark: verbose (default; held out from the shipped matcher's training), terse (the shipped matcher's training style) or verbatim (the map's tags copied, names noisy: the former simulator); docs/fidelity.md row 24",
        ),
    ];
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        loci_extractor_sim::DescribeStyle::by_name(&self.style)
            .map_err(|m| crate::error::invalid!("at `{at}.style`: {m}"))?;
        Ok(())
    }
}

impl SimulatedOptions {
    /// The simulator's options for patches of `patch_side_m` (what the observer sees); an
    /// unknown style is an error listing the known ones.
    pub fn to_sim_options(&self, patch_side_m: f64) -> Result<SimOptions> {
        Ok(SimOptions {
            mean_annotations_per_panorama: self.mean_annotations,
            p_valid: self.p_valid,
            p_minor: self.p_minor,
            p_invalid: self.p_invalid,
            style: loci_extractor_sim::DescribeStyle::by_name(&self.style)
                .map_err(|message| crate::error::RegistryError::Invalid { message })?,
            visibility_side_m: patch_side_m,
            seed: self.seed,
        })
    }
}

/// What to do with panoramas missing from an annotation file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MissingChoice {
    /// Stop with an error naming the panorama.
    #[default]
    Error,
    /// Treat the panorama as having no annotations.
    Empty,
}

/// Options of the replay extractor.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayOptions {
    /// The annotation JSONL file (required).
    pub annotations: Option<PathBuf>,
    /// Panoramas missing from it.
    pub missing: MissingChoice,
}

impl ComponentOptions for ReplayOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        (
            "annotations",
            "the annotation JSONL file (required; `loci extract` or `loci simulate` writes one)",
        ),
        (
            "missing",
            "panoramas missing from the file: error (default) or empty",
        ),
    ];
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        if self.annotations.is_none() {
            bail!("at `{at}`: replay needs `annotations`, an annotation JSONL file");
        }
        Ok(())
    }
}

impl ComponentOptions for loci_extractor_ocr::OcrOptions {
    const DOCS: &'static [(&'static str, &'static str)] =
        &loci_extractor_ocr::extractor::OPTION_DOCS;
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        self.validate().with_context(|| format!("at `{at}`"))
    }
}

/// Options of the live VLM extractor.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VlmOptions {
    /// Backend config file (required).
    pub config: Option<PathBuf>,
    /// Panorama images: a VIGOR-named directory or a CSV.
    pub panoramas: Option<PathBuf>,
    /// Side of the pinhole views, px.
    pub view_px: Option<u32>,
}

impl ComponentOptions for VlmOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        (
            "config",
            "backend config JSON, the keys of `loci extract --config` (required)",
        ),
        (
            "panoramas",
            "panorama images of this extractor alone: a directory in the VIGOR naming or a CSV path,lat,lon[,id] (the run's `panoramas`, `--panorama-dir`, come first)",
        ),
        (
            "view_px",
            "side of the four pinhole views, px (default 1024; 2048 for panoramas wider than 4096)",
        ),
    ];
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        if self.config.is_none() {
            bail!("at `{at}`: vlm needs `config`, a backend config JSON file");
        }
        Ok(())
    }
}
