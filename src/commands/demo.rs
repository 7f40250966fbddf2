//! `loci demo`: the paper's study on any city — map build → paths → simulated observations
//! (the VLM simulator for landmarks, the simulated image expert for overhead imagery) → the
//! methods of Table IV (`wag`, `wag+coarse`, `loci`), LOCI with far-field landmarks
//! (`loci+far`, beyond the paper), LOCI with the particle filter (`loci-particles`) and the
//! landmark ablations
//! (`loci-landmarks-only`, `loci-baseline`, `coarse`, `odometry`) → the paper-style table,
//! `summary.json`, per-path CSVs and a comparison plot.

use crate::commands::map::BuildArgs;
use crate::commands::paths::PathsArgs;
use crate::flags::RerunArgs;
use anyhow::{Result, bail};
use clap::Args;
use loci_config::{ComponentConfig, ExperimentConfig, ExpertConfig};
use loci_core::LandmarkMap;
use loci_eval::PathSet;
use loci_eval::metrics::write_json;
use loci_eval::paths::{DEFAULT_STEP_M, DEFAULT_TURN_TEMPERATURE, MIN_STEP_M};
use loci_eval::plot::{convergence_figure, mass_panels};
use loci_extractor_sim::SimOptions;
use loci_filter_histogram::DEFAULT_SIGMA_N_M_PER_SQRT_M;
use loci_registry::builtins::names;
use loci_registry::setup::{cells_of, patches_of};
use loci_registry::{Registry, Shared};
use loci_run::{RunOutput, fmt_ci};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Args)]
pub struct DemoArgs {
    /// OpenStreetMap PBF file of the city or county [default: the bundled Liechtenstein
    /// extract, 312 km²; `data/helsinki.osm.pbf` is the small alternative, 1.7 km²].
    #[arg(long, default_value = "data/liechtenstein.osm.pbf")]
    pub map: PathBuf,
    /// Output directory.
    #[arg(
        short = 'o',
        long = "output",
        visible_alias = "out",
        default_value = "out/demo"
    )]
    pub out: PathBuf,
    /// Number of paths [default: 30 (on Liechtenstein about 5 minutes for the 9 methods run
    /// together on a quiet 2-core machine, release build — README "Quick start" has the
    /// measured figure; the cost grows with N); 1000 with `--protocol paper`].
    #[arg(long)]
    pub paths: Option<usize>,
    /// The path protocol: `demo` (30 paths) or `paper`, the paper's (§Path Experiment Setup):
    /// 1000 paths of `--length-m` (3 km) — from a `--trajectory`, 500 forward and 500 backward
    /// windows. `--paths` still sets the count.
    #[arg(long, value_enum, default_value_t = Protocol::Demo)]
    pub protocol: Protocol,
    /// Cut the paths from this recorded trajectory (CSV with a `lat,lon[,time]` header) as
    /// overlapping windows spread along it, half forward and half reversed, instead of random
    /// walks. The observations stay simulated, at the recorded positions, as on walks (each
    /// method's summary says so).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Length of each path, metres.
    #[arg(long, default_value_t = 3000.0)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub length_m: f64,
    /// Seed of the walks, the odometry noise and the simulated observations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Mean simulated annotations per panorama (paper dataset table: 0.4–3.7; Chicago 2.5).
    #[arg(long, default_value_t = SimOptions::default().mean_annotations_per_panorama)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub annotations_per_panorama: f64,
    #[command(flatten)]
    pub rerun: RerunArgs,
    /// Leave out the methods with the (simulated) image expert: the landmark study only.
    #[arg(long)]
    pub no_image_expert: bool,
    /// How the simulated VLM describes landmarks: verbose (default; the shipped matcher never
    /// saw it in training), terse (the shipped matcher's training style) or verbatim.
    #[arg(long, default_value = loci_extractor_sim::describe::VERBOSE.name)]
    pub sim_style: String,
    /// Run only these methods (comma-separated names: wag, wag+coarse, loci, loci+far,
    /// loci-particles, loci-landmarks-only, loci-baseline, coarse, odometry) [default: all]. Each method's
    /// results are those it gets in the full demo, bit for bit.
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<String>,
}

/// The demo's path protocols (`--protocol`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Protocol {
    /// [`DEMO_PATHS`] paths (random walks or trajectory windows).
    Demo,
    /// The paper's 1000 paths (§Path Experiment Setup).
    Paper,
}

