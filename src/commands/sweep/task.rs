//! `loci sweep task`: one task, idempotent.

use super::{LOCI_VERSION, Refused, experiment_hash, file_hash};
use anyhow::{Context, Result};
use clap::Args;
use loci_config::LoggingConfig;
use loci_eval::PathSet;
use loci_registry::Shared;
use loci_sweep::Manifest;
use loci_sweep::state::{Claim, read_done, write_failure};
use std::path::PathBuf;
use std::sync::Arc;

/// The files a finished task holds (besides its marker).
pub const TASK_OUTPUTS: [&str; 5] = [
    "paths.csv",
    "steps.csv",
    "summary.json",
    "timing.json",
    "mass_within.svg",
];

/// `loci sweep task SWEEP [--index I]`.
#[derive(Args)]
pub struct TaskArgs {
    /// The sweep folder.
    pub sweep: PathBuf,
    /// The task (default: $SLURM_ARRAY_TASK_ID).
    #[arg(long)]
    pub index: Option<usize>,
}

pub fn run(a: TaskArgs) -> Result<()> {
    let refuse = |m: String| anyhow::Error::new(Refused(m));
    let sweep = a
        .sweep
        .canonicalize()
        .map_err(|e| refuse(format!("{}: {e}", a.sweep.display())))?;
    let manifest = Manifest::load(&sweep, LOCI_VERSION).map_err(|e| refuse(e.to_string()))?;
    let index = match a.index {
        Some(i) => i,
        None => {
            let v = std::env::var("SLURM_ARRAY_TASK_ID").map_err(|_| {
                refuse("no --index and no $SLURM_ARRAY_TASK_ID (not in a Slurm array job)".into())
            })?;
            v.trim()
                .parse()
                .map_err(|_| refuse(format!("$SLURM_ARRAY_TASK_ID is {v:?}, not a task index")))?
        }
    };
    let task = manifest
        .task(&sweep, index)
        .map_err(|e| refuse(e.to_string()))?
        .clone();
    match read_done(&sweep, &task, true) {
        Ok(Some(m)) => {
            eprintln!(
                "{}: already complete ({:.1} s on {}); skipped",
                task.describe(),
                m.seconds,
                m.host
            );
            return Ok(());
        }
        Ok(None) => {}
        Err(e) => eprintln!("{}: redoing it: {e}", task.describe()),
    }
    let experiment = manifest
        .experiment(&task.experiment)
        .ok_or_else(|| {
            refuse(format!(
                "no experiment `{}` in the manifest",
                task.experiment
            ))
        })?
        .clone();
    // Refusals are recorded too, so `status` shows why the task is not done.
    let refused = |m: String| -> anyhow::Error {
        let _ = write_failure(&sweep, &task, &m, 2);
        refuse(m)
    };
    std::env::set_current_dir(&manifest.workdir).map_err(|e| {
        refused(format!(
            "cannot enter the planning directory {}: {e} (tasks need the shared filesystem the sweep was planned on)",
            manifest.workdir.display()
        ))
    })?;
    let loaded = crate::commands::experiment::load_any(&experiment.source)
        .map_err(|e| refused(format!("experiment `{}`: {e:#}", experiment.id)))?;
    let hash = experiment_hash(&loaded.config).map_err(|e| refused(format!("{e:#}")))?;
    if hash != experiment.config_hash {
        return Err(refused(format!(
            "experiment `{}` changed since planning ({} now resolves to configuration hash {hash}, planned {}); plan the changed experiments into a new sweep folder",
            experiment.id,
            experiment.source.display(),
            experiment.config_hash
        )));
    }
    let paths_hash = file_hash(&loaded.config.paths).map_err(|e| refused(format!("{e:#}")))?;
    if paths_hash != experiment.paths_hash {
        return Err(refused(format!(
            "experiment `{}`: its path file {} changed since planning (hash {paths_hash}, planned {})",
            experiment.id,
            loaded.config.paths.display(),
            experiment.paths_hash
        )));
    }
    let claim = Claim::start(&sweep, &task)?;
    eprintln!("{}: running in {}", task.describe(), claim.dir.display());
    let t0 = std::time::Instant::now();
    match run_range(&loaded, &task.paths, &claim.dir) {
        Ok(()) => {
            let done = claim.finish(&TASK_OUTPUTS, t0.elapsed().as_secs_f64())?;
            eprintln!("{}: done → {}", task.describe(), done.display());
            Ok(())
        }
        Err(e) => {
            let msg = format!("{e:#}");
            claim.fail(&msg, 1)?;
            Err(e.context(format!("{} failed", task.describe())))
        }
    }
}

/// Runs the experiment over paths `[start, end)` of its path set into `dir`, without live
/// logging (a task's recording would be one of many; run the experiment itself for that).
fn run_range(
    loaded: &crate::commands::experiment::LoadedExperiment,
    range: &[usize; 2],
    dir: &std::path::Path,
) -> Result<()> {
    let mut config = loaded.config.clone();
    config.output = dir.to_owned();
    config.logging = LoggingConfig::default();
    let map = Arc::new(loci_registry::setup::load_map(&config.map)?);
    let mut set = PathSet::load(&config.paths)?;
    let slice = set
        .paths
        .get(range[0]..range[1])
        .with_context(|| {
            format!(
                "{} has {} paths; the task wants {}..{}",
                config.paths.display(),
                set.paths.len(),
                range[0],
                range[1]
            )
        })?
        .to_vec();
    set.paths = slice;
    loci_run::execute(
        &config,
        &loaded.registry,
        &map,
        &set,
        &Shared::default(),
        None,
        loci_run::RunOrigin {
            script: None,
            provenance: crate::provenance::of(&config, None),
        },
    )?;
    Ok(())
}
