//! Every built-in component, registered once: its name, summary, typed options (with their
//! defaults — the paper's numbers, cited in the component crates), how the command line's
//! flags fill them, and its constructor. [`register_all`] is the only place a built-in
//! component's name is written.

use crate::flags::{ComponentFlags, ExtractorArgs, PLUGIN};
use crate::registry::{
    BuildContext, Built, ComponentOptions, FilterStart, FlagsFn, Registry, Spec, build_plugin,
    resolve_plugin_options,
};
use anyhow::{Context, Result, bail};
use loci_config::ComponentConfig;
use loci_core::{Extractor, Filter, FilterError};
use loci_expert_msm::{Aggregation, MsmExpert, MsmIndex, MsmOptions};
use loci_expert_oracle::OracleExpert;
use loci_extractor_replay::{Missing, ReplayExtractor};
use loci_extractor_sim::{SimOptions, SimulatedExtractor};
use loci_filter_histogram::{HistogramFilter, HistogramOptions, Prior};
use loci_filter_particle::ParticleConfig;
use loci_matcher_baseline::{CoarseClassMatcher, TagSimilarityMatcher};
use loci_matcher_learned::saved::{LearnedMatcher, MapCacheStatus};
use loci_plugin::abi::Kind;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::marker::PhantomData;
use std::path::PathBuf;
use std::sync::Arc;

/// The built-in components' names: written here once, used by the registrations below and
/// by front ends that compose configurations in code (the demo, `fit-sigma`).
pub mod names {
    /// The MSM expert.
    pub const MSM: &str = "msm";
    /// The oracle expert.
    pub const ORACLE: &str = "oracle";
    /// The particle filter.
    pub const PARTICLE: &str = "particle";
    /// The replay extractor.
    pub const REPLAY: &str = "replay";
    /// The live VLM extractor.
    pub const VLM: &str = "vlm";
    /// The offline OCR extractor.
    pub const OCR: &str = loci_extractor_ocr::NAME;
    /// The learned matcher.
    pub const LEARNED: &str = "learned";
    /// The tag-similarity matcher.
    pub const TAG_SIMILARITY: &str = "tag-similarity";
    /// The coarse-class matcher.
    pub const COARSE: &str = "coarse";
    /// The WAG image expert.
    pub const WAG: &str = "wag";
    /// The simulated image expert.
    pub const WAG_SIM: &str = "wag-sim";
}

/// The matcher of the MSM expert when none is given.
pub const DEFAULT_MATCHER: &str = names::LEARNED;

