//! `loci simulate`: the VLM simulator's annotations for every pose of a path set, written
//! in the annotation file format (so they can be inspected, edited and replayed).

use crate::flags::ExtractorArgs;
use anyhow::{Result, bail};
use clap::Args;
use loci_core::annotations::{AnnotationRecord, RecordStatus, StoredAnnotation};
use loci_core::{Extractor, Panorama};
use loci_eval::PathSet;
use loci_extractor_sim::SimulatedExtractor;
use loci_registry::setup::load_map;
use rayon::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Args)]
pub struct SimulateArgs {
    /// Map file.
    #[arg(long)]
    pub map: PathBuf,
    /// Path file.
    #[arg(long)]
    pub paths: PathBuf,
    /// Output annotation file (JSONL).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Side of the square the observer sees, metres (the patch side).
    #[arg(long, default_value_t = loci_core::grid::DEFAULT_PATCH_SIDE_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub patch_side_m: f64,
    /// Simulator options (`--extractor` is ignored: this command always simulates).
    #[command(flatten)]
    pub extractor: ExtractorArgs,
}

pub fn run(args: SimulateArgs) -> Result<()> {
    loci_core::io::refuse_output_over_inputs(
        &args.output,
        &[("--map", &args.map), ("--paths", &args.paths)],
    )?;
    let map = Arc::new(load_map(&args.map)?);
    let set = PathSet::load(&args.paths)?;
    set.check_against(map.frame(), &map.extent_m(), &args.paths)?;
    let sim = SimulatedExtractor::new(
        map.clone(),
        crate::flag_config::simulated_options(&args.extractor)
            .to_sim_options(args.patch_side_m)
            .map_err(anyhow::Error::msg)?,
    )?;
    let records: Vec<AnnotationRecord> = set
        .paths
        .par_iter()
        .flat_map_iter(|p| (0..p.positions_m.len()).map(move |k| (p, k)))
        .map(|(p, k)| {
            let pano = Panorama {
                id: p.panorama_id(k),
                true_position_m: Some(p.position(k)),
                ..Default::default()
            };
            let anns = sim.extract(&pano)?;
            let mut extra = serde_json::Map::new();
            extra.insert(
                "model".into(),
                loci_core::annotations::SIMULATED_MODEL.into(),
            );
            extra.insert("simulator_seed".into(), args.extractor.sim_seed.into());
            Ok(AnnotationRecord {
                panorama_id: pano.id,
                lat_deg: Some(p.latlon_deg[k][0]),
                lon_deg: Some(p.latlon_deg[k][1]),
                status: RecordStatus::Ok,
                annotations: anns.iter().map(StoredAnnotation::from).collect(),
                extra,
            })
        })
        .collect::<Result<_, loci_core::ComponentError>>()?;
    if records.is_empty() {
        bail!("{}: the path set has no poses", args.paths.display());
    }
    let n: usize = records.iter().map(|r| r.annotations.len()).sum();
    loci_core::io::write_atomically(&args.output, |w| {
        for r in &records {
            serde_json::to_writer(&mut *w, r).map_err(std::io::Error::other)?;
            w.write_all(b"\n")?;
        }
        Ok(())
    })
    .map_err(|e| anyhow::anyhow!("{}: {e}", args.output.display()))?;
    eprintln!(
        "wrote {} records ({n} annotations, {:.2} per panorama) to {}",
        records.len(),
        n as f64 / records.len() as f64,
        args.output.display()
    );
    Ok(())
}
