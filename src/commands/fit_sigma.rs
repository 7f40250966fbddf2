//! `loci fit-sigma`: σ of eq. 5 (`--expert msm`) or of eq. 6 (`--expert wag`, `wag-sim`) by
//! half-normal maximum likelihood on labelled observations, or the far-field expert's κ and
//! floor (`--expert bearing`) by maximum likelihood of its density at the true positions.

use crate::flags::{ExtractorArgs, GridArgs, MsmArgs, WagArgs};
use anyhow::{Result, bail};
use clap::Args;
use loci_core::{Annotation, AnnotationSet, LatLon, Observation, Panorama, PointM};
use loci_eval::RoadGraph;
use loci_expert_msm::sigma::{fit_sigma, residuals};
use loci_registry::builtins::names;
use loci_registry::setup::load_map;
use loci_registry::{BuildContext, Registry, Shared};
use rand::SeedableRng;
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Args)]
pub struct FitSigmaArgs {
    /// Map file.
    #[arg(long)]
    pub map: PathBuf,
    /// Whose σ: `msm` (σ_l of eq. 5), `wag` (σ_WAG of eq. 6 on real embeddings, with
    /// `--positions`), `wag-sim` (σ_WAG of the simulated image expert at random road
    /// positions) or `bearing` (the far-field expert's κ and floor, from far annotations:
    /// `--annotations FILE` with positions, or the simulator with `--sim-far`).
    #[arg(long, default_value = names::MSM)]
    pub expert: String,
    /// `--expert wag`: the true positions of the embedded panoramas, CSV
    /// `panorama_id,lat_deg,lon_deg`.
    #[arg(long)]
    pub positions: Option<PathBuf>,
    #[command(flatten)]
    pub wag: WagArgs,
    /// With the simulator: number of observations at random road positions.
    #[arg(long, default_value_t = 2000)]
    pub simulate: usize,
    /// Seed of the simulated positions.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub msm: MsmArgs,
    /// Labelled observations: with `--annotations FILE` the records' annotations at their
    /// `lat_deg`/`lon_deg` (the truth); otherwise the `--extractor` (one that reads true
    /// positions, i.e. the simulator) at random road positions.
    #[command(flatten)]
    pub extractor: ExtractorArgs,
    #[command(flatten)]
    pub grid: GridArgs,
}

impl FitSigmaArgs {
    /// The MSM expert's options from the flags, resolved.
    fn msm_options(
        &self,
        registry: &Registry,
    ) -> Result<loci_registry::builtins::MsmExpertOptions> {
        let c = loci_config::ComponentConfig::new(loci_registry::builtins::names::MSM)
            .with(
                "matcher",
                serde_json::to_value(self.msm.matcher_component(registry)?)?,
            )
            .with("threshold", self.msm.threshold)
            .with("sigma_l", self.msm.sigma_l)
            .with("aggregation", self.msm.aggregation.clone());
        let c = registry.resolve(loci_plugin::abi::Kind::Expert, &c, "--observations msm")?;
        Ok(loci_registry::typed(&c.options, "--observations msm")?)
    }
}

#[derive(Serialize)]
struct FitOutput {
    matcher: String,
    observations: usize,
    informative: usize,
    /// Residuals fitted: one per containing (positive or semi-positive) patch.
    samples: usize,
    true_patch_scored_zero: usize,
    sigma_l: f64,
    sigma_l_excluding_zero: f64,
}

#[derive(Serialize)]
struct WagFitOutput {
    expert: String,
    observations: usize,
    /// Residuals `max_j s_j − s_p` fitted: one per containing patch.
    samples: usize,
    sigma_wag: f64,
}

/// Reads `panorama_id,lat_deg,lon_deg` (header required), naming the line of any error.
fn read_positions(path: &std::path::Path) -> Result<Vec<(String, LatLon)>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some("panorama_id,lat_deg,lon_deg") {
        bail!(
            "{}: line 1 must be the header `panorama_id,lat_deg,lon_deg`",
            path.display()
        );
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let p = match f.as_slice() {
            [id, lat, lon] if !id.is_empty() => lat
                .parse()
                .ok()
                .zip(lon.parse().ok())
                .map(|(a, b)| (id.to_string(), LatLon::new(a, b)))
                .filter(|(_, p)| p.is_valid()),
            _ => None,
        };
        match p {
            Some(p) => out.push(p),
            None => bail!(
                "{}: line {}: expected `panorama_id,lat_deg,lon_deg` with a valid position, got {line:?}",
                path.display(),
                i + 2
            ),
        }
    }
    Ok(out)
}

