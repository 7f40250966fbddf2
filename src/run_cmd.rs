//! `loci run`: one experiment — a resolved [`ExperimentConfig`], from flags, a Lua script or
//! a JSON configuration — over its path set, to metrics files.

use crate::flags::RunFlags;
use crate::registry::{BuildContext, Registry, Shared};
use crate::setup::{cells_of, load_map, patches_of};
use anyhow::{Context, Result};
use loci_config::ExperimentConfig;
use loci_core::LandmarkMap;
use loci_core::io::OutputDir;
use loci_eval::metrics::{
    MeanCi, PathMetrics, mean_stage_seconds, write_json, write_path_csv, write_steps_csv,
    write_timings_csv, write_weights_csv,
};
use loci_eval::plot::{convergence_figure, mass_panels};
use loci_eval::runner::run_paths_logged;
use loci_eval::{Observers, PathSet, Summary, summarize};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// What `summary.json` says about a run besides its configuration and metrics: the same for
/// every subset of a path set (so `loci sweep merge` can write the summary of the whole).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunFacts {
    /// The observation side (experts, their weights, the extractor).
    pub observers: String,
    /// The map's source (its PBF), as the figure's title names it.
    pub map_source: String,
    /// Filter cell side, metres.
    pub cell_size_m: f64,
    /// Filter cells.
    pub cells: usize,
    /// Patch side, metres.
    pub patch_side_m: f64,
    /// Patches.
    pub patches: usize,
    /// The map frame's origin, `[lat, lon]` degrees (steps.csv's geographic columns).
    pub frame_origin_deg: [f64; 2],
    /// The experiment file the run came from (a Lua script or a resolved JSON), recorded
    /// with its hash in the provenance block, not in `config`.
    #[serde(skip)]
    pub script: Option<std::path::PathBuf>,
    /// The experts' descriptions in order: the names of their times in `timing.json`.
    #[serde(skip)]
    pub expert_names: Vec<String>,
    /// `summary.json`'s `evaluation` block (written at the top level, read back by merges).
    #[serde(skip)]
    pub evaluation: Evaluation,
}

/// `summary.json`'s `evaluation`: where the observations came from and which components
/// were handed ground truth, so that no reader takes a simulation for a measurement.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// `simulated` when every observation comes from simulators (a simulator expert, or an
    /// expert reading a simulator's annotations), `real` when none does (also an
    /// odometry-only run, which has no observation), `mixed` otherwise.
    pub observations: String,
    /// The components that received the ground truth: simulators (`extractor:simulated`,
    /// `experts[1]:wag-sim`) and a filter given the true start (`filter:histogram (start
    /// pose)`). Empty for a run of real observations from a uniform prior.
    pub truth_seen_by: Vec<String>,
    /// Each observation source and whether it is simulated, e.g. `experts[2]:msm ←
    /// extractor:replay (real)`.
    pub sources: Vec<String>,
    /// How the paths were made (the path file's `generator`: `random-walk`, or
    /// `trajectory:<file>` for windows of a recorded trajectory).
    pub paths: String,
}

impl Evaluation {
    /// The evaluation block of a resolved configuration run on paths from `generator`;
    /// `replayed_simulation`: its extractor replays a simulator's annotations
    /// ([`loci_core::Extractor::replays_simulation`]).
    pub fn of(
        config: &ExperimentConfig,
        registry: &Registry,
        generator: &str,
        replayed_simulation: bool,
    ) -> Result<Self> {
        let truth = truth_access(config, registry)?;
        let mut truth_seen_by = Vec::new();
        let extractor = config
            .extractor
            .as_ref()
            .filter(|_| registry.needs_annotations(config));
        if let Some(x) = extractor
            && truth.extractor
        {
            truth_seen_by.push(format!("extractor:{}", x.type_name));
        }
        let mut sources = Vec::new();
        let mut simulated = 0usize;
        for (i, e) in config.experts.iter().enumerate() {
            let at = format!("experts[{}]:{}", i + 1, e.type_name);
            let sim = truth.experts.get(i).copied().unwrap_or(false);
            if sim {
                truth_seen_by.push(at.clone());
            }
            let reads = registry
                .get(loci_plugin::abi::Kind::Expert, &e.type_name)
                .is_ok_and(|x| x.needs_annotations);
            let from = match (reads, extractor) {
                (true, Some(x)) if replayed_simulation => {
                    format!(" ← extractor:{} of a simulation", x.type_name)
                }
                (true, Some(x)) => format!(" ← extractor:{}", x.type_name),
                _ => String::new(),
            };
            let is_sim = sim || (reads && (truth.extractor || replayed_simulation));
            simulated += usize::from(is_sim);
            sources.push(format!(
                "{at}{from} ({})",
                if is_sim { "simulated" } else { "real" }
            ));
        }
        if crate::registry::start_pose_wanted(&config.filter) {
            truth_seen_by.push(format!("filter:{} (start pose)", config.filter.type_name));
        }
        let observations = if simulated == 0 {
            "real"
        } else if simulated == config.experts.len() {
            "simulated"
        } else {
            "mixed"
        };
        Ok(Evaluation {
            observations: observations.into(),
            truth_seen_by,
            sources,
            paths: generator.to_owned(),
        })
    }
}

