//! `loci sweep plan|task|submit|status|merge`: experiments × paths cut into tasks, run by
//! Slurm (or this machine), merged into what one `loci run` per experiment writes.
//!
//! The bookkeeping (manifest, markers, states, the sbatch script, squeue/sacct) is
//! `loci-sweep`'s; this module resolves experiments, runs a task through
//! [`loci_run::execute()`] and merges through [`loci_run::write_run_outputs`], so a
//! merged result is written by the same code as a local run. See docs/sweeps.md.

mod merge;
mod plan;
mod status;
mod submit;
mod task;

use clap::{Args, Subcommand};
use loci_config::ExperimentConfig;
use std::path::PathBuf;

/// `loci sweep …`.
#[derive(Subcommand)]
pub enum SweepCommand {
    /// Resolve experiments, cut each one's paths into tasks and write SWEEP/manifest.json.
    Plan(plan::PlanArgs),
    /// Run one task (default: the task $SLURM_ARRAY_TASK_ID). Exit 0: complete (run now or
    /// before); 1: the run failed; 2: the task cannot run as planned (bad index, another
    /// version, the experiment changed).
    Task(task::TaskArgs),
    /// Submit the tasks as one Slurm job array (`--slurm`), or run them here (`--local`).
    Submit(Box<submit::SubmitArgs>),
    /// Task states: done / running / failed / pending (markers, and Slurm where it answers).
    Status(status::StatusArgs),
    /// Merge finished tasks into one result per experiment, exactly as `loci run` writes it,
    /// plus a table across experiments.
    Merge(merge::MergeArgs),
}

/// The sweep folder argument shared by the commands that read a planned sweep.
#[derive(Args, Clone)]
pub struct SweepDir {
    /// The sweep folder (from `loci sweep plan -o`).
    pub sweep: PathBuf,
}

/// A task that cannot run as planned (exit code 2): resubmitting it cannot help.
#[derive(Debug)]
pub struct Refused(pub String);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Refused {}

/// The framework version manifests are checked against.
pub const LOCI_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The hash a sweep keeps of an experiment: its resolved configuration and, when it has a
/// Lua fusion rule, the rule's script (the configuration only names it).
pub fn experiment_hash(config: &ExperimentConfig) -> anyhow::Result<String> {
    let mut h = loci_core::hash::StableHash::new();
    h.part(config.to_json_pretty().as_bytes());
    if let Some(r) = &config.fusion.rule {
        let text = std::fs::read(&r.script).map_err(|e| {
            anyhow::anyhow!(
                "reading the fusion rule's script {}: {e}",
                r.script.display()
            )
        })?;
        h.part(&text);
    }
    Ok(loci_sweep::manifest::hex_hash(h.finish()))
}

/// Hash of a file's bytes, 16 hex digits.
pub fn file_hash(path: &std::path::Path) -> anyhow::Result<String> {
    Ok(loci_sweep::state::file_hash(path)?)
}

/// Runs a sweep command.
pub fn run(c: SweepCommand) -> anyhow::Result<()> {
    match c {
        SweepCommand::Plan(a) => plan::run(a),
        SweepCommand::Task(a) => task::run(a),
        SweepCommand::Submit(a) => submit::run(*a),
        SweepCommand::Status(a) => status::run(a),
        SweepCommand::Merge(a) => merge::run(a),
    }
}