/// Paths of the default demo: the most that keep it within about five minutes on two cores
/// (issue 30; README "Quick start" has the measured wall time).
pub const DEMO_PATHS: usize = 30;
/// Paths of the paper's protocol (§Path Experiment Setup: "500 forward and 500 backwards").
pub const PAPER_PATHS: usize = 1000;

impl DemoArgs {
    /// The number of paths: `--paths`, or the protocol's.
    pub fn path_count(&self) -> usize {
        self.paths.unwrap_or(match self.protocol {
            Protocol::Demo => DEMO_PATHS,
            Protocol::Paper => PAPER_PATHS,
        })
    }
}

#[derive(Serialize)]
struct DemoConfig {
    pbf: PathBuf,
    paths: usize,
    /// `demo` or `paper`.
    protocol: Protocol,
    /// The recorded trajectory the paths were cut from (none: random walks).
    trajectory: Option<PathBuf>,
    length_m: f64,
    step_m: f64,
    seed: u64,
    sigma_n_m_per_sqrt_m: f64,
    annotations_per_panorama: f64,
    /// The VLM simulator's description style.
    sim_style: String,
    /// The resolved configuration of every method (each also in its own summary.json).
    experiments: BTreeMap<&'static str, ExperimentConfig>,
}

/// `OUT/summary.json`. `methods.<name>` is that method's run summary — the very object of
/// `OUT/<name>/summary.json` (resolved configuration, metrics, labelled mass-within curves,
/// provenance), one schema with `loci run` and Lua runs — plus the demo's `description` of
/// the method and its wall time `seconds`.
#[derive(Serialize)]
struct DemoSummary {
    methods: BTreeMap<&'static str, serde_json::Value>,
    distance_m: Vec<f64>,
    map: serde_json::Value,
    config: DemoConfig,
}

/// One method of the demo.
struct Method {
    name: &'static str,
    description: &'static str,
    /// The simulated image expert takes part.
    image: bool,
    /// The MSM expert's matcher, when the MSM expert takes part.
    matcher: Option<&'static str>,
    /// Particles of the particle filter, when the method runs it instead of the histogram
    /// filter.
    particles: Option<usize>,
    /// The far-field expert takes part (and the simulated VLM reports far landmarks).
    far: bool,
}

/// The methods: Table IV's (image expert alone, × coarse-class MSM, × LOCI's MSM), then the
/// landmark-only ablations and odometry.
const METHODS: [Method; 9] = [
    Method {
        name: "wag",
        description: "image expert alone (simulated WAG, eq. 6)",
        image: true,
        matcher: None,
        particles: None,
        far: false,
    },
    Method {
        name: "wag+coarse",
        description: "image expert × MSM expert on coarse classes (the WAG+OSM baseline's role)",
        image: true,
        matcher: Some(names::COARSE),
        particles: None,
        far: false,
    },
    Method {
        name: "loci",
        description: "image expert × MSM expert with the learned correspondence classifier (LOCI)",
        image: true,
        matcher: Some(names::LEARNED),
        particles: None,
        far: false,
    },
    Method {
        name: "loci+far",
        description: "LOCI × the far-field expert: far landmarks seen at a bearing (simulated far reports; docs/far-field.md) — beyond the paper",
        image: true,
        matcher: Some(names::LEARNED),
        particles: None,
        far: true,
    },
    Method {
        name: "loci-particles",
        description: "LOCI with Monte Carlo localization (10^5 particles, 1 % uniform re-draws and roughening 0.2 at each resampling: the recovering configuration of docs/particle-filter.md) instead of the histogram filter",
        image: true,
        matcher: Some(names::LEARNED),
        particles: Some(100_000),
        far: false,
    },
    Method {
        name: "loci-landmarks-only",
        description: "MSM expert with the learned correspondence classifier alone",
        image: false,
        matcher: Some(names::LEARNED),
        particles: None,
        far: false,
    },
    Method {
        name: "loci-baseline",
        description: "MSM expert with instance-level semantics (tag-similarity matcher) alone",
        image: false,
        matcher: Some(names::TAG_SIMILARITY),
        particles: None,
        far: false,
    },
    Method {
        name: "coarse",
        description: "MSM expert restricted to coarse classes (category keys only) alone",
        image: false,
        matcher: Some(names::COARSE),
        particles: None,
        far: false,
    },
    Method {
        name: "odometry",
        description: "no observations",
        image: false,
        matcher: None,
        particles: None,
        far: false,
    },
];