/// Which observation components of a resolved configuration are simulators (the truth gate).
pub fn truth_access(
    config: &ExperimentConfig,
    registry: &Registry,
) -> Result<loci_eval::TruthAccess> {
    use loci_plugin::abi::Kind;
    let extractor = match &config.extractor {
        Some(x) if registry.needs_annotations(config) => {
            registry.is_simulator(Kind::Extractor, x)?
        }
        _ => false,
    };
    let experts = config
        .experts
        .iter()
        .map(|e| registry.is_simulator(Kind::Expert, &e.component()))
        .collect::<Result<Vec<bool>>>()?;
    Ok(loci_eval::TruthAccess { extractor, experts })
}

/// `summary.json`'s `config`.
#[derive(Serialize)]
struct RunRecord<'a> {
    /// The resolved configuration that ran.
    experiment: &'a ExperimentConfig,
    #[serde(flatten)]
    facts: &'a RunFacts,
    observed_steps: usize,
    steps: usize,
}

/// A merge of part of a sweep (`loci sweep merge --partial`): what is missing.
#[derive(Clone, Debug, Serialize)]
pub struct PartialNote {
    /// Tasks of the experiment whose outputs are missing.
    pub missing_tasks: Vec<usize>,
    /// Paths of the experiment the summary does not cover.
    pub missing_paths: usize,
    /// Paths of the experiment in all.
    pub planned_paths: usize,
}

#[derive(Serialize)]
struct SummaryFile<'a> {
    config: RunRecord<'a>,
    evaluation: &'a Evaluation,
    #[serde(flatten)]
    summary: &'a Summary,
    #[serde(skip_serializing_if = "Option::is_none")]
    partial: Option<&'a PartialNote>,
    /// What built the numbers, from which bytes (`provenance.rs`).
    provenance: serde_json::Value,
}

/// `timing.json`: wall time is kept out of `summary.json`, so that the summary of a run is a
/// function of its configuration and paths alone (a sweep's merge is byte-identical to it).
#[derive(Serialize)]
struct TimingFile {
    /// Wall time of the filter runs, seconds (summed over tasks for a merged sweep).
    seconds: f64,
    paths: usize,
    steps: usize,
    /// Sweep tasks merged (1 for a plain run).
    tasks: usize,
    /// Mean wall time per step of each stage, seconds (`extract`, `expert:<name>` — a
    /// matcher's time is in its expert's —, `fusion`, `cells`, `filter_update`, `metrics`,
    /// `logging`, `filter_predict`, `step`), over `timed_steps` steps; per step in
    /// `timings.csv`. Empty for a merged sweep (each task's folder has its own).
    per_step_s: serde_json::Map<String, serde_json::Value>,
    timed_steps: usize,
}

