//! The built-in experts: MSM, the oracle, the simulated image expert and WAG — their
//! options, flags and constructors.

use super::names;
use super::plugin_ref::{ExpertKind, register_plugin_ref};
use crate::error::{Context, Result, bail};
use crate::{BuildContext, Built, ComponentOptions, Registry, Spec};
use loci_config::ComponentConfig;
use loci_expert_msm::{Aggregation, MsmExpert, MsmIndex, MsmOptions};
use loci_expert_oracle::OracleExpert;
use loci_plugin::abi::Kind;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// Registers every built-in expert.
pub(super) fn register(r: &mut Registry) {
    msm(r);
    oracle(r);
    wag_sim(r);
    wag(r);
    plugin_ref(r);
}

/// The MSM expert.
fn msm(r: &mut Registry) {
    r.register::<MsmExpertOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: names::MSM,
            summary: "MSM expert: extractor → matcher → Hungarian patch scores → Gaussian likelihood (eq. 5)",
            needs_annotations: true,
            simulator: false,
        },
        |o, ctx| Ok(Built::Expert(Arc::new(msm_expert(&o, ctx)?))),
    );
}

/// The oracle expert (a simulator).
fn oracle(r: &mut Registry) {
    r.register::<OracleOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: names::ORACLE,
            summary: "simulated position fix around the truth (a bound, not a method)",
            needs_annotations: false,
            simulator: true,
        },
        |o, ctx| {
            Ok(Built::Expert(Arc::new(OracleExpert::new(
                ctx.patches,
                o.sigma_m,
            )?)))
        },
    );
}

/// The simulated image expert (a simulator).
fn wag_sim(r: &mut Registry) {
    r.register::<SimImageOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: names::WAG_SIM,
            summary: "simulated image expert: WAG-like similarities from the truth (peak, correlated confusion, noise), eq. 6 (a simulator, not a method)",
            needs_annotations: false,
            simulator: true,
        },
        |o, ctx| {
            Ok(Built::Expert(Arc::new(
                loci_expert_wag::simulated::SimImageExpert::new(ctx.patches, o)?,
            )))
        },
    );
}

/// The WAG image expert.
fn wag(r: &mut Registry) {
    r.register::<WagOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: names::WAG,
            summary: "WAG image expert: panorama vs overhead-patch embeddings, cosine similarity, eq. 6",
            needs_annotations: false,
            simulator: false,
        },
        |o, ctx| Ok(Built::Expert(Arc::new(wag_expert(&o, ctx)?))),
    );
}

/// The `plugin` component of this kind.
fn plugin_ref(r: &mut Registry) {
    register_plugin_ref::<ExpertKind>(r, "an expert plugin given by library path or name");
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
            matcher: ComponentConfig::new(loci_config::DEFAULT_MATCHER),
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
            .map_err(|m| crate::error::invalid!("at `{at}`: {m}"))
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
            .map_err(|m| crate::error::invalid!("at `{at}`: {m}"))?;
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
            &crate::models::onnx_runtime()?,
            std::thread::available_parallelism().map_or(1, |n| n.get()),
        )?)),
        None => None,
    };
    let missing = patches.missing().len();
    let storage = loci_expert_wag::Storage::parse(&o.storage)
        .map_err(|message| crate::error::RegistryError::Invalid { message })?;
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
