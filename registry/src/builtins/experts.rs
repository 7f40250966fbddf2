//! The built-in experts: MSM, the far-field expert, the oracle, the simulated image expert
//! and WAG — their options, flags and constructors.

use super::names;
use super::plugin_ref::{ExpertKind, register_plugin_ref};
use crate::error::{Context, Result, bail};
use crate::{BuildContext, Built, ComponentOptions, Registry, Spec};
use loci_expert_bearing::BearingExpert;
use loci_expert_msm::{MsmExpert, MsmIndex};
use loci_expert_oracle::OracleExpert;
use loci_plugin::abi::Kind;
use std::sync::Arc;

/// Registers every built-in expert.
pub(super) fn register(r: &mut Registry) {
    msm(r);
    bearing(r);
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

/// The far-field expert.
fn bearing(r: &mut Registry) {
    r.register::<BearingExpertOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: names::BEARING,
            summary: "far-field expert: far annotations seen at a bearing → von Mises mixture over matched far-visible landmarks within each class's range (docs/far-field.md)",
            needs_annotations: true,
            simulator: false,
        },
        |o, ctx| Ok(Built::Expert(Arc::new(bearing_expert(&o, ctx)?))),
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

/// The MSM expert's options (defined in `loci-expert-msm`).
pub use loci_expert_msm::MsmExpertOptions;

impl ComponentOptions for MsmExpertOptions {
    fn resolve(&mut self, registry: &Registry, at: &str) -> Result<()> {
        self.matcher = registry.resolve(Kind::Matcher, &self.matcher, &format!("{at}.matcher"))?;
        Ok(())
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

/// The far-field expert's options (defined in `loci-expert-bearing`).
pub use loci_expert_bearing::BearingExpertOptions;

impl ComponentOptions for BearingExpertOptions {
    fn resolve(&mut self, registry: &Registry, at: &str) -> Result<()> {
        self.bearing_options()
            .validate()
            .map_err(|m| crate::error::invalid!("at `{at}`: {m}"))?;
        self.matcher = registry.resolve(Kind::Matcher, &self.matcher, &format!("{at}.matcher"))?;
        Ok(())
    }
}

/// The far-field expert for `o`, its matcher built through the registry and scoring the
/// run's shared map bundles.
pub fn bearing_expert(o: &BearingExpertOptions, ctx: &BuildContext<'_>) -> Result<BearingExpert> {
    let matcher = ctx.registry.build_matcher(&o.matcher, ctx)?;
    let e = BearingExpert::new(
        ctx.map,
        ctx.patches,
        ctx.bundles.clone(),
        matcher,
        o.bearing_options(),
    )
    .context("configuring the far-field expert")?;
    eprintln!(
        "bearing: {} far-visible landmarks (κ = {}, floor {})",
        e.candidates().len(),
        o.kappa,
        o.floor
    );
    Ok(e)
}

/// The oracle's options (defined in `loci-expert-oracle`).
pub use loci_expert_oracle::OracleOptions;

impl ComponentOptions for OracleOptions {}

/// Options of the simulated image expert: its parameters themselves (defaults:
/// `loci_expert_wag::simulated`'s calibration, docs/image-expert.md).
pub type SimImageOptions = loci_expert_wag::simulated::SimImageParams;

impl ComponentOptions for SimImageOptions {
    fn resolve(&mut self, _registry: &Registry, at: &str) -> Result<()> {
        self.validate()
            .map_err(|m| crate::error::invalid!("at `{at}`: {m}"))
    }
}

/// The WAG expert's options (defined in `loci-expert-wag`).
pub use loci_expert_wag::WagOptions;

impl ComponentOptions for WagOptions {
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
    let storage = loci_expert_wag::Storage::parse(&o.storage)?;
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