/// `--simulate` random positions on the map's roads (seeded by `--seed`).
fn road_points(args: &FitSigmaArgs, map: &loci_core::LandmarkMap) -> Result<Vec<PointM>> {
    let graph = RoadGraph::from_map(map, &map.extent_m());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let points = graph.sample_points(args.simulate, &mut rng);
    if points.is_empty() {
        bail!(
            "{}: the map has no roads to place simulated observations on",
            args.map.display()
        );
    }
    Ok(points)
}

/// σ_WAG of eq. 6 (`--expert wag|wag-sim`).
fn run_wag(args: &FitSigmaArgs) -> Result<()> {
    let setup = Setup::of(args)?;
    let ctx = setup.ctx();
    let (map, patches) = (&setup.map, &setup.patches);
    // (panorama, true position) and a function giving its similarities.
    let mut sims = vec![0.0f32; patches.len()];
    let mut all = Vec::new();
    let observations;
    if args.expert == loci_registry::builtins::names::WAG {
        let Some(file) = &args.positions else {
            bail!("--expert wag needs --positions FILE (panorama_id,lat_deg,lon_deg)");
        };
        let o = crate::flag_config::wag_options(&args.wag);
        let expert = loci_registry::builtins::wag_expert(&o, &ctx)?;
        let positions = read_positions(file)?;
        observations = positions.len();
        for (id, at) in positions {
            let pano = Panorama {
                id,
                ..Default::default()
            };
            expert.similarities_of(&pano, &mut sims)?;
            let at = map.frame().to_local(at);
            all.extend(loci_expert_wag::residuals(&sims, &patches.containing(at)));
        }
    } else {
        let params = loci_expert_wag::simulated::SimImageParams {
            sigma: args
                .wag
                .sigma_wag
                .unwrap_or(loci_expert_wag::simulated::SimImageParams::default().sigma),
            seed: args.extractor.sim_seed,
            ..Default::default()
        };
        let expert = loci_expert_wag::simulated::SimImageExpert::new(patches, params)?;
        let points = road_points(args, map)?;
        observations = points.len();
        for (i, p) in points.iter().enumerate() {
            expert.similarities(&format!("calibration-{i}"), *p, &mut sims);
            all.extend(loci_expert_wag::residuals(&sims, &patches.containing(*p)));
        }
    }
    let Some(sigma) = loci_expert_wag::fit_sigma(&all) else {
        bail!("no residuals: no observation lies inside a patch with a similarity");
    };
    let out = WagFitOutput {
        expert: args.expert.clone(),
        observations,
        samples: all.len(),
        sigma_wag: sigma,
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{} observations, {} positive and semi-positive patches ({})",
            out.observations, out.samples, out.expert
        );
        println!(
            "sigma_wag = {:.4} (half-normal maximum likelihood of max_j s_j − s_p)",
            out.sigma_wag
        );
    }
    Ok(())
}

/// What every fit builds first: the map, its grids and the registry.
struct Setup {
    map: Arc<loci_core::LandmarkMap>,
    patches: loci_core::PatchGrid,
    grid: loci_core::CellGrid,
    registry: Registry,
    shared: Shared,
}

impl Setup {
    /// The context components are built in.
    fn ctx(&self) -> BuildContext<'_> {
        BuildContext::new(
            &self.registry,
            &self.map,
            None,
            &self.patches,
            &self.grid,
            &self.shared,
        )
    }

    fn of(args: &FitSigmaArgs) -> Result<Setup> {
        let map = Arc::new(load_map(&args.map)?);
        Ok(Setup {
            patches: args.grid.patches(&map)?,
            grid: args.grid.cells(&map)?,
            map,
            registry: Registry::new(&[])?,
            shared: Shared::default(),
        })
    }
}