/// Registers every built-in component.
pub fn register_all(r: &mut Registry) {
    // Experts.
    r.register::<MsmExpertOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: names::MSM,
            summary: "MSM expert: extractor → matcher → Hungarian patch scores → Gaussian likelihood (eq. 5)",
            needs_annotations: true,
            simulator: false,
        },
        flags(|f, r| {
            Ok(MsmExpertOptions {
                matcher: f.msm.matcher_component(r)?,
                threshold: f.msm.threshold,
                sigma_l: f.msm.sigma_l,
                aggregation: parse_choice(&f.msm.aggregation, "--aggregation")?,
            })
        }),
        |o, ctx| Ok(Built::Expert(Arc::new(msm_expert(&o, ctx)?))),
    );
    r.register::<OracleOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: names::ORACLE,
            summary: "simulated position fix around the truth (a bound, not a method)",
            needs_annotations: false,
            simulator: true,
        },
        flags(|f, _| {
            Ok(OracleOptions {
                sigma_m: f.oracle_sigma_m,
            })
        }),
        |o, ctx| {
            Ok(Built::Expert(Arc::new(OracleExpert::new(
                ctx.patches,
                o.sigma_m,
            )?)))
        },
    );
    r.register::<SimImageOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: names::WAG_SIM,
            summary: "simulated image expert: WAG-like similarities from the truth (peak, correlated confusion, noise), eq. 6 (a simulator, not a method)",
            needs_annotations: false,
            simulator: true,
        },
        flags(|f, _| {
            Ok(SimImageOptions {
                sigma: f
                    .wag
                    .sigma_wag
                    .unwrap_or(SimImageOptions::default().sigma),
                seed: f.extractor.sim_seed,
                ..SimImageOptions::default()
            })
        }),
        |o, ctx| {
            Ok(Built::Expert(Arc::new(
                loci_expert_wag::simulated::SimImageExpert::new(ctx.patches, o)?,
            )))
        },
    );
    r.register::<WagOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: names::WAG,
            summary: "WAG image expert: panorama vs overhead-patch embeddings, cosine similarity, eq. 6",
            needs_annotations: false,
            simulator: false,
        },
        flags(|f, _| Ok(f.wag.options())),
        |o, ctx| Ok(Built::Expert(Arc::new(wag_expert(&o, ctx)?))),
    );
    register_plugin_ref::<ExpertKind>(r, "an expert plugin given by library path or name");

    // Extractors.
    r.register::<SimulatedOptions, _>(
        Spec {
            kind: Kind::Extractor,
            name: loci_config::DEFAULT_EXTRACTOR,
            summary: "the VLM simulator (paper human-evaluation rates; needs true positions)",
            needs_annotations: false,
            simulator: true,
        },
        flags(|f, _| Ok(SimulatedOptions::from_flags(&f.extractor))),
        |o, ctx| {
            Ok(Built::Extractor(Arc::new(SimulatedExtractor::new(
                ctx.map.clone(),
                o.to_sim_options(ctx.patches.side_m())?,
            )?)))
        },
    );
    r.register::<ReplayOptions, _>(
        Spec {
            kind: Kind::Extractor,
            name: names::REPLAY,
            summary: "stored annotations from an annotation JSONL file, by panorama id",
            needs_annotations: false,
            simulator: false,
        },
        flags(|f, _| {
            Ok(ReplayOptions {
                annotations: f.extractor.annotations.clone(),
                missing: parse_choice(&f.extractor.missing_annotations, "--missing-annotations")?,
            })
        }),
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
    r.register::<VlmOptions, _>(
        Spec {
            kind: Kind::Extractor,
            name: names::VLM,
            summary: "a VLM over an OpenAI-compatible or Gemini HTTP API, asked live (loci extract + replay for evaluations)",
            needs_annotations: false,
            simulator: false,
        },
        flags(|f, _| {
            Ok(VlmOptions {
                config: f.extractor.vlm_config.clone(),
                // `--panorama-dir` is the run's `panoramas`, handed to every component.
                panoramas: None,
                view_px: f.extractor.vlm_view_px,
            })
        }),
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
    r.register::<loci_extractor_ocr::OcrOptions, _>(
        Spec {
            kind: Kind::Extractor,
            name: names::OCR,
            summary: "offline OCR of signs and house numbers (PP-OCRv4 through ONNX Runtime): names, house numbers, lexicon categories",
            needs_annotations: false,
            simulator: false,
        },
        flags(|f, _| {
            // `--panorama-dir` is the run's `panoramas`, handed to every component.
            Ok(f.extractor.ocr.options(None, f.extractor.vlm_view_px))
        }),
        |o, _ctx| {
            let x = loci_extractor_ocr::OcrExtractor::new(o, &crate::encoders::models_dir())?;
            eprintln!(
                "extractor: OCR {} {} (read live at every step)",
                loci_extractor_ocr::extractor::MODEL,
                x.version()
            );
            Ok(Built::Extractor(Arc::new(x)))
        },
    );
    register_plugin_ref::<ExtractorKind>(r, "an extractor plugin given by library path or name");

    // Matchers.
    r.register::<LearnedOptions, _>(
        Spec {
            kind: Kind::Matcher,
            name: DEFAULT_MATCHER,
            summary: "the learned correspondence classifier (default: the shipped Helsinki model)",
            needs_annotations: false,
            simulator: false,
        },
        flags(|f, _| {
            Ok(LearnedOptions {
                model: f.msm.model.clone(),
                embeddings: f.msm.embeddings.clone(),
            })
        }),
        |o, ctx| Ok(Built::Matcher(learned_matcher(&o, ctx)?)),
    );
    r.register::<NoOptions, _>(
        Spec {
            kind: Kind::Matcher,
            name: names::TAG_SIMILARITY,
            summary: "names, categories and house numbers (instance-level semantics)",
            needs_annotations: false,
            simulator: false,
        },
        None,
        |_, _| Ok(Built::Matcher(Arc::new(TagSimilarityMatcher::new()))),
    );
    r.register::<NoOptions, _>(
        Spec {
            kind: Kind::Matcher,
            name: names::COARSE,
            summary: "category keys only (what a rasterized OSM map keeps)",
            needs_annotations: false,
            simulator: false,
        },
        None,
        |_, _| Ok(Built::Matcher(Arc::new(CoarseClassMatcher))),
    );
    register_plugin_ref::<MatcherKind>(r, "a matcher plugin given by library path or name");

    // Filters.
    r.register::<HistogramFilterOptions, _>(
        Spec {
            kind: Kind::Filter,
            name: loci_config::DEFAULT_FILTER,
            summary: "histogram Bayes filter over the cell grid",
            needs_annotations: false,
            simulator: false,
        },
        flags(|f, _| {
            let a = &f.filter;
            if a.particles.is_some()
                || a.filter_seed.is_some()
                || a.roughening_k.is_some()
                || a.uniform_fraction.is_some()
                || a.resample_ess_fraction.is_some()
            {
                bail!(
                    "--particles, --filter-seed, --roughening-k, --uniform-fraction and --resample-ess-fraction apply to --filter particle, not the histogram filter"
                );
            }
            Ok(HistogramFilterOptions {
                sigma_n_m_per_sqrt_m: f.filter.sigma_n_m_per_sqrt_m,
                prior: parse_choice(&f.filter.prior, "--prior")?,
                prior_sigma_m: f.filter.prior_sigma_m,
                ..HistogramFilterOptions::default()
            })
        }),
        |o, ctx| Ok(Built::Filter(histogram_filter(&o, *ctx.grid))),
    );
    r.register::<ParticleFilterOptions, _>(
        Spec {
            kind: Kind::Filter,
            name: names::PARTICLE,
            summary: "Monte Carlo localization: particles with the histogram filter's motion model and likelihood field",
            needs_annotations: false,
            simulator: false,
        },
        flags(|f, _| {
            let a = &f.filter;
            let d = ParticleConfig::default();
            Ok(ParticleFilterOptions(ParticleConfig {
                particles: a.particles.unwrap_or(d.particles),
                sigma_n_m_per_sqrt_m: a.sigma_n_m_per_sqrt_m,
                prior: parse_choice(&a.prior, "--prior")?,
                prior_sigma_m: a.prior_sigma_m,
                resample_ess_fraction: a.resample_ess_fraction.unwrap_or(d.resample_ess_fraction),
                roughening_k: a.roughening_k.unwrap_or(d.roughening_k),
                uniform_fraction: a.uniform_fraction.unwrap_or(d.uniform_fraction),
                seed: a.filter_seed.unwrap_or(d.seed),
            }))
        }),
        |o, ctx| Ok(Built::Filter(particle_filter(&o.0, *ctx.grid)?)),
    );
    register_plugin_ref::<FilterKind>(r, "a filter plugin given by library path or name");
}

/// A `from_flags` that serialises typed options.
fn flags<O: Serialize + 'static>(
    f: impl Fn(&ComponentFlags, &Registry) -> Result<O> + Send + Sync + 'static,
) -> Option<Box<FlagsFn>> {
    Some(Box::new(move |flags, r| {
        let o = f(flags, r)?;
        match serde_json::to_value(o)? {
            Value::Object(mut m) => {
                m.values_mut().for_each(crate::registry::shortest_f32);
                Ok(m)
            }
            other => bail!("options must be an object, got {other}"),
        }
    }))
}

