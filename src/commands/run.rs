//! `loci run`: one experiment — a resolved [`ExperimentConfig`], from flags, a Lua script or
//! a JSON configuration — over its path set, to metrics files (the run itself is
//! `loci_run`'s), and `--dry-run`.

use crate::flags::RunFlags;
use anyhow::{Context, Result};
use loci_config::ExperimentConfig;
use loci_eval::PathSet;
use loci_registry::setup::load_map;
use loci_registry::{Registry, Shared};
use loci_run::{Prepared, execute, prepare};
use std::path::Path;
use std::sync::Arc;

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
            None => loci_run::fusion::fusion_rule(r, &weights)?,
        };
        let names: Vec<String> = observers
            .as_ref()
            .map_or_else(Vec::new, loci_eval::Observers::expert_keys);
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

/// Loads the inputs of a resolved configuration, runs it and writes its outputs (and its
/// Rerun recording when its logging asks for one); `script` is the experiment file it came
/// from, if any (for the provenance block).
pub fn run_config(
    config: &ExperimentConfig,
    registry: &Registry,
    script: Option<&Path>,
) -> Result<()> {
    if let Some(rrd) = &config.logging.rerun {
        // The recording is written over whatever is there: never over an input.
        let mut inputs = vec![
            ("map", config.map.as_path()),
            ("paths", config.paths.as_path()),
        ];
        if let Some(s) = script {
            inputs.push(("the experiment", s));
        }
        loci_core::io::refuse_output_over_inputs(rrd, &inputs)?;
    }
    let map = Arc::new(load_map(&config.map)?);
    let set = PathSet::load(&config.paths)?;
    let rec = loci_rerun::Recording::open(&config.logging)?;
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
        loci_run::RunOrigin {
            script,
            provenance: crate::provenance::of(config, script),
        },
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