/// The files of a run (`paths.csv`, `steps.csv`, `summary.json`, `timing.json`,
/// `timings.csv` when the results were timed, `fusion_weights.csv` when a fusion rule chose
/// the weights, `mass_within.svg`), published into the locked folder `out` as one set with
/// `summary.json` — the completion marker — last (see [`OutputDir`]); returns the summary.
pub fn write_run_outputs(
    out: &OutputDir,
    config: &ExperimentConfig,
    facts: &RunFacts,
    results: &[PathMetrics],
    seconds: f64,
    tasks: usize,
    partial: Option<&PartialNote>,
) -> Result<Summary> {
    let summary = summarize(results, config.outputs.curve_step_m);
    let steps: usize = results.iter().map(|r| r.records.len()).sum();
    let observed_steps: usize = results
        .iter()
        .map(|r| r.records.iter().filter(|s| s.observed).count())
        .sum();
    out.publish("summary.json", |stage: &Path| -> Result<()> {
        write_path_csv(&stage.join("paths.csv"), results)?;
        let frame = loci_core::LocalFrame::new(loci_core::LatLon::new(
            facts.frame_origin_deg[0],
            facts.frame_origin_deg[1],
        ));
        write_steps_csv(&stage.join("steps.csv"), results, &frame)?;
        let (per_stage, timed_steps) = mean_stage_seconds(results, &facts.expert_names);
        if timed_steps > 0 {
            write_timings_csv(&stage.join("timings.csv"), results)?;
            // What a fusion rule did: the weight of every expert at every step.
            if config.fusion.rule.is_some() {
                let types: Vec<&str> = config
                    .experts
                    .iter()
                    .map(|e| e.type_name.as_str())
                    .collect();
                let names: Vec<String> = types
                    .iter()
                    .enumerate()
                    .map(|(i, t)| {
                        if types.iter().filter(|u| *u == t).count() > 1 {
                            format!("{t}#{}", i + 1)
                        } else {
                            (*t).to_owned()
                        }
                    })
                    .collect();
                write_weights_csv(&stage.join("fusion_weights.csv"), results, &names)?;
            }
        }
        write_json(
            &stage.join("timing.json"),
            &TimingFile {
                seconds,
                paths: results.len(),
                steps,
                tasks,
                per_step_s: per_stage
                    .into_iter()
                    .map(|(k, v)| (k, serde_json::json!(v)))
                    .collect(),
                timed_steps,
            },
        )?;
        let title = match &config.name {
            Some(n) => format!("{n} — {}", facts.map_source),
            None => facts.map_source.clone(),
        };
        convergence_figure(
            &stage.join("mass_within.svg"),
            &title,
            &mass_panels(&[(&method_label(config), &summary.mass_within)]),
        )?;
        let file = SummaryFile {
            config: RunRecord {
                experiment: config,
                facts,
                observed_steps,
                steps,
            },
            evaluation: &facts.evaluation,
            summary: &summary,
            partial,
            provenance: crate::provenance::of(config, facts.script.as_deref()),
        };
        write_json(&stage.join("summary.json"), &file)?;
        Ok(())
    })?
    .with_context(|| format!("writing the run's outputs in {}", out.path().display()))?;
    Ok(summary)
}

/// What a run produced.
pub struct RunOutput {
    /// Aggregates.
    pub summary: Summary,
    /// Wall time of the filter runs, seconds.
    pub seconds: f64,
}

/// Builds the observation side of a resolved configuration: its experts, the extractor when
/// one of them reads annotations, their weights and the fusion rule.
pub fn build_observers(
    config: &ExperimentConfig,
    registry: &Registry,
    ctx: &BuildContext<'_>,
) -> Result<Option<Observers>> {
    // Every component is configured before the experiment starts; the first that fails
    // stops it with its name.
    let mut experts = Vec::with_capacity(config.experts.len());
    for (i, e) in config.experts.iter().enumerate() {
        let x = registry
            .build_expert(&e.component(), ctx)
            .with_context(|| format!("experts[{}]", i + 1))?;
        if x.patches() != ctx.patches.len() {
            anyhow::bail!(
                "expert `{}` scores {} patches but the experiment has {}",
                x.describe(),
                x.patches(),
                ctx.patches.len()
            );
        }
        experts.push(x);
    }
    if experts.is_empty() {
        return Ok(None);
    }
    let extractor = match (&config.extractor, registry.needs_annotations(config)) {
        (Some(x), true) => Some(registry.build_extractor(x, ctx).context("extractor")?),
        _ => None,
    };
    let weights: Vec<f32> = config.experts.iter().map(|e| e.weight).collect();
    let rule = match &config.fusion.rule {
        Some(r) => Some(crate::fusion_rule::fusion_rule(r, &weights)?),
        None => None,
    };
    let images = match &config.panoramas {
        Some(p) => Some(Arc::new(panorama_images(p)?)),
        None => None,
    };
    Ok(Some(Observers {
        extractor,
        experts,
        cells: Arc::new(loci_core::CellPatchMap::build(ctx.grid, ctx.patches)),
        patches: ctx.patches.len(),
        weights,
        rule,
        truth: truth_access(config, registry)?,
        images,
    }))
}