pub fn run(args: FitSigmaArgs) -> Result<()> {
    match args.expert.as_str() {
        names::MSM => {}
        names::WAG | names::WAG_SIM => return run_wag(&args),
        names::BEARING => return run_bearing(&args),
        other => bail!("--expert `{other}` is not one of msm, wag, wag-sim, bearing"),
    }
    let setup = Setup::of(&args)?;
    let ctx = setup.ctx();
    let (map, patches, registry) = (&setup.map, &setup.patches, &setup.registry);
    let msm = args.msm_options(registry)?;
    let expert = loci_registry::builtins::msm_expert(&msm, &ctx)?;
    let labelled = match &args.extractor.annotations {
        Some(file) => placed_annotations(file, map)?,
        None => simulated_annotations(&args, map, registry, &ctx)?,
    };
    if labelled.is_empty() {
        bail!("no labelled observations (annotation records need lat_deg and lon_deg)");
    }
    let bar = loci_run::progress::bar(labelled.len() as u64, "scoring");
    // The reference's samples: every positive and semi-positive patch of each observation
    // (every patch whose footprint contains its position), one residual r = 1 − s_p / max
    // each; observations whose patch scores are constant (all zero: nothing to fit) are
    // dropped.
    let residuals: Vec<Vec<f64>> = labelled
        .par_iter()
        .map(|(id, at, anns)| {
            let pano = Panorama {
                id: id.clone(),
                ..Default::default()
            };
            let scores = expert.patch_scores(&Observation {
                panorama: &pano,
                annotations: anns,
                history: &[],
            });
            bar.inc(1);
            let scores = scores?;
            Ok(residuals(&scores, &patches.containing(*at), patches.len()))
        })
        .collect::<Result<_, loci_core::ComponentError>>()?;
    bar.finish_and_clear();
    let informative = residuals.iter().filter(|r| !r.is_empty()).count();
    let r: Vec<f64> = residuals.iter().flatten().copied().collect();
    let Some(fit) = fit_sigma(&r) else {
        bail!(
            "no informative observation: no patch scored above 0 for any of {}",
            labelled.len()
        );
    };
    let out = FitOutput {
        matcher: expert.matcher_name().to_owned(),
        observations: labelled.len(),
        informative,
        samples: fit.n_all,
        true_patch_scored_zero: fit.n_all - fit.n_nonzero,
        sigma_l: fit.sigma_all,
        sigma_l_excluding_zero: fit.sigma_excluding_zero,
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{} observations, {} informative, {} positive and semi-positive patches ({} scored 0), matcher {}",
            out.observations, out.informative, out.samples, out.true_patch_scored_zero, out.matcher
        );
        println!(
            "sigma_l = {:.4} (every positive and semi-positive patch)",
            out.sigma_l
        );
        println!(
            "sigma_l = {:.4} (excluding patches that scored 0, the paper's choice)",
            out.sigma_l_excluding_zero
        );
    }
    Ok(())
}

#[derive(Serialize)]
struct BearingFitOutput {
    matcher: String,
    observations: usize,
    far_annotations: usize,
    /// Far annotations with at least one matched candidate (the samples fitted).
    matched: usize,
    kappa: f64,
    /// κ as the σ of a Normal bearing error, degrees (1/√κ).
    sigma_deg: f64,
    floor: f64,
    mean_log_density: f64,
}

