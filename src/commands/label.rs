//! `loci label`: the VLM teacher over an annotation file — Set 1 from each located
//! panorama's annotations, Set 2 from the map bundles of its positive and semi-positive
//! patches — writing correspondence pairs for `loci matcher train`.

use crate::commands::extract::{BackendArgs, write_json_atomically};
use crate::flags::GridArgs;
use anyhow::{Context, Result};
use clap::Args;
use loci_core::{AnnotationSet, LatLon, TagBundle};
use loci_extractor_vlm::client::VlmClient;
use loci_extractor_vlm::label::{self, LabelRecord, LabelTask, MapEntry};
use loci_extractor_vlm::prompt::{Prompt, Stage};
use loci_registry::setup::load_map;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

/// `loci label`.
#[derive(Args, Debug)]
pub struct LabelArgs {
    /// Annotation file (JSONL, e.g. from `loci extract`); records need `lat_deg`/`lon_deg`.
    #[arg(long)]
    pub annotations: PathBuf,
    /// The landmark map (`.lmap`) around the panoramas.
    #[arg(long)]
    pub map: PathBuf,
    #[command(flatten)]
    pub grid: GridArgs,
    #[command(flatten)]
    pub backend: BackendArgs,
    /// A teacher prompt directory (default: the shipped prompts/teacher/v1).
    #[arg(long)]
    pub prompt_dir: Option<PathBuf>,
    /// Retry panoramas whose labelling failed.
    #[arg(long)]
    pub retry_failed: bool,
    /// The pair file to append to (JSONL, the matcher's pair format); one record per
    /// panorama goes to `<file>.log.jsonl`, the totals to `<file>.summary.json`.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// The tasks: every located panorama with annotations, inside the map.
fn tasks(a: &LabelArgs) -> Result<(Vec<LabelTask>, usize, usize)> {
    let map = load_map(&a.map)?;
    let patches = a.grid.patches(&map)?;
    let set = AnnotationSet::read(&a.annotations)?;
    let (mut out, mut unlocated, mut outside) = (Vec::new(), 0, 0);
    let mut latest: BTreeMap<String, &loci_core::annotations::AnnotationRecord> = BTreeMap::new();
    for r in &set.all {
        if r.status == loci_core::annotations::RecordStatus::Ok {
            latest.insert(r.panorama_id.clone(), r);
        }
    }
    for (id, r) in latest {
        let (Some(lat), Some(lon)) = (r.lat_deg, r.lon_deg) else {
            unlocated += 1;
            continue;
        };
        let point = map.frame().to_local(LatLon::new(lat, lon));
        if !map.contains(point) {
            outside += 1;
            continue;
        }
        let (anns, _) = r.pruned_annotations();
        if anns.is_empty() {
            continue;
        }
        // Set 2: distinct bundles of the landmarks in every patch whose footprint contains
        // the panorama (the positive and the semi-positives), in bundle order.
        let mut bundles: BTreeMap<u32, Vec<String>> = BTreeMap::new();
        for p in patches.containing(point) {
            for l in map.landmarks_in(&patches.footprint(p as usize)) {
                let lm = &map.landmarks()[l as usize];
                let osm = bundles.entry(lm.bundle).or_default();
                let s = lm.osm.to_string();
                if !osm.contains(&s) {
                    osm.push(s);
                }
            }
        }
        let set_2: Vec<MapEntry> = bundles
            .into_iter()
            .map(|(b, osm)| MapEntry {
                tags: map.bundles()[b as usize].clone(),
                osm,
            })
            .collect();
        let set_1: Vec<TagBundle> = anns.into_iter().map(|x| x.tags).collect();
        out.push(LabelTask {
            panorama_id: id,
            set_1,
            set_2,
        });
    }
    Ok((out, unlocated, outside))
}

pub fn run(a: LabelArgs) -> Result<()> {
    loci_core::io::refuse_output_over_inputs(
        &a.output,
        &[("--annotations", &a.annotations), ("--map", &a.map)],
    )?;
    let cfg = a.backend.config()?;
    let prompt = match &a.prompt_dir {
        Some(d) => Prompt::load(Stage::Teacher, d)?,
        None => Prompt::teacher(),
    };
    let client = Arc::new(VlmClient::new(cfg.clone())?);
    let (tasks, unlocated, outside) = tasks(&a)?;
    let log = PathBuf::from(format!("{}.log.jsonl", a.output.display()));
    let skip = label::resume_label(
        &a.output,
        &log,
        &cfg.model,
        prompt.version(),
        a.retry_failed,
    )?;
    let todo = tasks
        .iter()
        .filter(|t| !skip.contains(&t.panorama_id))
        .count();
    eprintln!(
        "label: {} panoramas to label ({unlocated} without a position, {outside} outside the map skipped), {} already labelled for {} / {}, {todo} to do",
        tasks.len(),
        tasks.len() - todo,
        cfg.model,
        prompt.version()
    );
    let bar = loci_run::progress::bar(todo as u64, "label");
    let b = bar.clone();
    let progress = Arc::new(move |r: &LabelRecord| {
        if r.status != "done" {
            b.println(format!(
                "failed: {}: {}",
                r.panorama_id,
                r.error.as_deref().unwrap_or("unknown error")
            ));
        }
        b.inc(1);
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let summary = runtime.block_on(label::run_label(
        client,
        Arc::new(prompt.clone()),
        tasks,
        &skip,
        &a.output,
        &log,
        progress,
    ))?;
    bar.finish_and_clear();
    let path = PathBuf::from(format!("{}.summary.json", a.output.display()));
    write_json_atomically(
        &path,
        &serde_json::json!({
            "teacher_model": cfg.model,
            "prompt_version": prompt.version(),
            "this_run": summary,
            "cost": cfg.cost(summary.usage),
        }),
    )?;
    eprintln!(
        "label: {} labelled, {} failed, {} skipped; pairs: {} positive, {} hard negative, {} easy negative → {} (log {})",
        summary.done,
        summary.failed,
        summary.skipped,
        summary.positives,
        summary.hard_negatives,
        summary.easy_negatives,
        a.output.display(),
        log.display()
    );
    Ok(())
}