/// The pictures of `--panorama-dir` (a VIGOR folder or a CSV `path,lat,lon[,id]`) by id.
fn panorama_images(spec: &Path) -> Result<loci_eval::runner::PanoramaImages> {
    let list = loci_extractor_vlm::batch::list_panoramas(spec)
        .with_context(|| format!("panoramas (--panorama-dir) {}", spec.display()))?;
    let n = list.len();
    let images: loci_eval::runner::PanoramaImages =
        list.into_iter().map(|p| (p.id, p.path)).collect();
    if images.len() < n {
        anyhow::bail!(
            "panoramas (--panorama-dir) {}: {} pictures but only {} distinct ids; each id must name one picture",
            spec.display(),
            n,
            images.len()
        );
    }
    Ok(images)
}

/// Refuses simulators on recorded paths (trajectory windows) unless the configuration
/// allows them: there a simulator would observe the recorded track, not the panoramas.
fn check_simulators_on_recorded(
    config: &ExperimentConfig,
    evaluation: &Evaluation,
    set: &PathSet,
) -> Result<()> {
    let simulators: Vec<&String> = evaluation
        .truth_seen_by
        .iter()
        .filter(|c| !c.starts_with("filter:"))
        .collect();
    if set.is_recorded() && !simulators.is_empty() && !config.allow_simulated_on_recorded {
        anyhow::bail!(
            "{} holds windows of a recorded trajectory ({}), but {} {} a simulator that observes the ground truth — here the recorded track — instead of the panoramas; use a real extractor and experts (e.g. --extractor replay, --observations wag), or pass --allow-simulated-on-recorded (Lua/JSON `allow_simulated_on_recorded = true`) to run it anyway",
            config.paths.display(),
            set.generator,
            simulators
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            if simulators.len() == 1 { "is" } else { "are" }
        );
    }
    Ok(())
}

/// What a run builds before its first path.
struct Prepared {
    grid: loci_core::CellGrid,
    patches: loci_core::PatchGrid,
    make_filter: crate::registry::FilterMaker,
    observers: Option<Observers>,
    evaluation: Evaluation,
}

/// Everything a run does before its first path, shared by [`execute`] and [`dry_run`]: the
/// grids, the path set checked against them, the curve spacing bounded, the filter and
/// every observation component built (the first that fails stops it, named).
fn prepare(
    config: &ExperimentConfig,
    registry: &Registry,
    map: &Arc<LandmarkMap>,
    set: &PathSet,
    shared: &Shared,
) -> Result<Prepared> {
    let grid = cells_of(&config.grid, map)?;
    set.check_against(map.frame(), &grid.bounds(), &config.paths)?;
    check_curve_points(config, set)?;
    let mut evaluation = Evaluation::of(config, registry, &set.generator, false)?;
    check_simulators_on_recorded(config, &evaluation, set)?;
    let patches = patches_of(&config.grid, map)?;
    let ctx = BuildContext::new(registry, map, Some(&config.map), &patches, &grid, shared);
    let inner = registry
        .build_filter(&config.filter, &ctx)
        .context("filter")?;
    // The truth gate for filters: the start pose reaches only a filter with a start prior.
    let wants_start = crate::registry::start_pose_wanted(&config.filter);
    let make_filter: crate::registry::FilterMaker = Arc::new(move |s| {
        inner(&loci_eval::FilterStart {
            path_id: s.path_id,
            start_m: s.start_m.filter(|_| wants_start),
        })
    });
    let observers = build_observers(config, registry, &ctx)?;
    if let Some(x) = observers.as_ref().and_then(|o| o.extractor.as_ref())
        && x.replays_simulation()
    {
        evaluation = Evaluation::of(config, registry, &set.generator, true)?;
    }
    Ok(Prepared {
        grid,
        patches,
        make_filter,
        observers,
        evaluation,
    })
}