/// κ and the floor of the far-field expert (`--expert bearing`).
fn run_bearing(args: &FitSigmaArgs) -> Result<()> {
    let setup = Setup::of(args)?;
    let ctx = setup.ctx();
    let (map, registry) = (&setup.map, &setup.registry);
    let options = loci_registry::builtins::BearingExpertOptions {
        matcher: args.msm.matcher_component(registry)?,
        ..Default::default()
    };
    let expert = loci_registry::builtins::bearing_expert(&options, &ctx)?;
    let labelled = match &args.extractor.annotations {
        Some(file) => placed_annotations(file, map)?,
        None => simulated_annotations(args, map, registry, &ctx)?,
    };
    let (mut far, mut samples) = (0usize, Vec::new());
    for (_, at, anns) in &labelled {
        let far_anns = loci_expert_bearing::BearingExpert::far_annotations(anns);
        far += far_anns.len();
        let tags: Vec<loci_core::TagBundle> =
            far_anns.iter().map(|(_, a)| a.tags.clone()).collect();
        let matched = expert.matched(&tags)?;
        for ((_, a), w) in far_anns.iter().zip(&matched) {
            if let (Some(b), false) = (a.bearing_deg, w.is_empty()) {
                samples.push(expert.terms_at(b, w, *at));
            }
        }
    }
    let Some(fit) = loci_expert_bearing::fit::fit(&samples) else {
        bail!(
            "no far annotation with a matched far-visible landmark among {} observations ({far} far annotations; the simulator reports far landmarks with --sim-far)",
            labelled.len()
        );
    };
    let out = BearingFitOutput {
        matcher: options.matcher.type_name.clone(),
        observations: labelled.len(),
        far_annotations: far,
        matched: samples.len(),
        kappa: fit.kappa,
        sigma_deg: (1.0 / fit.kappa.sqrt()).to_degrees(),
        floor: fit.floor,
        mean_log_density: fit.mean_log_density,
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{} observations, {} far annotations, {} with a matched far-visible landmark (matcher {})",
            out.observations, out.far_annotations, out.matched, out.matcher
        );
        println!(
            "kappa = {:.1} (a bearing error of σ ≈ {:.1}°), floor = {:.3} (mean log density {:.3} nats)",
            out.kappa, out.sigma_deg, out.floor, out.mean_log_density
        );
    }
    Ok(())
}

/// A labelled observation: panorama id, position in the map frame, annotations.
type Labelled = (String, PointM, Vec<Annotation>);

/// The records of annotation file `file` that say where they were taken, placed on `map`.
fn placed_annotations(
    file: &std::path::Path,
    map: &loci_core::LandmarkMap,
) -> Result<Vec<Labelled>> {
    let set = AnnotationSet::read(file)?;
    let placed: Vec<(String, PointM, Vec<Annotation>)> = set
        .all
        .iter()
        .filter_map(|r| {
            let (lat, lon) = (r.lat_deg?, r.lon_deg?);
            let (anns, _) = r.pruned_annotations();
            Some((
                r.panorama_id.clone(),
                map.frame().to_local(LatLon::new(lat, lon)),
                anns,
            ))
        })
        .collect();
    let unplaced = set.all.len() - placed.len();
    if placed.is_empty() && unplaced > 0 {
        anyhow::bail!(
            "{}: none of its {unplaced} records has lat_deg/lon_deg; fit-sigma needs where each panorama was taken",
            file.display()
        );
    }
    if unplaced > 0 {
        eprintln!(
            "warning: {}: {unplaced} of {} records have no lat_deg/lon_deg and are left out",
            file.display(),
            set.all.len()
        );
    }
    Ok(placed)
}

/// Simulated annotations at points along the map's roads, from the extractor of the flags.
fn simulated_annotations(
    args: &FitSigmaArgs,
    map: &loci_core::LandmarkMap,
    registry: &Registry,
    ctx: &BuildContext<'_>,
) -> Result<Vec<Labelled>> {
    let points = road_points(args, map)?;
    let flags = crate::flags::ComponentFlags {
        msm: args.msm.clone(),
        extractor: args.extractor.clone(),
        filter: crate::flags::defaults()?,
        oracle_sigma_m: loci_expert_oracle::DEFAULT_SIGMA_M,
        wag: crate::flags::defaults()?,
    };
    let mut x = crate::flag_config::options_from_flags(
        registry,
        loci_plugin::abi::Kind::Extractor,
        &args.extractor.extractor,
        &flags,
        &serde_json::Map::new(),
    )?;
    x = registry.resolve(loci_plugin::abi::Kind::Extractor, &x, "--extractor")?;
    let extractor = registry.build_extractor(&x, ctx)?;
    points
        .par_iter()
        .enumerate()
        .map(|(i, &p)| {
            let pano = Panorama {
                id: format!("calibration-{i}"),
                true_position_m: Some(p),
                ..Default::default()
            };
            Ok((pano.id.clone(), p, extractor.extract(&pano)?))
        })
        .collect::<Result<_, loci_core::ComponentError>>()
        .map_err(anyhow::Error::from)
}