/// A flag value as one of a serde enum's names, with the known names in the error.
fn parse_choice<T: serde::de::DeserializeOwned>(value: &str, flag: &str) -> Result<T> {
    serde_json::from_value(Value::String(value.to_owned()))
        .map_err(|e| anyhow::anyhow!("{flag} {value}: {e}"))
}

/// No options.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoOptions {}

impl ComponentOptions for NoOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[];
}

/// How kept matches are combined into a patch score.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AggregationChoice {
    /// Σ w_i · C_ij (paper).
    #[default]
    Sum,
    /// max w_i · C_ij.
    Max,
    /// Σ w_i · logit C_ij.
    LogOdds,
}

/// Options of the MSM expert.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MsmExpertOptions {
    /// The matcher that scores annotations against map bundles.
    pub matcher: ComponentConfig,
    /// Hungarian matching threshold.
    #[serde(serialize_with = "loci_config::f32_shortest")]
    pub threshold: f32,
    /// σ_l of eq. 5.
    pub sigma_l: f64,
    /// Patch-score aggregation.
    pub aggregation: AggregationChoice,
}

impl Default for MsmExpertOptions {
    fn default() -> Self {
        let d = MsmOptions::default();
        MsmExpertOptions {
            matcher: ComponentConfig::new(DEFAULT_MATCHER),
            threshold: d.threshold,
            sigma_l: d.sigma_l,
            aggregation: AggregationChoice::Sum,
        }
    }
}

