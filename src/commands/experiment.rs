//! Experiment files, Lua scripts or JSON configurations: `loci run EXPERIMENT.lua|.json
//! [--dry-run]`, `loci print-config EXPERIMENT [--lua]`, and the loading `loci sweep` shares.
//!
//! Scripts are run (sandboxed), included, merged and parsed strictly by `loci-lua`; a JSON
//! file is what `loci print-config` prints. This module resolves either against the component
//! registry (every `type` a registered component — an error lists the known ones and names
//! the line the key is written on) and hands it to `run_cmd`. Fusion rules written in Lua
//! are `fusion_rule`'s.

use crate::flags::RerunArgs;
use anyhow::{Context, Result};
use clap::Parser;
use loci_config::ExperimentConfig;
use loci_lua::locate;
use loci_registry::Registry;
use std::path::{Path, PathBuf};

/// A loaded experiment: its resolved configuration and the scripts it read.
pub struct LoadedExperiment {
    /// The resolved configuration.
    pub config: ExperimentConfig,
    /// Every script read, in order (the top one first).
    pub sources: Vec<PathBuf>,
    /// The registry it was resolved against (built-ins, `LOCI_PLUGIN_PATH`, its `plugins`).
    pub registry: Registry,
}

/// Loads `path`: runs it, takes out the fusion rule, parses the rest strictly into an
/// [`ExperimentConfig`] and resolves it against the registry.
pub fn load(path: &Path) -> Result<LoadedExperiment> {
    let loci_lua::ParsedExperiment {
        mut config,
        sources,
    } = loci_lua::parse_experiment(path)?;
    let registry = Registry::new(&config.plugins)?;
    registry.resolve_config(&mut config).map_err(|e| {
        let inner = format!("{e:#}");
        anyhow::anyhow!(
            "{}: {inner}{}",
            path.display(),
            locate::unknown_key(&inner, &sources)
        )
    })?;
    Ok(LoadedExperiment {
        config,
        sources,
        registry,
    })
}

/// Loads an experiment file: a Lua script (`.lua`) or a resolved configuration (`.json`,
/// what `loci print-config` prints), resolved again against the registry.
pub fn load_any(path: &Path) -> Result<LoadedExperiment> {
    if path.extension().is_some_and(|e| e == "json") {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut config = ExperimentConfig::from_json(&text, &path.display().to_string())?;
        let registry = Registry::new(&config.plugins)?;
        registry
            .resolve_config(&mut config)
            .with_context(|| path.display().to_string())?;
        return Ok(LoadedExperiment {
            config,
            sources: vec![path.to_owned()],
            registry,
        });
    }
    load(path)
}

/// Whether `arg` names an experiment file (`.lua` or `.json`) rather than a flag.
pub fn is_experiment_file(arg: &std::ffi::OsStr) -> bool {
    Path::new(arg)
        .extension()
        .is_some_and(|e| e == "lua" || e == "json")
}

/// `loci run FILE.lua|FILE.json [--dry-run]`.
#[derive(Parser)]
#[command(
    name = "loci run",
    about = "Run an experiment file (Lua script or JSON configuration)"
)]
pub struct ExperimentArgs {
    /// The experiment: a Lua script or a JSON configuration from `loci print-config`.
    /// Several experiments on the same map and paths run together, in lockstep along each
    /// path, so that one extraction and one scoring per identical expert serve them all;
    /// each writes its own output folder, exactly as it would alone.
    #[arg(required = true, num_args = 1..)]
    pub experiment: Vec<PathBuf>,
    /// Check everything a run needs without running a path: load, include, parse and
    /// resolve the experiment, load the map and the paths and check them against each other,
    /// build the filter, experts and extractor (plugins load), call the fusion rule once.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the resolved configuration (JSON, or `lua`) instead of running.
    #[arg(long, num_args = 0..=1, default_missing_value = "json", value_parser = ["json", "lua"])]
    pub print_config: Option<String>,
    #[command(flatten)]
    pub rerun: RerunArgs,
}

/// Runs (or dry-runs) experiment files: one, or several together.
pub fn run(a: ExperimentArgs) -> Result<()> {
    match a.experiment.as_slice() {
        [one] => run_one(&a, one),
        many if a.print_config.is_some() || a.dry_run => {
            many.iter().try_for_each(|path| run_one(&a, path))
        }
        many => run_together(&a, many),
    }
}

/// Several experiment files run together (`loci_run::execute_together`): they must name the
/// same map, path set and plugins and different output folders, and log no Rerun recording.
fn run_together(a: &ExperimentArgs, paths: &[PathBuf]) -> Result<()> {
    let mut loaded = Vec::with_capacity(paths.len());
    for path in paths {
        let mut e = load_any(path)?;
        a.rerun.apply_to(&mut e.config.logging);
        loaded.push(e);
    }
    let first = &loaded[0].config;
    for (path, e) in paths.iter().zip(&loaded).skip(1) {
        let c = &e.config;
        for (what, differs) in [
            ("map", c.map != first.map),
            ("paths", c.paths != first.paths),
            ("plugins", c.plugins != first.plugins),
        ] {
            if differs {
                anyhow::bail!(
                    "{} and {}: experiments run together need the same `{what}`; run them one at a time",
                    paths[0].display(),
                    path.display()
                );
            }
        }
    }
    for (i, e) in loaded.iter().enumerate() {
        if e.config.logging.rerun.is_some() || e.config.logging.rerun_connect.is_some() {
            anyhow::bail!(
                "{}: a Rerun recording is made by one experiment at a time; run it alone",
                paths[i].display()
            );
        }
        if let Some(j) = (0..i).find(|&j| loaded[j].config.output == e.config.output) {
            anyhow::bail!(
                "{} and {} write to the same output {}",
                paths[j].display(),
                paths[i].display(),
                e.config.output.display()
            );
        }
    }
    let map = std::sync::Arc::new(loci_registry::setup::load_map(&first.map)?);
    let set = loci_eval::PathSet::load(&first.paths)?;
    let items = loaded
        .iter()
        .zip(paths)
        .map(|(e, path)| loci_run::RunItem {
            config: &e.config,
            origin: loci_run::RunOrigin {
                script: Some(path),
                provenance: crate::provenance::of(&e.config, Some(path)),
            },
            rerun: None,
        })
        .collect();
    loci_run::execute_together(
        items,
        &loaded[0].registry,
        &map,
        &set,
        &loci_registry::Shared::default(),
    )?;
    for e in &loaded {
        eprintln!("wrote {}", e.config.output.display());
    }
    Ok(())
}

/// Runs (or dry-runs) one experiment file.
fn run_one(a: &ExperimentArgs, experiment: &Path) -> Result<()> {
    let mut e = load_any(experiment)?;
    a.rerun.apply_to(&mut e.config.logging);
    if let Some(format) = &a.print_config {
        crate::commands::run::print_config(&e.config, format);
        return Ok(());
    }
    if a.dry_run {
        let checked = crate::commands::run::dry_run(&e.config, &e.registry)?;
        eprintln!(
            "{}: ok ({} scripts; {} experts; output {}): {checked}",
            experiment.display(),
            e.sources.len(),
            e.config.experts.len(),
            e.config.output.display()
        );
        return Ok(());
    }
    crate::commands::run::run_config(&e.config, &e.registry, Some(experiment))
}

/// `loci print-config FILE [--lua]`: the resolved configuration as JSON (or as a Lua
/// script).
pub fn print_config(path: &Path, lua: bool) -> Result<()> {
    let e = load_any(path)?;
    crate::commands::run::print_config(&e.config, if lua { "lua" } else { "json" });
    Ok(())
}