/// Runs a resolved configuration on `map` and `set` and writes its outputs. `shared` holds
/// what several runs on the same map may share (the demo's MSM index).
pub fn execute(
    config: &ExperimentConfig,
    registry: &Registry,
    map: &Arc<LandmarkMap>,
    set: &PathSet,
    shared: &Shared,
    rerun: Option<(&crate::rerun_log::Recording, &str)>,
    script: Option<&Path>,
) -> Result<RunOutput> {
    let Prepared {
        grid,
        patches,
        make_filter,
        observers,
        evaluation,
    } = prepare(config, registry, map, set, shared)?;
    if let Some(note) = crate::setup::cell_alignment_note(&config.grid, &grid, &patches) {
        eprintln!("{note}");
    }
    // Taken once every component is built (a failed start writes nothing) and held until
    // the outputs are published: a second run to the same folder is refused at once
    // instead of mixing its files with ours.
    let out = OutputDir::lock(&config.output)?;
    let describe = observers.as_ref().map_or("none".into(), |o| o.describe());
    if observers.is_none() {
        eprintln!(
            "note: no observations (--observations): this run is odometry-only — the prior, moved by noisy odometry"
        );
    }
    // One line when it starts (logs and pipes see no progress bar), the bar on a terminal.
    let poses: usize = set.paths.iter().map(|p| p.positions_m.len()).sum();
    eprintln!(
        "{}: {} paths, {poses} poses, {} cells of {} m …",
        method_label(config),
        set.paths.len(),
        grid.len(),
        grid.cell_size_m
    );
    // One tick per pose (steps of all paths, in parallel), so the ETA is per method.
    let bar = crate::progress::bar(poses as u64, &method_label(config));
    let t0 = std::time::Instant::now();
    let logger = match rerun {
        Some((rec, method)) => {
            Some(rec.logger(method, set.paths.len(), map, grid, &config.logging)?)
        }
        None => None,
    };
    let results = run_paths_logged(
        set,
        grid.len(),
        &|p| make_filter(p),
        observers.as_ref(),
        logger
            .as_ref()
            .map(|l| l as &dyn loci_eval::runner::StepLogger),
        &|| bar.inc(1),
    );
    bar.finish_and_clear();
    let results = results?;
    let seconds = t0.elapsed().as_secs_f64();
    let facts = RunFacts {
        observers: describe.clone(),
        map_source: map.source().to_owned(),
        cell_size_m: grid.cell_size_m,
        cells: grid.len(),
        patch_side_m: patches.side_m(),
        patches: patches.len(),
        frame_origin_deg: {
            let o = map.frame().origin();
            [o.lat_deg, o.lon_deg]
        },
        script: script.map(Path::to_owned),
        expert_names: observers
            .as_ref()
            .map_or_else(Vec::new, Observers::expert_names),
        evaluation,
    };
    let summary = write_run_outputs(&out, config, &facts, &results, seconds, 1, None)?;
    let steps: usize = results.iter().map(|r| r.records.len()).sum();
    let observed_steps: usize = results
        .iter()
        .map(|r| r.records.iter().filter(|s| s.observed).count())
        .sum();
    eprintln!(
        "{describe}: {} paths in {seconds:.1} s ({observed_steps} of {steps} steps observed) — final error {} m, EDC50 {} m, EDC100 {} m",
        summary.paths,
        fmt_ci(&summary.final_error_m),
        fmt_ci(&summary.edc_50_m),
        fmt_ci(&summary.edc_100_m)
    );
    Ok(RunOutput { summary, seconds })
}

/// A run's name in figures and tables: the experiment's `name`, else its experts' types
/// (`wag-sim + msm`), else `odometry only`.
pub fn method_label(config: &ExperimentConfig) -> String {
    let types: Vec<&str> = config
        .experts
        .iter()
        .map(|e| e.type_name.as_str())
        .collect();
    label_from(config.name.as_deref(), &types)
}

/// [`method_label`] from an experiment's name and its experts' types (`loci plot` reads
/// them from a summary).
pub fn label_from(name: Option<&str>, expert_types: &[&str]) -> String {
    match name {
        Some(n) => n.to_owned(),
        None if expert_types.is_empty() => "odometry only".into(),
        None => expert_types.join(" + "),
    }
}

/// The most points a mass-within curve of `summary.json` may have.
const MAX_CURVE_POINTS: f64 = 1e7;

/// Refuses a curve spacing that would sample the longest path at more than
/// [`MAX_CURVE_POINTS`] points (summarising would allocate them all).
fn check_curve_points(config: &ExperimentConfig, set: &PathSet) -> Result<()> {
    let longest_m = set
        .paths
        .iter()
        .map(crate::paths_cmd::path_length_m)
        .fold(0.0, f64::max);
    let step = config.outputs.curve_step_m;
    let points = longest_m / step;
    if points > MAX_CURVE_POINTS {
        anyhow::bail!(
            "outputs.curve_step_m (--curve-step-m) = {step} m samples the longest path ({longest_m:.0} m) at {} points, more than the {} a curve may have; choose at least {} m",
            loci_core::error::number(points),
            loci_core::error::number(MAX_CURVE_POINTS),
            loci_core::error::number(longest_m / MAX_CURVE_POINTS)
        );
    }
    Ok(())
}