impl ComponentOptions for MsmExpertOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        (
            "matcher",
            "the matcher, a component table `{ type = NAME, … }` (default learned, the shipped model)",
        ),
        (
            "threshold",
            "Hungarian matching threshold in (0, 1] (paper §Approach Details: 0.8; the reference code 0.3)",
        ),
        (
            "sigma_l",
            "σ_l of the landmark likelihood, eq. 5 (paper: 0.4673, fit on Seattle)",
        ),
        (
            "aggregation",
            "how kept matches make a patch score: sum (paper), max, log-odds",
        ),
    ];
    fn resolve(&mut self, registry: &Registry, at: &str) -> Result<()> {
        self.matcher = registry.resolve(Kind::Matcher, &self.matcher, &format!("{at}.matcher"))?;
        Ok(())
    }
}

impl MsmExpertOptions {
    /// The expert crate's options.
    pub fn msm_options(&self) -> MsmOptions {
        MsmOptions {
            threshold: self.threshold,
            sigma_l: self.sigma_l,
            aggregation: match self.aggregation {
                AggregationChoice::Sum => Aggregation::Sum,
                AggregationChoice::Max => Aggregation::Max,
                AggregationChoice::LogOdds => Aggregation::WeightedLogOdds,
            },
        }
    }
}

/// The MSM expert for `o` (its matcher built through the registry), sharing one landmark
/// index per map and patch grid.
pub fn msm_expert(o: &MsmExpertOptions, ctx: &BuildContext<'_>) -> Result<MsmExpert> {
    let index = ctx
        .shared
        .get_or_insert(|| MsmIndex::from_map(ctx.map, ctx.patches));
    let matcher = ctx.registry.build_matcher(&o.matcher, ctx)?;
    MsmExpert::with_index(index, ctx.bundles.clone(), matcher, o.msm_options())
        .context("configuring the MSM expert")
}

/// Options of the oracle.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OracleOptions {
    /// σ, metres.
    pub sigma_m: f64,
}

impl Default for OracleOptions {
    fn default() -> Self {
        OracleOptions {
            sigma_m: loci_expert_oracle::DEFAULT_SIGMA_M,
        }
    }
}

impl ComponentOptions for OracleOptions {
    const DOCS: &'static [(&'static str, &'static str)] =
        &[("sigma_m", "σ of the simulated position fix, metres (50)")];
}

/// Options of the simulated image expert: its parameters themselves (defaults:
/// `loci_expert_wag::simulated`'s calibration, docs/image-expert.md).
pub type SimImageOptions = loci_expert_wag::simulated::SimImageParams;

impl ComponentOptions for SimImageOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        (
            "seed",
            "seed of the appearance field and of the noise (per panorama id)",
        ),
        (
            "peak",
            "height of the similarity peak at the true position (cosine units)",
        ),
        (
            "peak_length_m",
            "Gaussian width of the peak, metres (patches holding the truth off-centre get part: semi-positives)",
        ),
        (
            "confusion",
            "weight of the appearance similarity ⟨a(patch), a(truth)⟩ (self-similar areas)",
        ),
        (
            "confusion_length_m",
            "correlation length of the random appearance field, metres (how slowly confusion changes along a path)",
        ),
        ("noise", "σ of independent per-patch noise"),
        (
            "sigma",
            "σ_WAG of eq. 6: the simulator's own maximum-likelihood fit on its calibration set (0.3309; docs/image-expert.md), not the paper's 0.1809",
        ),
    ];
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        self.validate()
            .map_err(|m| anyhow::anyhow!("at `{at}`: {m}"))
    }
}

