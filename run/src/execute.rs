//! Running a resolved configuration over a path set: prepare, lock the output folder, run
//! the paths (with a progress bar and the Rerun logger), write the outputs.

use crate::RunError;
use crate::outputs::{RunFacts, method_label, publish_run_outputs, stage_run_files};
use crate::prepare::{Prepared, prepare};
use loci_config::ExperimentConfig;
use loci_core::LandmarkMap;
use loci_core::io::OutputDir;
use loci_eval::metrics::MeanCi;
use loci_eval::metrics::{RunDigest, RunFiles};
use loci_eval::runner::{RunSpec, run_paths_streamed};
use loci_eval::{Observers, PathSet, Summary};
use loci_registry::{Registry, Shared};
use std::path::Path;
use std::sync::Arc;

/// Where a run comes from, for its summary: the experiment file (a Lua script or a JSON
/// configuration; `None` for flags and the demo) and the `provenance` block its caller made.
pub struct RunOrigin<'a> {
    /// The experiment file.
    pub script: Option<&'a Path>,
    /// `summary.json`'s `provenance`.
    pub provenance: serde_json::Value,
}

/// What a run produced.
pub struct RunOutput {
    /// Aggregates.
    pub summary: Summary,
    /// The `summary.json` object the run wrote.
    pub summary_json: serde_json::Value,
    /// Wall time of the filter runs, seconds.
    pub seconds: f64,
}

/// One run of [`execute_together`]: a resolved configuration, where it comes from, and the
/// method name its Rerun recording is logged under (with the recording).
pub struct RunItem<'a> {
    /// The resolved configuration.
    pub config: &'a ExperimentConfig,
    /// Its origin, for the summary.
    pub origin: RunOrigin<'a>,
    /// The recording and the method name, when logging to Rerun.
    pub rerun: Option<(&'a loci_rerun::Recording, &'a str)>,
}

/// A run with every component built, its output folder locked and its per-step files open
/// in the folder's staging folder.
struct Started<'a> {
    config: &'a ExperimentConfig,
    prepared: Prepared,
    out: OutputDir,
    facts: RunFacts,
    logger: Option<Box<dyn loci_eval::runner::StepLogger>>,
    provenance: serde_json::Value,
}

/// Prepares `item` (every component built, the first that fails named), locks its output
/// folder (a second run to the same folder is refused at once instead of mixing its files)
/// and opens its per-step files there, to be written path by path.
fn start<'a>(
    item: RunItem<'a>,
    registry: &Registry,
    map: &Arc<LandmarkMap>,
    set: &PathSet,
    shared: &Shared,
) -> Result<(Started<'a>, RunFiles), RunError> {
    let RunItem {
        config,
        origin,
        rerun,
    } = item;
    let prepared = prepare(config, registry, map, set, shared)?;
    if let Some(note) =
        loci_registry::setup::cell_alignment_note(&config.grid, &prepared.grid, &prepared.patches)
    {
        eprintln!("{note}");
    }
    // Taken once every component is built (a failed start writes nothing) and held until
    // the outputs are published.
    let out = OutputDir::lock(&config.output)?;
    let describe = prepared
        .observers
        .as_ref()
        .map_or("none".into(), |o| o.describe());
    if prepared.observers.is_none() {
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
        prepared.grid.len(),
        prepared.grid.cell_size_m
    );
    let logger = match rerun {
        Some((rec, method)) => {
            let l = rec.logger(method, set.paths.len(), map, prepared.grid, &config.logging)?;
            Some(Box::new(l) as Box<dyn loci_eval::runner::StepLogger>)
        }
        None => None,
    };
    let facts = facts_of(&prepared, map, describe, origin.script);
    let files = stage_run_files(&out, config, &facts)?;
    Ok((
        Started {
            config,
            prepared,
            out,
            facts,
            logger,
            provenance: origin.provenance,
        },
        files,
    ))
}

/// What the run's summary says of it besides its configuration and metrics.
fn facts_of(
    prepared: &Prepared,
    map: &LandmarkMap,
    describe: String,
    script: Option<&Path>,
) -> RunFacts {
    let o = map.frame().origin();
    RunFacts {
        observers: describe,
        map_source: map.source().to_owned(),
        cell_size_m: prepared.grid.cell_size_m,
        cells: prepared.grid.len(),
        patch_side_m: prepared.patches.side_m(),
        patches: prepared.patches.len(),
        frame_origin_deg: [o.lat_deg, o.lon_deg],
        script: script.map(Path::to_owned),
        expert_keys: prepared
            .observers
            .as_ref()
            .map_or_else(Vec::new, Observers::expert_keys),
        evaluation: prepared.evaluation.clone(),
    }
}