/// Share of particles the demo's `loci-particles` re-draws uniformly at each resampling.
const DEMO_UNIFORM_FRACTION: f64 = 0.01;
/// Roughening K of the demo's `loci-particles` (Gordon et al. 1993).
const DEMO_ROUGHENING_K: f64 = 0.2;

/// The methods the demo's paired differences are taken against: the first that ran (LOCI,
/// or LOCI's landmark expert alone with `--no-image-expert`).
const REFERENCE_METHODS: [&str; 2] = ["loci", "loci-landmarks-only"];

/// The demo's configuration of one method: the defaults of every component, the simulated
/// VLM with the demo's seed and annotation rate, and the method's matcher.
fn method_config(
    args: &DemoArgs,
    method: &Method,
    map_path: &std::path::Path,
    paths_path: &std::path::Path,
    registry: &Registry,
) -> Result<ExperimentConfig> {
    let mut c = ExperimentConfig::new(
        map_path.to_owned(),
        paths_path.to_owned(),
        args.out.join(method.name),
    );
    c.name = Some(method.name.to_owned());
    if let Some(n) = method.particles {
        // The configuration that recovers from a wrong mode (docs/particle-filter.md): the
        // filter's defaults (no re-draws) can lock onto one for good.
        c.filter = ComponentConfig::new(names::PARTICLE)
            .with("particles", n)
            .with("seed", args.seed)
            .with("uniform_fraction", DEMO_UNIFORM_FRACTION)
            .with("roughening_k", DEMO_ROUGHENING_K);
    }
    if method.image {
        c.experts.push(ExpertConfig::new(
            ComponentConfig::new(names::WAG_SIM).with("seed", args.seed),
        ));
    }
    if let Some(m) = method.matcher {
        let mut x = ComponentConfig::new(loci_config::DEFAULT_EXTRACTOR)
            .with("seed", args.seed)
            .with("mean_annotations", args.annotations_per_panorama)
            .with("style", args.sim_style.as_str());
        if method.far {
            // Its near annotations are the other methods' (far reports draw their own stream).
            x = x.with("far", true);
        }
        c.extractor = Some(x);
        c.experts.push(ExpertConfig::new(
            ComponentConfig::new(names::MSM).with("matcher", serde_json::json!({ "type": m })),
        ));
        if method.far {
            c.experts.push(ExpertConfig::new(
                ComponentConfig::new(names::BEARING)
                    .with("matcher", serde_json::json!({ "type": m })),
            ));
        }
    }
    c.logging = args.rerun.to_config();
    // On a recorded trajectory the simulators observe the recorded track, which is the point
    // of the demo (every method is a simulation, and says so); `loci run` refuses this
    // without the flag.
    c.allow_simulated_on_recorded = args.trajectory.is_some();
    registry.resolve_config(&mut c)?;
    Ok(c)
}

