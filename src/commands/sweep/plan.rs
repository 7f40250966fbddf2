//! `loci sweep plan`.

use super::{LOCI_VERSION, experiment_hash, file_hash};
use anyhow::{Context, Result, bail};
use clap::Args;
use loci_eval::PathSet;
use loci_sweep::manifest::{MANIFEST_FILE, experiment_ids};
use loci_sweep::{Manifest, PlannedExperiment};
use std::path::PathBuf;

/// `loci sweep plan EXPERIMENTS… -o SWEEP [--paths-per-task K]`.
#[derive(Args)]
pub struct PlanArgs {
    /// Experiment files (Lua scripts or JSON configurations), resolved as `loci run` does.
    /// Each gets an id from its file name (`<folder>-<stem>` where stems collide).
    #[arg(required = true)]
    pub experiments: Vec<PathBuf>,
    /// The sweep folder to create (a folder planned for the same experiments is reused; one
    /// planned for others is refused).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// Paths per task; each experiment's path set is cut into contiguous ranges of this many.
    #[arg(long, default_value_t = 10)]
    pub paths_per_task: usize,
}

pub fn run(a: PlanArgs) -> Result<()> {
    let ids = experiment_ids(&a.experiments)?;
    let mut planned = Vec::with_capacity(a.experiments.len());
    for (file, id) in a.experiments.iter().zip(ids) {
        let e = crate::commands::experiment::load_any(file)?;
        loci_core::io::refuse_output_over_inputs(
            &a.output,
            &[
                ("an experiment", file.as_path()),
                ("its map", &e.config.map),
                ("its paths", &e.config.paths),
            ],
        )?;
        let source = file
            .canonicalize()
            .with_context(|| format!("cannot resolve {}", file.display()))?;
        let set = PathSet::load(&e.config.paths)
            .with_context(|| format!("experiment `{id}` ({})", file.display()))?;
        planned.push(PlannedExperiment {
            id,
            name: e.config.name.clone(),
            source,
            config_json: e.config.to_json_pretty(),
            config_hash: experiment_hash(&e.config)?,
            paths_file: e.config.paths.clone(),
            paths_hash: file_hash(&e.config.paths)?,
            path_count: set.paths.len(),
        });
    }
    let workdir = std::env::current_dir().context("the working directory")?;
    let manifest = Manifest::plan(&planned, a.paths_per_task, workdir, LOCI_VERSION)?;
    let sweep = &a.output;
    if sweep.join(MANIFEST_FILE).exists() {
        let old = Manifest::load(sweep, LOCI_VERSION)?;
        let d = old.differences(&manifest);
        if !d.is_empty() {
            return Err(loci_sweep::SweepError::PlannedDifferently {
                path: sweep.clone(),
                differences: d.join("; "),
            }
            .into());
        }
        eprintln!(
            "{} is already planned for these experiments ({} tasks); nothing changed",
            sweep.display(),
            old.tasks.len()
        );
        return Ok(());
    }
    if sweep.exists()
        && std::fs::read_dir(sweep)
            .with_context(|| format!("reading {}", sweep.display()))?
            .next()
            .is_some()
    {
        bail!(
            "{} exists, is not empty and holds no sweep manifest; plan into a new folder",
            sweep.display()
        );
    }
    std::fs::create_dir_all(sweep).with_context(|| format!("creating {}", sweep.display()))?;
    manifest.save(sweep, &planned)?;
    println!("experiment\tpaths\ttasks\tconfig_hash");
    for e in &manifest.experiments {
        let n = manifest
            .tasks
            .iter()
            .filter(|t| t.experiment == e.id)
            .count();
        println!("{}\t{}\t{n}\t{}", e.id, e.path_count, e.config_hash);
    }
    eprintln!(
        "planned {} tasks ({} experiments, {} paths per task) in {}\n  next: loci sweep submit {} --slurm [--partition P --time HH:MM:SS]   or   --local --jobs J",
        manifest.tasks.len(),
        manifest.experiments.len(),
        a.paths_per_task,
        sweep.display(),
        sweep.display()
    );
    Ok(())
}