/// Options of the WAG image expert.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WagOptions {
    /// Patch embeddings: a `.wag` store or `.npy` `[P, D]` in the run's patch order (required).
    pub patch_embeddings: Option<PathBuf>,
    /// Panorama embeddings `.npy` `[N, D]` with ids in `<file>.csv`.
    pub panorama_embeddings: Option<PathBuf>,
    /// Panorama encoder (ONNX + sidecar) for panoramas not in `panorama_embeddings`.
    pub panorama_model: Option<PathBuf>,
    /// Patch storage: auto, f32 or int8.
    pub storage: String,
    /// σ_WAG of eq. 6.
    pub sigma: f64,
}

impl Default for WagOptions {
    fn default() -> Self {
        WagOptions {
            patch_embeddings: None,
            panorama_embeddings: None,
            panorama_model: None,
            storage: "auto".into(),
            sigma: loci_expert_wag::DEFAULT_SIGMA_WAG,
        }
    }
}

impl ComponentOptions for WagOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        (
            "patch_embeddings",
            "overhead-patch embeddings: a .wag store from `loci wag embed`, or .npy float32 [patches, dim] in the run's patch order (`loci wag patches` lists the order) (required)",
        ),
        (
            "panorama_embeddings",
            "panorama embeddings, .npy float32 [panoramas, dim], with `<file>.csv` naming each row's panorama_id (`loci wag embed-panoramas`); this or panorama_model is required",
        ),
        (
            "panorama_model",
            "panorama encoder, ONNX with its `<model>.onnx.json` sidecar: encodes the pictures of panoramas not in panorama_embeddings",
        ),
        (
            "storage",
            "patch embeddings in memory: f32, int8 (a quarter of the memory traffic, rankings kept) or auto (int8 above 64 MiB of f32)",
        ),
        (
            "sigma",
            "σ_WAG of eq. 6 (paper §Baselines: 0.1809, fit on Seattle; WAG+OSM 0.2462, LOCI-EF 0.1876)",
        ),
    ];
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        loci_expert_wag::Storage::parse(&self.storage)
            .map_err(|m| anyhow::anyhow!("at `{at}`: {m}"))?;
        if self.patch_embeddings.is_none()
            || (self.panorama_embeddings.is_none() && self.panorama_model.is_none())
        {
            bail!(
                "at `{at}`: wag needs `patch_embeddings` and `panorama_embeddings` or `panorama_model` (--wag-patch-embeddings, --wag-panorama-embeddings, --wag-panorama-model)"
            );
        }
        Ok(())
    }
}

