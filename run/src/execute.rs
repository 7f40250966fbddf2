//! Running a resolved configuration over a path set: prepare, lock the output folder, run
//! the paths (with a progress bar and the Rerun logger), write the outputs.

use crate::RunError;
use crate::outputs::{RunFacts, method_label, write_run_outputs};
use crate::prepare::{Prepared, prepare};
use loci_config::ExperimentConfig;
use loci_core::LandmarkMap;
use loci_core::io::OutputDir;
use loci_eval::metrics::MeanCi;
use loci_eval::runner::run_paths_logged;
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
    let RunOrigin { script, provenance } = origin;
    let Prepared {
        grid,
        patches,
        make_filter,
        observers,
        evaluation,
    } = prepare(config, registry, map, set, shared)?;
    if let Some(note) = loci_registry::setup::cell_alignment_note(&config.grid, &grid, &patches) {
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
        expert_keys: observers
            .as_ref()
            .map_or_else(Vec::new, Observers::expert_keys),
        evaluation,
    };
    let (summary, summary_json) = write_run_outputs(
        &out,
        config,
        &facts,
        &results,
        seconds,
        crate::outputs::Tasks::ONE,
        provenance,
    )?;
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
    Ok(RunOutput {
        summary,
        summary_json,
        seconds,
    })
}

/// `mean ± ci95`.
pub fn fmt_ci(m: &MeanCi) -> String {
    match m.ci95 {
        Some(c) => format!("{:.1} ± {:.1}", m.mean, c),
        None => format!("{:.1}", m.mean),
    }
}