/// Writes the rest of a started run's outputs from the digest of its paths and publishes
/// them.
fn finish(s: Started<'_>, digest: &RunDigest, seconds: f64) -> Result<RunOutput, RunError> {
    let Started {
        config,
        out,
        facts,
        provenance,
        ..
    } = s;
    let (summary, summary_json) = publish_run_outputs(
        &out,
        config,
        &facts,
        digest,
        seconds,
        crate::outputs::Tasks::ONE,
        provenance,
    )?;
    eprintln!(
        "{}: {} paths in {seconds:.1} s ({} of {} steps observed) — final error {} m, EDC50 {} m, EDC100 {} m",
        facts.observers,
        summary.paths,
        digest.observed_steps(),
        digest.steps(),
        fmt_ci(&summary.final_error_m),
        fmt_ci(&summary.edc_50_m),
        fmt_ci(&summary.edc_100_m)
    );
    Ok(RunOutput {
        summary,
        summary_json,
        seconds,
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
    rerun: Option<(&loci_rerun::Recording, &str)>,
    origin: RunOrigin<'_>,
) -> Result<RunOutput, RunError> {
    let item = RunItem {
        config,
        origin,
        rerun,
    };
    let mut out = execute_together(vec![item], registry, map, set, shared)?;
    out.pop()
        .ok_or_else(|| crate::error::invalid("no run was made".to_owned()))
}

/// Runs several resolved configurations on the same `map` and `set` together — in lockstep
/// along each path, so that what their components share is computed once per pose
/// (`loci_eval::share`: one extraction, one scoring per distinct expert configuration) — and
/// writes each one's outputs, exactly those it writes run alone. Every run is built and its
/// folder locked before the first path (one that fails stops all, named). A run's `seconds`
/// is its share of the wall time, in proportion to the time its own steps took (work shared
/// with runs before it in `items` counts for the first run that needed it); alone, the wall
/// time.
pub fn execute_together(
    items: Vec<RunItem<'_>>,
    registry: &Registry,
    map: &Arc<LandmarkMap>,
    set: &PathSet,
    shared: &Shared,
) -> Result<Vec<RunOutput>, RunError> {
    let (started, mut files): (Vec<Started<'_>>, Vec<RunFiles>) = items
        .into_iter()
        .map(|item| start(item, registry, map, set, shared))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .unzip();
    let poses: usize = set.paths.iter().map(|p| p.positions_m.len()).sum();
    let label = match started.as_slice() {
        [one] => method_label(one.config),
        many => format!("{} methods", many.len()),
    };
    // One tick per pose of each run (steps of all paths, in parallel).
    let bar = crate::progress::bar((poses * started.len()) as u64, &label);
    let specs: Vec<RunSpec<'_>> = started
        .iter()
        .map(|s| RunSpec {
            cells: s.prepared.grid.len(),
            make_filter: s.prepared.make_filter.as_ref(),
            observers: s.prepared.observers.as_ref(),
            logger: s.logger.as_deref(),
        })
        .collect();
    let t0 = std::time::Instant::now();
    // Each path's rows are written as soon as it and the paths before it are done, and its
    // records dropped: memory does not grow with the number of paths.
    // Free pages go back to the system at most once a second (`crate::memory`): a trim
    // makes the next path fault its buffers in again, which costs a short path ~20 %.
    let mut trimmed = std::time::Instant::now();
    let ran = run_paths_streamed(set, &specs, &|| bar.inc(1), &mut |path| {
        for (f, m) in files.iter_mut().zip(&path) {
            f.add(m)?;
        }
        drop(path);
        if trimmed.elapsed().as_secs_f64() >= 1.0 {
            crate::memory::release_free_memory();
            trimmed = std::time::Instant::now();
        }
        Ok(())
    });
    bar.finish_and_clear();
    ran?;
    let wall_s = t0.elapsed().as_secs_f64();
    drop(specs);
    let digests = files
        .into_iter()
        .map(RunFiles::finish)
        .collect::<Result<Vec<_>, _>>()?;
    // Each run's share of the wall time, in proportion to the time its own steps took.
    let own: Vec<f64> = digests.iter().map(|d| d.timed().1).collect();
    let total: f64 = own.iter().sum();
    started
        .into_iter()
        .zip(&digests)
        .zip(own)
        .map(|((s, d), own_s)| {
            let seconds = if total > 0.0 {
                wall_s * own_s / total
            } else {
                wall_s
            };
            finish(s, d, seconds)
        })
        .collect()
}

/// `mean ± ci95`.
pub fn fmt_ci(m: &MeanCi) -> String {
    match m.ci95 {
        Some(c) => format!("{:.1} ± {:.1}", m.mean, c),
        None => format!("{:.1}", m.mean),
    }
}