/// The WAG expert for `o`; its patch embeddings must be one per patch of the run.
pub fn wag_expert(o: &WagOptions, ctx: &BuildContext<'_>) -> Result<loci_expert_wag::WagExpert> {
    let Some(pf) = &o.patch_embeddings else {
        bail!("wag needs `patch_embeddings`");
    };
    let hash = loci_expert_wag::embed::patches_hash(ctx.map.frame(), ctx.patches);
    let patches = loci_expert_wag::Embeddings::from_file(pf, Some(&hash))?;
    if patches.rows() != ctx.patches.len() {
        bail!(
            "{}: {} patch embeddings but the run's patch grid has {} patches (embed the patches `loci wag patches` lists, in that order)",
            pf.display(),
            patches.rows(),
            ctx.patches.len()
        );
    }
    let panoramas = match &o.panorama_embeddings {
        Some(qf) => Some(Arc::new(loci_expert_wag::PanoramaEmbeddings::read(qf)?)),
        None => None,
    };
    let encoder = match &o.panorama_model {
        Some(m) => Some(Arc::new(loci_expert_wag::encoder::ImageEncoder::load(
            m,
            &crate::encoders::onnx_runtime()?,
            std::thread::available_parallelism().map_or(1, |n| n.get()),
        )?)),
        None => None,
    };
    let missing = patches.missing().len();
    let storage = loci_expert_wag::Storage::parse(&o.storage).map_err(anyhow::Error::msg)?;
    let patches = loci_expert_wag::PatchMatrix::new(patches, storage);
    eprintln!(
        "wag: {} patch embeddings of dimension {} ({}, {:.0} MB; {} without imagery), {} panorama embeddings{}, σ = {}",
        patches.rows(),
        patches.dim(),
        patches.storage_name(),
        patches.bytes() as f64 / 1e6,
        missing,
        panoramas.as_ref().map_or(0, |p| p.len()),
        encoder
            .as_ref()
            .map(|e| format!(", panorama encoder {}", e.model().display()))
            .unwrap_or_default(),
        o.sigma
    );
    Ok(loci_expert_wag::WagExpert::with_sources(
        Arc::new(patches),
        panoramas,
        encoder,
        o.sigma,
    )?)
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
            .map_err(|m| anyhow::anyhow!("at `{at}.style`: {m}"))?;
        Ok(())
    }
}

impl SimulatedOptions {
    /// From the `--sim-*` flags.
    pub fn from_flags(x: &ExtractorArgs) -> SimulatedOptions {
        SimulatedOptions {
            seed: x.sim_seed,
            mean_annotations: x.sim_mean_annotations,
            p_valid: x.sim_p_valid,
            p_minor: x.sim_p_minor,
            p_invalid: x.sim_p_invalid,
            style: x.sim_style.clone(),
        }
    }

    /// The simulator's options for patches of `patch_side_m` (what the observer sees); an
    /// unknown style is an error listing the known ones.
    pub fn to_sim_options(&self, patch_side_m: f64) -> Result<SimOptions> {
        Ok(SimOptions {
            mean_annotations_per_panorama: self.mean_annotations,
            p_valid: self.p_valid,
            p_minor: self.p_minor,
            p_invalid: self.p_invalid,
            style: loci_extractor_sim::DescribeStyle::by_name(&self.style)
                .map_err(anyhow::Error::msg)?,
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

/// Options of the learned matcher.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnedOptions {
    /// Model weights (default: the shipped model).
    pub model: Option<PathBuf>,
    /// Value embeddings for file-encoder models.
    pub embeddings: Option<PathBuf>,
}

impl ComponentOptions for LearnedOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        (
            "model",
            "trained model (.safetensors with its .json header; default: the shipped models/loci-matcher-helsinki.safetensors)",
        ),
        (
            "embeddings",
            "value embeddings (JSONL) for a model trained with a file encoder",
        ),
    ];
}

/// The learned matcher for `o`, its map side prepared for `ctx.bundles` now (and cached
/// next to the map file).
pub fn learned_matcher(
    o: &LearnedOptions,
    ctx: &BuildContext<'_>,
) -> Result<Arc<dyn loci_core::Matcher>> {
    let model = match &o.model {
        Some(m) => m.clone(),
        None => crate::encoders::default_model().ok_or_else(|| {
            anyhow::anyhow!(
                "learned matcher: no `model` given and the shipped model {} is missing (train one with `loci matcher train`)",
                crate::encoders::DEFAULT_MODEL
            )
        })?,
    };
    let mut m = crate::encoders::load_matcher(&model, o.embeddings.as_deref())?;
    if let Some(f) = ctx.map_file {
        m = m.with_map_cache(LearnedMatcher::cache_file_for(f));
    }
    eprintln!(
        "matcher: learned model {} (value encoder {}, kept epoch {})",
        model.display(),
        m.header().encoder.id,
        m.header().best_epoch
    );
    let t = std::time::Instant::now();
    m.prepare(&ctx.bundles)?;
    let how = match m.cache_status() {
        MapCacheStatus::Loaded(f) => format!("read from {}", f.display()),
        MapCacheStatus::Written(f) => format!("computed, cached in {}", f.display()),
        MapCacheStatus::WriteFailed(f, e) => {
            format!("computed; could not cache it in {}: {e}", f.display())
        }
        MapCacheStatus::Computed | MapCacheStatus::None => "computed".into(),
    };
    eprintln!(
        "matcher: map side of {} bundles {how} ({:.1} s)",
        ctx.bundles.len(),
        t.elapsed().as_secs_f64()
    );
    Ok(Arc::new(m))
}

/// The initial belief.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PriorChoice {
    /// Uniform over the whole grid (the paper's setting).
    #[default]
    Uniform,
    /// Gaussian around each path's true start (tracking studies).
    Start,
}

