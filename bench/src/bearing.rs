//! `loci bench bearing`: the far-field expert's cost per far annotation on a map — matching
//! it against the map's bundles (the learned matcher by default), then the von Mises mixture
//! over its candidates at every patch. The far annotations are the VLM simulator's far reports
//! (`far = true`) along random walks on the map (bench input only).

use super::median;
use crate::{Result, bail};
use clap::Args;
use loci_config::ComponentConfig;
use loci_core::{Annotation, Evidence, Observation, Panorama};
use loci_eval::paths::{DEFAULT_STEP_M, DEFAULT_TURN_TEMPERATURE, WalkOptions, random_walks};
use loci_registry::builtins::names;
use loci_registry::setup::{cells_of, load_map, patches_of};
use loci_registry::{BuildContext, Registry, Shared};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// `loci bench bearing`: the map and how many far annotations to time.
#[derive(Args)]
pub struct BearingBenchArgs {
    /// The map (`.lmap`, from `loci map build`; Liechtenstein's 312 km² is 937k cells at the
    /// default 18.25 m).
    #[arg(long)]
    pub map: PathBuf,
    /// Timed far annotations (after 3 untimed ones), each scored on its own.
    #[arg(long, default_value_t = 50, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=10_000))]
    pub annotations: usize,
    /// The matcher that finds the candidates (a registered name).
    #[arg(long, default_value = loci_config::DEFAULT_MATCHER)]
    pub matcher: String,
    /// Seed of the walks and the simulated reports.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct BearingBench {
    map: String,
    cells: usize,
    patches: usize,
    far_visible_landmarks: usize,
    far_visible_by_class: std::collections::BTreeMap<&'static str, usize>,
    threads: usize,
    annotations: usize,
    informative: usize,
    ms_per_annotation: f64,
    p95_ms: f64,
    setup_s: f64,
}

/// Untimed annotations first.
const WARMUP: usize = 3;
/// The most poses walked to find the far annotations.
const MAX_POSES: usize = 100_000;

pub fn run(a: &BearingBenchArgs) -> Result<()> {
    let registry = Registry::new(&[])?;
    let grid_config = loci_config::GridConfig::default();
    let t0 = Instant::now();
    let map = Arc::new(load_map(&a.map)?);
    let grid = cells_of(&grid_config, &map)?;
    let patches = patches_of(&grid_config, &map)?;
    let shared = Shared::default();
    let ctx = BuildContext::new(&registry, &map, Some(&a.map), &patches, &grid, &shared);
    let matcher = registry.resolve(
        loci_plugin::abi::Kind::Matcher,
        &ComponentConfig::new(&a.matcher),
        "--matcher",
    )?;
    let mut spec = ComponentConfig::new(names::BEARING);
    spec.options
        .insert("matcher".into(), serde_json::to_value(&matcher)?);
    let expert = registry.build_expert(&spec, &ctx)?;
    let by_class = loci_core::farfield::class_counts(&map);
    let far_visible: usize = by_class.values().sum();
    let sim = registry.build_extractor(
        &ComponentConfig::new(loci_config::DEFAULT_EXTRACTOR)
            .with("seed", a.seed)
            .with("far", true),
        &ctx,
    )?;
    let setup_s = t0.elapsed().as_secs_f64();
    let wanted = a.annotations + WARMUP;
    let graph = loci_eval::RoadGraph::from_map(&map, &grid.bounds());
    let mut far = simulated_far(a.seed, &graph, &map, sim.as_ref(), wanted)?;
    if far.len() < wanted {
        bail!(
            "{}: the simulator reported {} far annotations, fewer than the {wanted} asked ({far_visible} far-visible landmarks)",
            a.map.display(),
            far.len()
        );
    }
    far.truncate(wanted);
    let pano = Panorama::default();
    let mut ll = vec![0.0f32; expert.patches()];
    let (mut times, mut informative) = (Vec::new(), 0);
    for (i, ann) in far.iter().enumerate() {
        let t = Instant::now();
        let ev = expert.log_likelihood(
            &Observation {
                panorama: &pano,
                annotations: std::slice::from_ref(ann),
                history: &[],
            },
            &mut ll,
        )?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if i >= WARMUP {
            times.push(ms);
            informative += usize::from(ev == Evidence::Informative);
        }
    }
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let p95 = sorted
        .get(((sorted.len() as f64 * 0.95).ceil() as usize).saturating_sub(1))
        .copied()
        .unwrap_or(f64::NAN);
    let r = BearingBench {
        map: a.map.display().to_string(),
        cells: grid.len(),
        patches: patches.len(),
        far_visible_landmarks: far_visible,
        far_visible_by_class: by_class,
        threads: rayon::current_num_threads(),
        annotations: times.len(),
        informative,
        ms_per_annotation: median(&mut times),
        p95_ms: p95,
        setup_s,
    };
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "bearing: {} ({} cells, {} patches, {} far-visible landmarks, {} threads; setup {:.1} s): {:.2} ms per far annotation median, {:.2} ms p95 ({} annotations, {} informative)",
            r.map,
            r.cells,
            r.patches,
            r.far_visible_landmarks,
            r.threads,
            r.setup_s,
            r.ms_per_annotation,
            r.p95_ms,
            r.annotations,
            r.informative
        );
    }
    Ok(())
}

/// At least `wanted` far reports of the simulator `sim` along seeded random walks (every
/// tenth pose), or all it made in [`MAX_POSES`] poses.
fn simulated_far(
    seed: u64,
    graph: &loci_eval::RoadGraph,
    map: &loci_core::LandmarkMap,
    sim: &dyn loci_core::Extractor,
    wanted: usize,
) -> Result<Vec<Annotation>> {
    let mut far: Vec<Annotation> = Vec::new();
    let mut poses = 0usize;
    for round in 0..100u64 {
        let set = random_walks(
            graph,
            map.frame(),
            &WalkOptions {
                count: 10,
                length_m: 3000.0,
                step_m: DEFAULT_STEP_M,
                turn_temperature: DEFAULT_TURN_TEMPERATURE,
                sigma_n_m_per_sqrt_m: loci_filter_histogram::DEFAULT_SIGMA_N_M_PER_SQRT_M,
                seed: seed.wrapping_add(round),
            },
        )?;
        for path in &set.paths {
            for k in (0..path.positions_m.len()).step_by(10) {
                poses += 1;
                let annotations = sim.extract(&Panorama {
                    id: path.panorama_id(k),
                    image_path: None,
                    true_position_m: Some(path.position(k)),
                })?;
                far.extend(annotations.into_iter().filter(|a| !a.is_near()));
            }
        }
        if far.len() >= wanted || poses >= MAX_POSES || set.paths.is_empty() {
            break;
        }
    }
    Ok(far)
}