/// `--dry-run`: everything a run does before its first path — the map and the path file
/// loaded and checked against each other and the grid, the filter and every expert and the
/// extractor built (plugins loaded and configured), the fusion rule called once on a
/// synthetic step — and nothing after. Returns a one-line account.
pub fn dry_run(config: &ExperimentConfig, registry: &Registry) -> Result<String> {
    let map = Arc::new(load_map(&config.map)?);
    let set = PathSet::load(&config.paths)?;
    let Prepared {
        grid,
        make_filter,
        observers,
        evaluation,
        ..
    } = prepare(config, registry, &map, &set, &Shared::default())?;
    if let Some(first) = set.paths.first() {
        make_filter(&loci_eval::FilterStart {
            path_id: first.id,
            start_m: (!first.positions_m.is_empty()).then(|| first.position(0)),
        })
        .context("filter (for the first path)")?;
    }
    let mut rule_note = String::new();
    if let Some(r) = &config.fusion.rule {
        let weights: Vec<f32> = config.experts.iter().map(|x| x.weight).collect();
        let rule = match observers.as_ref().and_then(|o| o.rule.clone()) {
            Some(rule) => rule,
            None => crate::fusion_rule::fusion_rule(r, &weights)?,
        };
        let names: Vec<String> = observers.as_ref().map_or_else(Vec::new, |o| {
            o.experts.iter().map(|e| e.name().to_owned()).collect()
        });
        let step = loci_eval::runner::StepContext {
            path_id: 0,
            step: 0,
            annotations: 1,
            experts: names
                .into_iter()
                .map(|name| loci_eval::runner::ExpertSummary {
                    name,
                    informative: true,
                    max_ll: 0.0,
                    mean_ll: -1.0,
                })
                .collect(),
        };
        let w = rule
            .weights(&step)
            .map_err(|e| anyhow::anyhow!("fusion rule on a synthetic step: {e}"))?;
        rule_note = format!("; the fusion rule answered {w:?} on a synthetic step");
    }
    Ok(format!(
        "map {} ({} landmarks), {} paths inside the {} × {} grid, filter `{}`, observations: {} ({}; truth seen by: {}){rule_note}",
        config.map.display(),
        map.landmarks().len(),
        set.paths.len(),
        grid.cols,
        grid.rows,
        config.filter.type_name,
        observers.as_ref().map_or("none".into(), |o| o.describe()),
        evaluation.observations,
        if evaluation.truth_seen_by.is_empty() {
            "nothing".to_owned()
        } else {
            evaluation.truth_seen_by.join(", ")
        },
    ))
}

/// `mean ± ci95`.
pub fn fmt_ci(m: &MeanCi) -> String {
    match m.ci95 {
        Some(c) => format!("{:.1} ± {:.1}", m.mean, c),
        None => format!("{:.1}", m.mean),
    }
}

/// Loads the inputs of a resolved configuration, runs it and writes its outputs (and its
/// Rerun recording when its logging asks for one); `script` is the experiment file it came
/// from, if any (for the provenance block).
pub fn run_config(
    config: &ExperimentConfig,
    registry: &Registry,
    script: Option<&Path>,
) -> Result<()> {
    let map = Arc::new(load_map(&config.map)?);
    let set = PathSet::load(&config.paths)?;
    let rec = crate::rerun_log::Recording::open(&config.logging)?;
    if let Some(r) = &rec {
        r.log_map(&map)?;
    }
    let method = config.name.as_deref().unwrap_or("run");
    execute(
        config,
        registry,
        &map,
        &set,
        &Shared::default(),
        rec.as_ref().map(|r| (r, method)),
        script,
    )?;
    if let Some(r) = rec {
        r.finish();
    }
    eprintln!("wrote {}", config.output.display());
    Ok(())
}

/// Prints a resolved configuration as JSON, or as a Lua script with `format = "lua"`.
pub fn print_config(config: &ExperimentConfig, format: &str) {
    if format == "lua" {
        print!("{}", config.to_lua());
    } else {
        println!("{}", config.to_json_pretty());
    }
}

/// `loci run` with flags.
pub fn run(flags: RunFlags) -> Result<()> {
    let registry = Registry::new(&flags.observations.plugins)?;
    let config = flags.to_config(&registry)?;
    if let Some(format) = &flags.print_config {
        print_config(&config, format);
        return Ok(());
    }
    run_config(&config, &registry, None)
}