/// Options of the histogram filter.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HistogramFilterOptions {
    /// Motion blur σ_n, m/√m.
    pub sigma_n_m_per_sqrt_m: f64,
    /// Initial belief.
    pub prior: PriorChoice,
    /// σ of the start prior, metres.
    pub prior_sigma_m: f64,
    /// Blur below this many cells is skipped.
    pub min_blur_cells: f64,
}

impl Default for HistogramFilterOptions {
    fn default() -> Self {
        let d = HistogramOptions::default();
        HistogramFilterOptions {
            sigma_n_m_per_sqrt_m: d.sigma_n_m_per_sqrt_m,
            prior: PriorChoice::Uniform,
            prior_sigma_m: loci_filter_histogram::DEFAULT_PRIOR_SIGMA_M,
            min_blur_cells: d.min_blur_cells,
        }
    }
}

impl ComponentOptions for HistogramFilterOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        (
            "sigma_n_m_per_sqrt_m",
            "motion blur σ_n, m/√m (paper §Approach D: 0.141; the reference code 0.05)",
        ),
        (
            "prior",
            "initial belief: uniform (the paper) or start (Gaussian around each path's true start)",
        ),
        ("prior_sigma_m", "σ of the start prior, metres (50)"),
        (
            "min_blur_cells",
            "blur below this many cells is skipped (the reference's 0.1)",
        ),
    ];
}

/// One histogram filter per path for `o` over `grid`.
pub fn histogram_filter(
    o: &HistogramFilterOptions,
    grid: loci_core::CellGrid,
) -> crate::registry::FilterMaker {
    let opts = HistogramOptions {
        sigma_n_m_per_sqrt_m: o.sigma_n_m_per_sqrt_m,
        min_blur_cells: o.min_blur_cells,
    };
    let (prior, prior_sigma_m) = (o.prior, o.prior_sigma_m);
    Arc::new(
        move |p: &FilterStart| -> Result<Box<dyn Filter>, FilterError> {
            let prior = match (prior, p.start_m) {
                (PriorChoice::Uniform, _) => Prior::Uniform,
                (PriorChoice::Start, Some(centre_m)) => Prior::Gaussian {
                    centre_m,
                    sigma_m: prior_sigma_m,
                },
                (PriorChoice::Start, None) => {
                    return Err(FilterError::Component(loci_core::ComponentError::new(
                        loci_config::DEFAULT_FILTER,
                        format!(
                            "prior = start, but path {} came without its start pose",
                            p.path_id
                        ),
                    )));
                }
            };
            Ok(Box::new(HistogramFilter::new(grid, opts, prior)?))
        },
    )
}

/// Options of the particle filter (`loci_filter_particle::ParticleConfig`, shared with its
/// plugin).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ParticleFilterOptions(pub ParticleConfig);

impl ComponentOptions for ParticleFilterOptions {
    const DOCS: &'static [(&'static str, &'static str)] = loci_filter_particle::config::OPTION_DOCS;
}

