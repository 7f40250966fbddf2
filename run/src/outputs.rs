//! A run's files: `paths.csv`, `steps.csv`, `summary.json`, `timing.json`, `timings.csv`,
//! `fusion_weights.csv` and `mass_within.svg`, published as one set.

use crate::RunError;
use crate::error::Context;
use crate::evaluation::Evaluation;
use loci_config::ExperimentConfig;
use loci_core::io::OutputDir;
use loci_eval::Summary;
use loci_eval::metrics::{PathMetrics, RunDigest, RunFiles, write_json, write_path_csv};
use loci_eval::plot::{convergence_figure, mass_panels};
use serde::{Deserialize, Serialize};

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
    /// The experts' keys in order ([`loci_eval::Observers::expert_keys`]): the names of
    /// their times in `timing.json` and of the columns of `fusion_weights.csv`.
    #[serde(skip)]
    pub expert_keys: Vec<String>,
    /// `summary.json`'s `evaluation` block (written at the top level, read back by merges).
    #[serde(skip)]
    pub evaluation: Evaluation,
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

/// How many sweep tasks a summary covers and, for a partial merge, what is missing (a plain
/// run: [`Tasks::ONE`]).
#[derive(Clone, Copy, Debug)]
pub struct Tasks<'a> {
    /// Tasks merged (1 for a plain run).
    pub tasks: usize,
    /// What a partial merge lacks.
    pub partial: Option<&'a PartialNote>,
}

impl Tasks<'_> {
    /// A plain run: one task, nothing missing.
    pub const ONE: Tasks<'static> = Tasks {
        tasks: 1,
        partial: None,
    };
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
    /// What built the numbers, from which bytes (made by the caller: the binary's `provenance`).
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

/// The per-step files of a run (`steps.csv`; `timings.csv` and `fusion_weights.csv` when its
/// paths were timed), opened in `out`'s staging folder (created afresh) for rows streamed
/// path by path; [`publish_run_outputs`] adds the rest and publishes them.
pub fn stage_run_files(
    out: &OutputDir,
    config: &ExperimentConfig,
    facts: &RunFacts,
) -> Result<RunFiles, RunError> {
    let staging = out.stage()?;
    let frame = loci_core::LocalFrame::new(loci_core::LatLon::new(
        facts.frame_origin_deg[0],
        facts.frame_origin_deg[1],
    ));
    // What a fusion rule did: the weight of every expert at every step.
    let weight_experts = config
        .fusion
        .rule
        .is_some()
        .then(|| facts.expert_keys.clone());
    Ok(RunFiles::create(
        &staging,
        frame,
        config.outputs.curve_step_m,
        weight_experts,
    )?)
}

/// The files of a run (`paths.csv`, `steps.csv`, `summary.json`, `timing.json`,
/// `timings.csv` when the results were timed, `fusion_weights.csv` when a fusion rule chose
/// the weights, `mass_within.svg`), published into the locked folder `out` as one set with
/// `summary.json` — the completion marker — last (see [`OutputDir`]); `provenance` is the
/// summary's `provenance` block (made by the caller). Returns the summary and the
/// `summary.json` object as written (so a caller that gathers summaries need not read the
/// file back). For results held whole (a merge); a run streams its rows
/// ([`stage_run_files`], [`publish_run_outputs`]).
pub fn write_run_outputs(
    out: &OutputDir,
    config: &ExperimentConfig,
    facts: &RunFacts,
    results: &[PathMetrics],
    seconds: f64,
    tasks: Tasks<'_>,
    provenance: serde_json::Value,
) -> Result<(Summary, serde_json::Value), RunError> {
    let mut files = stage_run_files(out, config, facts)?;
    for p in results {
        files.add(p)?;
    }
    let digest = files.finish()?;
    publish_run_outputs(out, config, facts, &digest, seconds, tasks, provenance)
}

/// Writes the rest of a run's files (see [`write_run_outputs`]) from the digest of the
/// paths whose rows [`stage_run_files`]'s files hold, and publishes the staging folder. On
/// failure the output folder is as it was.
pub fn publish_run_outputs(
    out: &OutputDir,
    config: &ExperimentConfig,
    facts: &RunFacts,
    digest: &RunDigest,
    seconds: f64,
    tasks: Tasks<'_>,
    provenance: serde_json::Value,
) -> Result<(Summary, serde_json::Value), RunError> {
    let Tasks { tasks, partial } = tasks;
    let summary = digest.summary();
    let (steps, observed_steps) = (digest.steps(), digest.observed_steps());
    let staging = out.staging_path();
    let written = (|| -> Result<serde_json::Value, RunError> {
        write_path_csv(&staging.join("paths.csv"), digest.paths())?;
        let (per_stage, timed_steps) = digest.mean_stage_seconds(&facts.expert_keys);
        write_json(
            &staging.join("timing.json"),
            &TimingFile {
                seconds,
                paths: digest.paths().len(),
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
            &staging.join("mass_within.svg"),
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
            provenance,
        };
        write_json(&staging.join("summary.json"), &file)?;
        serde_json::to_value(&file).map_err(|e| RunError::Component(Box::new(e)))
    })();
    let written = written
        .inspect_err(|_| {
            let _ = std::fs::remove_dir_all(&staging);
        })
        .with_context(|| format!("writing the run's outputs in {}", out.path().display()))?;
    out.publish_staged("summary.json")?;
    Ok((summary, written))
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
