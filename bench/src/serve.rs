//! `loci bench serve`: the latency of a live session (`loci serve`) per message kind —
//! `annotations` (parse, the MSM expert with the learned matcher over every bundle, fusion,
//! cells, the filter update, the lost statistic and the estimate), `odometry` (the motion
//! update) and `estimate` — on a map, along random walks, each message handled as
//! `loci serve` handles its line. The annotations are the VLM simulator's at the walks' true
//! poses (bench input only; the session never sees a position).

use crate::{Result, bail};
use clap::Args;
use loci_config::{ComponentConfig, ExperimentConfig, ExpertConfig};
use loci_core::Panorama;
use loci_core::annotations::StoredAnnotation;
use loci_eval::paths::{DEFAULT_STEP_M, DEFAULT_TURN_TEMPERATURE, WalkOptions, random_walks};
use loci_registry::setup::{cells_of, load_map, patches_of};
use loci_registry::{BuildContext, Registry, Shared};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// `loci bench serve`: the map and how many panoramas to time.
#[derive(Args)]
pub struct ServeBenchArgs {
    /// The map (`.lmap`, from `loci map build`; Liechtenstein's 312 km² is 937k cells at
    /// the default 18.25 m).
    #[arg(long)]
    pub map: PathBuf,
    /// Timed `annotations` messages (each followed by an `odometry`; an `estimate` request
    /// after every tenth), after 3 untimed ones.
    #[arg(long, default_value_t = 100, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100_000))]
    pub panoramas: usize,
    /// Seed of the walks and the simulated annotations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Latency {
    count: usize,
    p50_ms: f64,
    p95_ms: f64,
    max_ms: f64,
}

#[derive(Serialize)]
struct ServeBench {
    map: String,
    cells: usize,
    patches: usize,
    bundles: usize,
    threads: usize,
    setup_s: f64,
    messages: BTreeMap<String, Latency>,
}

/// Warm-up observations, untimed.
const WARMUP: usize = 3;

fn latency(mut v: Vec<f64>) -> Latency {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        v.get(((v.len() as f64 * q).ceil() as usize).saturating_sub(1))
            .copied()
            .unwrap_or(f64::NAN)
    };
    Latency {
        count: v.len(),
        p50_ms: at(0.5),
        p95_ms: at(0.95),
        max_ms: v.last().copied().unwrap_or(f64::NAN),
    }
}

/// The protocol lines of the walks: each pose's annotations, then its odometry.
fn messages(
    a: &ServeBenchArgs,
    registry: &Registry,
    config: &ExperimentConfig,
) -> Result<Vec<String>> {
    let map = Arc::new(load_map(&config.map)?);
    let grid = cells_of(&config.grid, &map)?;
    let patches = patches_of(&config.grid, &map)?;
    let graph = loci_eval::RoadGraph::from_map(&map, &grid.bounds());
    let steps = a.panoramas + WARMUP;
    let set = random_walks(
        &graph,
        map.frame(),
        &WalkOptions {
            count: 1,
            // `steps` poses: a walk of n steps has n + 1.
            length_m: DEFAULT_STEP_M * (steps - 1) as f64,
            step_m: DEFAULT_STEP_M,
            turn_temperature: DEFAULT_TURN_TEMPERATURE,
            sigma_n_m_per_sqrt_m: loci_filter_histogram::DEFAULT_SIGMA_N_M_PER_SQRT_M,
            seed: a.seed,
        },
    )?;
    let shared = Shared::default();
    let ctx = BuildContext::new(registry, &map, Some(&config.map), &patches, &grid, &shared);
    let sim = registry.build_extractor(
        &ComponentConfig::new(loci_config::DEFAULT_EXTRACTOR).with("seed", a.seed),
        &ctx,
    )?;
    let mut out = Vec::new();
    for path in &set.paths {
        let n = path.positions_m.len();
        for k in 0..n {
            let id = path.panorama_id(k);
            let annotations = sim.extract(&Panorama {
                id: id.clone(),
                image_path: None,
                true_position_m: Some(path.position(k)),
            })?;
            let stored: Vec<StoredAnnotation> =
                annotations.iter().map(StoredAnnotation::from).collect();
            out.push(
                serde_json::json!({"type": "annotations", "id": id, "annotations": stored})
                    .to_string(),
            );
            if k + 1 < n {
                let o = path.odometry(k);
                out.push(
                    serde_json::json!({"type": "odometry", "dx_m": o.x, "dy_m": o.y}).to_string(),
                );
            }
            if k % 10 == 9 {
                out.push(r#"{"type":"estimate"}"#.to_owned());
            }
        }
    }
    Ok(out)
}

pub fn run(a: &ServeBenchArgs) -> Result<()> {
    let registry = Registry::new(&[])?;
    let mut config = ExperimentConfig::new(a.map.clone(), PathBuf::new(), PathBuf::new());
    config.experts.push(ExpertConfig::new(ComponentConfig::new(
        loci_registry::builtins::names::MSM,
    )));
    registry.resolve_config(&mut config)?;
    let t0 = Instant::now();
    let template = Arc::new(
        loci_serve::Template::build(&config, &registry, loci_serve::Limits::default())
            .map_err(|e| crate::invalid(e.to_string()))?,
    );
    let setup_s = t0.elapsed().as_secs_f64();
    let lines = messages(a, &registry, &config)?;
    let mut session =
        loci_serve::Session::new(template.clone()).map_err(|e| crate::invalid(e.to_string()))?;
    let mut times: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut observed = 0usize;
    for line in &lines {
        let kind = serde_json::from_str::<serde_json::Value>(line)?["type"]
            .as_str()
            .unwrap_or("?")
            .to_owned();
        let t = Instant::now();
        let replies = session.handle_line(line);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if let Some(e) = replies.iter().find(|r| r["type"] == "error") {
            bail!("{kind}: {}", e["message"]);
        }
        if kind == "annotations" {
            observed += 1;
        }
        if observed > WARMUP {
            times.entry(kind).or_default().push(ms);
        }
    }
    let r = ServeBench {
        map: a.map.display().to_string(),
        cells: template.grid.len(),
        patches: template.patch_centres_m.len(),
        bundles: template.map.bundles().len(),
        threads: rayon::current_num_threads(),
        setup_s,
        messages: times.into_iter().map(|(k, v)| (k, latency(v))).collect(),
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        let parts: Vec<String> = r
            .messages
            .iter()
            .map(|(k, l)| {
                format!(
                    "{k} p50 {:.1} ms, p95 {:.1} ms (n={})",
                    l.p50_ms, l.p95_ms, l.count
                )
            })
            .collect();
        println!(
            "serve: {} ({} cells, {} patches, {} bundles, {} threads; setup {:.1} s): {}",
            r.map,
            r.cells,
            r.patches,
            r.bundles,
            r.threads,
            r.setup_s,
            parts.join("; ")
        );
    }
    Ok(())
}