/// One particle filter per path (seeded from the path id), after checking that the
/// particles of every path in flight fit in memory.
pub fn particle_filter(
    o: &ParticleConfig,
    grid: loci_core::CellGrid,
) -> Result<crate::registry::FilterMaker> {
    if o.particles == 0 || o.particles > loci_filter_particle::MAX_PARTICLES {
        bail!(
            "filter.particles = {}: must be between 1 and {}",
            o.particles,
            loci_filter_particle::MAX_PARTICLES
        );
    }
    let in_flight = rayon::current_num_threads().max(1) as f64;
    let need = loci_filter_particle::bytes_for(o.particles, grid.len()) as f64 * in_flight;
    if let Some(avail) = crate::footprint::available_bytes()
        && need > 0.8 * avail
    {
        bail!(
            "filter.particles = {}: {} paths in flight need about {:.1} GB for their particles ({:.0} bytes per particle, {} cells), but {:.1} GB are available; use fewer particles or fewer threads (RAYON_NUM_THREADS)",
            o.particles,
            in_flight,
            need / 1e9,
            loci_filter_particle::bytes_for(o.particles, 0) as f64 / o.particles as f64,
            grid.len(),
            avail / 1e9
        );
    }
    let o = o.clone();
    // Options are checked once now, on a one-particle filter, so bad values fail before the
    // run starts.
    loci_filter_particle::ParticleConfig {
        particles: 1,
        prior: loci_filter_particle::config::PriorChoice::Uniform,
        ..o.clone()
    }
    .build(grid, 0, None)?;
    Ok(Arc::new(
        move |p: &FilterStart| -> Result<Box<dyn Filter>, FilterError> {
            Ok(Box::new(o.build(grid, p.path_id, p.start_m)?))
        },
    ))
}

/// The kind a [`PluginRef`] registration is for.
pub trait PluginKind: 'static {
    /// The kind.
    const KIND: Kind;
}
/// Experts.
pub struct ExpertKind;
/// Extractors.
pub struct ExtractorKind;
/// Matchers.
pub struct MatcherKind;
/// Filters.
pub struct FilterKind;
impl PluginKind for ExpertKind {
    const KIND: Kind = Kind::Expert;
}
impl PluginKind for ExtractorKind {
    const KIND: Kind = Kind::Extractor;
}
impl PluginKind for MatcherKind {
    const KIND: Kind = Kind::Matcher;
}
impl PluginKind for FilterKind {
    const KIND: Kind = Kind::Filter;
}

/// `{ type = "plugin", library = PATH|NAME, options = { … } }`: a plugin given by its
/// library path (not opened until the run, so a script can be checked before its plugin is
/// built) or by its registered name (then its options are checked against its schema).
#[derive(Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, bound = "")]
pub struct PluginRef<K: PluginKind> {
    /// The library path or registered name (required).
    pub library: Option<PathBuf>,
    /// The plugin's own options.
    pub options: Map<String, Value>,
    #[serde(skip)]
    kind: PhantomData<K>,
}

impl<K: PluginKind> Default for PluginRef<K> {
    fn default() -> Self {
        PluginRef {
            library: None,
            options: Map::new(),
            kind: PhantomData,
        }
    }
}

impl<K: PluginKind> ComponentOptions for PluginRef<K> {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        (
            "library",
            "the plugin: a library path (.so) or the name it is registered under (required)",
        ),
        ("options", "the plugin's own options, a table"),
    ];
    fn resolve(&mut self, registry: &Registry, at: &str) -> Result<()> {
        let Some(lib) = &self.library else {
            bail!("at `{at}`: a plugin needs `library`, a library path or a registered name");
        };
        if !crate::registry::is_path(lib) {
            let l = registry
                .plugin(K::KIND, lib)
                .with_context(|| format!("at `{at}.library`"))?;
            self.options = resolve_plugin_options(
                &l,
                std::mem::take(&mut self.options),
                &format!("{at}.options"),
            )?;
        }
        Ok(())
    }
}

fn register_plugin_ref<K: PluginKind>(r: &mut Registry, summary: &'static str) {
    r.register::<PluginRef<K>, _>(
        Spec {
            kind: K::KIND,
            name: PLUGIN,
            summary,
            needs_annotations: true,
            simulator: false,
        },
        None,
        |o, ctx| {
            let Some(spec) = &o.library else {
                bail!("a plugin needs `library`");
            };
            let lib = ctx.registry.plugin(K::KIND, spec)?;
            let options = if crate::registry::is_path(spec) {
                resolve_plugin_options(&lib, o.options.clone(), "options")?
            } else {
                o.options.clone()
            };
            build_plugin(K::KIND, &lib, &options, ctx)
        },
    );
}