pub fn run(mut args: DemoArgs) -> Result<()> {
    let demo_started = std::time::Instant::now();
    // The bundled default is found from the binary's install root, wherever the shell is.
    let given = args.map.clone();
    args.map = loci_core::install::data_file(&given);
    let mut inputs = vec![("--map", args.map.as_path())];
    if let Some(t) = &args.trajectory {
        inputs.push(("--trajectory", t.as_path()));
    }
    loci_core::io::refuse_output_over_inputs(&args.out, &inputs)?;
    if !args.map.is_file() {
        bail!(
            "{}: no such map file (looked for {}; the bundled extracts are found through {} or the data/ folder of the binary's install root)",
            given.display(),
            loci_core::install::data_file_places(&given),
            loci_core::install::DATA_DIR_VAR
        );
    }
    let methods = chosen_methods(&args)?;
    let (map, map_path, set, paths_path) = demo_inputs(&args)?;
    let registry = Registry::new(&[])?;
    let configs = methods
        .iter()
        .map(|m| {
            Ok((
                m.name,
                method_config(&args, m, &map_path, &paths_path, &registry)?,
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let grid = &configs[0].1.grid;
    let rec = loci_rerun::Recording::open(&args.rerun.to_config())?;
    if let Some(r) = &rec {
        r.log_map(&map)?;
    }
    let started = std::time::Instant::now();
    let outputs = run_methods(&methods, &configs, &registry, &map, &set, rec.as_ref())?;
    let wall_s = started.elapsed().as_secs_f64();
    let patches = patches_of(grid, &map)?;
    let cells = cells_of(grid, &map)?;
    write_summary(
        &args,
        &map,
        &set,
        &configs,
        &outputs,
        patches.len(),
        cells.len(),
    )?;
    if let Some(r) = rec {
        r.finish();
    }
    print_results(&args, &methods, &outputs, &set, &map, cells.len(), wall_s)?;
    // The methods side by side as `loci compare` tables them (CSV, Markdown, LaTeX).
    let table = crate::commands::compare::write_tables(
        &outputs
            .iter()
            .map(|(name, _, _)| args.out.join(name))
            .collect::<Vec<_>>(),
        &args.out.join("compare"),
    )?;
    eprintln!("tables: {table}");
    let total_s = demo_started.elapsed().as_secs_f64();
    write_timing(&args, &outputs, &set, total_s, wall_s)?;
    println!(
        "wall time {total_s:.0} s ({wall_s:.0} s for the methods; {})",
        args.out.join("timing.json").display()
    );
    Ok(())
}

/// The methods to run: `--methods` (checked against the demo's names, in the demo's order),
/// less the image methods with `--no-image-expert`.
fn chosen_methods(args: &DemoArgs) -> Result<Vec<&'static Method>> {
    let known: Vec<&str> = METHODS.iter().map(|m| m.name).collect();
    for name in &args.methods {
        if !known.contains(&name.as_str()) {
            bail!(
                "--methods: unknown method `{name}`; the demo's methods are {}",
                known.join(", ")
            );
        }
    }
    let methods: Vec<&Method> = METHODS
        .iter()
        .filter(|m| args.methods.is_empty() || args.methods.iter().any(|n| n == m.name))
        .filter(|m| !(args.no_image_expert && m.image))
        .collect();
    if methods.is_empty() {
        bail!("--methods with --no-image-expert leaves no method to run");
    }
    Ok(methods)
}

/// The demo's map (built from the PBF into the output folder) and its paths: random walks, or
/// windows of `--trajectory`.
fn demo_inputs(args: &DemoArgs) -> Result<(Arc<LandmarkMap>, PathBuf, PathSet, PathBuf)> {
    std::fs::create_dir_all(&args.out)?;
    let map_path = args.out.join("map.lmap");
    let map = Arc::new(crate::commands::map::build(&BuildArgs {
        pbf: args.map.clone(),
        output: map_path.clone(),
        bbox: None,
        margin_fraction: 0.1,
    })?);
    let paths_path = args.out.join("paths.json");
    let set = crate::commands::paths::make(&PathsArgs {
        map: map_path.clone(),
        output: paths_path.clone(),
        trajectory: args.trajectory.clone(),
        count: Some(args.path_count()),
        length_m: args.length_m,
        step_m: DEFAULT_STEP_M,
        min_spacing_m: MIN_STEP_M,
        turn_temperature: DEFAULT_TURN_TEMPERATURE,
        sigma_n_m_per_sqrt_m: DEFAULT_SIGMA_N_M_PER_SQRT_M,
        seed: args.seed,
    })?;
    Ok((map, map_path, set, paths_path))
}

/// A method's name, description and what its run produced.
type MethodOutput = (&'static str, &'static str, RunOutput);

/// Runs every method on the same map and paths together: in lockstep along each path, so
/// that what they share — the simulated VLM's annotations, the simulated image expert's field,
/// the MSM expert of one matcher — is computed once per pose (`loci_run::execute_together`);
/// each method's outputs are those it writes run alone.
fn run_methods(
    methods: &[&Method],
    configs: &[(&'static str, ExperimentConfig)],
    registry: &Registry,
    map: &Arc<LandmarkMap>,
    set: &PathSet,
    rec: Option<&loci_rerun::Recording>,
) -> Result<Vec<MethodOutput>> {
    let shared = Shared::default();
    let items = methods
        .iter()
        .zip(configs)
        .map(|(m, (_, config))| loci_run::RunItem {
            config,
            origin: loci_run::RunOrigin {
                script: None,
                provenance: crate::provenance::of(config, None),
            },
            rerun: rec.map(|r| (r, m.name)),
        })
        .collect();
    let outs = loci_run::execute_together(items, registry, map, set, &shared)?;
    Ok(methods
        .iter()
        .zip(outs)
        .map(|(m, out)| (m.name, m.description, out))
        .collect())
}

/// `OUT/timing.json`: the demo's wall time (`wall_s`: map build to tables), the methods'
/// together (`methods_wall_s`: building, running, writing) and each one's share of the time
/// the paths took (`methods_s`).
fn write_timing(
    args: &DemoArgs,
    outputs: &[MethodOutput],
    set: &PathSet,
    wall_s: f64,
    methods_wall_s: f64,
) -> Result<()> {
    let poses: usize = set.paths.iter().map(|p| p.positions_m.len()).sum();
    let methods: BTreeMap<&str, f64> = outputs.iter().map(|(n, _, o)| (*n, o.seconds)).collect();
    write_json(
        &args.out.join("timing.json"),
        &serde_json::json!({
            "wall_s": wall_s,
            "methods_wall_s": methods_wall_s,
            "paths": set.paths.len(),
            "poses": poses,
            "methods_s": methods,
            "note": "wall_s: the whole demo (map build to tables); the methods ran together, in lockstep along each path, so what they share (the simulated VLM's annotations, the simulated image field, the MSM expert of one matcher) was computed once per pose; methods_s splits the time the paths took (the part of methods_wall_s after every component was built) in proportion to the time each method's own steps took",
        }),
    )?;
    Ok(())
}

/// The demo's `summary.json` (every method's run summary with its description and wall
/// time, the map's figures, the demo's configuration) and its convergence figures.
fn write_summary(
    args: &DemoArgs,
    map: &LandmarkMap,
    set: &PathSet,
    configs: &[(&'static str, ExperimentConfig)],
    outputs: &[MethodOutput],
    patches: usize,
    cells: usize,
) -> Result<()> {
    let counts = map.counts();
    let distance_m = outputs
        .iter()
        .map(|o| &o.2.summary.mass_within.distance_m)
        .max_by_key(|d| d.len())
        .cloned()
        .unwrap_or_default();
    let summary = DemoSummary {
        methods: outputs
            .iter()
            .map(|(name, description, o)| {
                // The object the method's run wrote to its own summary.json.
                let mut run = o.summary_json.clone();
                let Some(entry) = run.as_object_mut() else {
                    bail!("{name}: the run's summary is not an object");
                };
                entry.insert("description".into(), serde_json::json!(description));
                entry.insert("seconds".into(), serde_json::json!(o.seconds));
                Ok((*name, run))
            })
            .collect::<Result<_>>()?,
        distance_m: distance_m.clone(),
        map: serde_json::json!({
            "source": map.source(),
            "landmarks": counts.landmarks,
            "unique_tag_bundles": counts.unique_tag_bundles,
            "points": counts.points,
            "polylines": counts.polylines,
            "polygons": counts.polygons,
            "area_km2": counts.area_km2,
            "patches": patches,
            "cells": cells,
        }),
        config: DemoConfig {
            pbf: args.map.clone(),
            paths: set.paths.len(),
            protocol: args.protocol,
            trajectory: args.trajectory.clone(),
            length_m: args.length_m,
            step_m: DEFAULT_STEP_M,
            seed: args.seed,
            sigma_n_m_per_sqrt_m: DEFAULT_SIGMA_N_M_PER_SQRT_M,
            annotations_per_panorama: args.annotations_per_panorama,
            sim_style: args.sim_style.clone(),
            experiments: configs.iter().cloned().collect(),
        },
    };
    write_json(&args.out.join("summary.json"), &summary)?;
    // The paper's convergence figure, one line per method.
    let runs: Vec<(&str, &loci_eval::metrics::MassCurves)> = outputs
        .iter()
        .map(|(name, _, o)| (*name, &o.summary.mass_within))
        .collect();
    let panels = mass_panels(&runs);
    let title = format!("{}: convergence", map.source());
    for file in ["convergence.png", "convergence.svg", "convergence.pdf"] {
        convergence_figure(&args.out.join(file), &title, &panels)?;
    }
    Ok(())
}

/// Prints each method's mean ± CI beside its paired difference from the reference method
/// (`loci`, or `loci-landmarks-only` without the image expert) on the same paths.
fn print_results(
    args: &DemoArgs,
    methods: &[&Method],
    outputs: &[MethodOutput],
    set: &PathSet,
    map: &LandmarkMap,
    cells: usize,
    wall_s: f64,
) -> Result<()> {
    let counts = map.counts();
    let mean_length_m = set
        .paths
        .iter()
        .map(loci_eval::EvalPath::length_m)
        .sum::<f64>()
        / set.paths.len().max(1) as f64;
    println!(
        "\n{} paths of {:.0} m mean length (asked: {:.0} m) on {} ({} landmarks, {:.2} km², uniform prior over {} cells)",
        set.paths.len(),
        mean_length_m,
        args.length_m,
        map.source(),
        counts.landmarks,
        counts.area_km2,
        cells
    );
    // Every method ran on the same paths: the honest comparison with LOCI is the paired
    // difference per path (method − loci), beside each method's own mean ± CI.
    let per_path =
        |name: &str| loci_eval::metrics::read_paths_csv(&args.out.join(name).join("paths.csv"));
    let reference_name = REFERENCE_METHODS
        .into_iter()
        .find(|r| methods.iter().any(|m| m.name == *r))
        .unwrap_or(REFERENCE_METHODS[0]);
    let reference = methods
        .iter()
        .any(|m| m.name == reference_name)
        .then(|| per_path(reference_name))
        .transpose()?;
    println!(
        "{:<20} {:>20} {:>22} {:>20} {:>20} {:>22}",
        "method",
        "EDC100 (m)",
        format!("EDC100 − {reference_name} (m)"),
        "EDC50 (m)",
        "final error (m)",
        format!("final − {reference_name} (m)")
    );
    for (name, _, o) in outputs {
        let s = &o.summary;
        let (d100, dfinal) = match &reference {
            Some(r) if *name != reference_name => {
                let rows = loci_eval::paired::compare_runs(&per_path(name)?, r)?;
                let get = |m: &str| {
                    rows.iter()
                        .find(|(k, _)| *k == m)
                        .map(|(_, d)| {
                            loci_run::fmt_ci(&loci_eval::metrics::MeanCi {
                                mean: d.mean_diff,
                                ci95: d.ci95,
                                n: d.paths,
                            })
                        })
                        .unwrap_or_default()
                };
                (get("edc_100_m"), get("final_error_m"))
            }
            _ => ("—".to_owned(), "—".to_owned()),
        };
        println!(
            "{:<20} {:>20} {:>22} {:>20} {:>20} {:>22}",
            name,
            fmt_ci(&s.edc_100_m),
            d100,
            fmt_ci(&s.edc_50_m),
            fmt_ci(&s.final_error_m),
            dfinal
        );
    }
    println!(
        "(mean ± 1.96·SEM over paths; the differences are paired, per path; {:.0} s for {} methods; outputs in {})",
        wall_s,
        outputs.len(),
        args.out.display()
    );
    println!(
        "observations: SIMULATED — {} every observation from the true poses of {} (description style {}); these figures measure the method on simulations, not on panoramas (each summary.json's `evaluation`)",
        if args.no_image_expert {
            "the VLM simulator makes"
        } else {
            "the VLM simulator and the simulated image expert (wag-sim) make"
        },
        match &args.trajectory {
            Some(t) => format!("windows of the recorded trajectory {}", t.display()),
            None => "simulated random walks".to_owned(),
        },
        args.sim_style
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    fn count(args: &[&str]) -> usize {
        let cli = crate::Cli::try_parse_from([&["loci", "demo"], args].concat()).unwrap();
        match cli.command {
            crate::Command::Demo(a) => a.path_count(),
            _ => unreachable!("parsed `loci demo`"),
        }
    }

    #[test]
    fn the_protocol_sets_the_default_path_count_and_paths_overrides_it() {
        assert_eq!(count(&[]), super::DEMO_PATHS);
        assert_eq!(count(&["--protocol", "paper"]), super::PAPER_PATHS);
        assert_eq!(count(&["--protocol", "paper", "--paths", "7"]), 7);
        assert_eq!(count(&["--paths", "3"]), 3);
        assert!(crate::Cli::try_parse_from(["loci", "demo", "--protocol", "papr"]).is_err());
    }
}
