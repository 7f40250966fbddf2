//! `loci wag patches|embed|embed-panoramas`: the WAG expert's inputs — the patch order, the
//! patch embeddings of a map's imagery and the panoramas' embeddings, through ONNX encoders.

use crate::commands::imagery::ImageryArgs;
use crate::flags::GridArgs;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use loci_expert_wag::embed::{EmbedRequest, embed_patches};
use loci_expert_wag::encoder::ImageEncoder;
use loci_expert_wag::npy;
use loci_expert_wag::read_picture;
use loci_registry::setup::load_map;
use std::path::{Path, PathBuf};

#[derive(Subcommand)]
pub enum WagCommand {
    /// Write the map's patch centres in patch order (`patch,lat_deg,lon_deg,x_m,y_m`): row i
    /// of the patch-embeddings `.npy` must be the embedding of the overhead crop centred at
    /// row i, `--patch-side-m` a side, north up.
    Patches(PatchesArgs),
    /// Embed every overhead patch of a map with a satellite encoder (ONNX + sidecar
    /// `<model>.onnx.json`): north-up crops of the imagery at the encoder's input size, in
    /// batches, into a `.wag` store keyed by the model's, the imagery's and the patch grid's
    /// hashes. Resumable: rerun the same command after an interruption. `--npy` also writes
    /// float32 `[P, D]` in patch order (NaN rows for patches without imagery) and
    /// `<npy>.csv` (`patch,lat_deg,lon_deg`).
    Embed(Box<EmbedArgs>),
    /// Embed panoramas (equirectangular pictures named `<panorama_id>.png|jpg`) with a
    /// panorama encoder: `.npy` float32 `[N, D]` plus `<npy>.csv` with `panorama_id`.
    EmbedPanoramas(EmbedPanoramasArgs),
    /// Calibrate the simulated image expert (`wag-sim`) out of sample: per candidate peak,
    /// σ_WAG by maximum likelihood on calibration paths (seeds ≥ 1000, which no reported
    /// figure uses) and the image expert's EDC₁₀₀ there; the peak nearest the target wins.
    CalibrateSim(Box<crate::commands::calibrate::CalibrateSimArgs>),
}

#[derive(Args)]
pub struct EmbedArgs {
    #[command(flatten)]
    pub imagery: ImageryArgs,
    /// Map file.
    #[arg(long)]
    pub map: PathBuf,
    /// Satellite encoder: an ONNX file with its sidecar `<model>.onnx.json`
    /// (models/dinov2-vits14/backbone.onnx after `bash models/fetch.sh` is a real pretrained
    /// backbone, not a trained cross-view model).
    #[arg(long)]
    pub model: PathBuf,
    /// Output store (`.wag`); an existing one made with the same inputs is resumed.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write the embeddings as `.npy` (with `<npy>.csv` naming each row's patch).
    #[arg(long)]
    pub npy: Option<PathBuf>,
    /// Embed the covered patches only when the imagery does not cover the whole map (the
    /// others get no image evidence); without it that is an error.
    #[arg(long)]
    pub allow_partial_coverage: bool,
    /// Patches per encoder batch.
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    /// ONNX Runtime intra-op threads [default: all cores]. (1–256)
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=256))]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub grid: GridArgs,
}

#[derive(Args)]
pub struct EmbedPanoramasArgs {
    /// Folder of equirectangular panoramas; each file's stem is its panorama id.
    #[arg(long)]
    pub panoramas: PathBuf,
    /// Panorama encoder: an ONNX file with its sidecar `<model>.onnx.json`.
    #[arg(long)]
    pub model: PathBuf,
    /// Output `.npy` (ids in `<output>.csv`).
    #[arg(short, long)]
    pub output: PathBuf,
    /// ONNX Runtime intra-op threads [default: all cores]. (1–256)
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=256))]
    pub threads: Option<usize>,
}

fn threads(t: Option<usize>) -> usize {
    t.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn create_parent(p: &Path) -> Result<()> {
    if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(())
}

fn embed(a: EmbedArgs) -> Result<()> {
    let inputs = [
        ("--map", a.map.as_path()),
        ("--model", a.model.as_path()),
        ("--imagery", a.imagery.imagery.as_path()),
    ];
    loci_core::io::refuse_output_over_inputs(&a.output, &inputs)?;
    if let Some(npy_path) = &a.npy {
        // `--npy` and the `<npy>.csv` beside it are outputs too: never over an input or the
        // store they are made from.
        let csv = PathBuf::from(format!("{}.csv", npy_path.display()));
        let mut all = inputs.to_vec();
        all.push(("-o (the store)", a.output.as_path()));
        loci_core::io::refuse_output_over_inputs(npy_path, &all)?;
        all.push(("--npy", npy_path.as_path()));
        loci_core::io::refuse_output_over_inputs(&csv, &all)?;
    }
    let map = load_map(&a.map)?;
    let patches = a.grid.patches(&map)?;
    let imagery = a.imagery.open()?;
    let runtime = loci_registry::models::onnx_runtime()?;
    let encoder = ImageEncoder::load(&a.model, &runtime, threads(a.threads))?;
    eprintln!(
        "embedding {} patches of {} m from {} with {} ({}×{} px in, {}-d out)",
        patches.len(),
        patches.side_m(),
        imagery.describe(),
        a.model.display(),
        encoder.sidecar().width_px,
        encoder.sidecar().height_px,
        encoder.dim()
    );
    create_parent(&a.output)?;
    let bar = loci_run::progress::bar(patches.len() as u64, "patches");
    let req = EmbedRequest {
        imagery: &imagery,
        frame: map.frame(),
        patches: &patches,
        encoder: &encoder,
        allow_partial: a.allow_partial_coverage,
        batch: a.batch,
        model_label: a.model.display().to_string(),
    };
    let report = embed_patches(&req, &a.output, &mut |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    if report.damaged_cut > 0 {
        eprintln!(
            "{}: {} rows from row {} failed their checksums (a damaged store) and were embedded again",
            a.output.display(),
            report.damaged_cut,
            report.resumed_from
        );
    }
    eprintln!(
        "wrote {}: {} patches ({} resumed, {} embedded now at {:.1} patches/s, {} without imagery)",
        a.output.display(),
        report.patches,
        report.resumed_from,
        report.embedded,
        report.patches_per_s(),
        report.uncovered
    );
    if let Some(npy_path) = &a.npy {
        let (h, data) = loci_expert_wag::store::read(&a.output)?;
        create_parent(npy_path)?;
        npy::write(
            npy_path,
            &npy::Array2 {
                rows: h.patches,
                dim: h.dim,
                data,
            },
        )?;
        let csv = PathBuf::from(format!("{}.csv", npy_path.display()));
        loci_core::io::write_atomically(&csv, |w| {
            writeln!(w, "patch,lat_deg,lon_deg")?;
            for (i, c) in patches.centres().iter().enumerate() {
                let g = map.frame().to_geo(*c);
                writeln!(w, "{i},{},{}", g.lat_deg, g.lon_deg)?;
            }
            Ok(())
        })
        .with_context(|| format!("cannot write {}", csv.display()))?;
        eprintln!("wrote {} and {}", npy_path.display(), csv.display());
    }
    Ok(())
}

fn embed_panoramas(a: EmbedPanoramasArgs) -> Result<()> {
    loci_core::io::refuse_output_over_inputs(
        &a.output,
        &[("--panoramas", &a.panoramas), ("--model", &a.model)],
    )?;
    // Nothing already in the input folder is written over (a panorama named like the output).
    let csv = PathBuf::from(format!("{}.csv", a.output.display()));
    let folder = a.panoramas.canonicalize().ok();
    for out in [&a.output, &csv] {
        let parent = out
            .parent()
            .map(|p| {
                if p.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    p
                }
            })
            .and_then(|p| p.canonicalize().ok());
        if out.exists() && parent.is_some() && parent == folder {
            anyhow::bail!(
                "{}: the output would replace a file of --panoramas {}; write it elsewhere",
                out.display(),
                a.panoramas.display()
            );
        }
    }
    let runtime = loci_registry::models::onnx_runtime()?;
    let encoder = ImageEncoder::load(&a.model, &runtime, threads(a.threads))?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&a.panoramas)
        .with_context(|| format!("cannot list {}", a.panoramas.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                ["png", "jpg", "jpeg"]
                    .iter()
                    .any(|x| e.eq_ignore_ascii_case(x))
            })
        })
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("no .png/.jpg panoramas in {}", a.panoramas.display());
    }
    let bar = loci_run::progress::bar(files.len() as u64, "panoramas");
    let mut ids = Vec::with_capacity(files.len());
    let mut data = Vec::with_capacity(files.len() * encoder.dim());
    for f in &files {
        let id = f
            .file_stem()
            .and_then(|s| s.to_str())
            .with_context(|| format!("{}: the file name is not UTF-8", f.display()))?
            .to_owned();
        if ids.contains(&id) {
            bail!(
                "{}: panorama id {id:?} appears twice (two files with that stem)",
                f.display()
            );
        }
        let picture = read_picture(f).map_err(anyhow::Error::msg)?;
        data.extend(encoder.encode_picture(&picture)?);
        ids.push(id);
        bar.inc(1);
    }
    bar.finish_and_clear();
    create_parent(&a.output)?;
    npy::write(
        &a.output,
        &npy::Array2 {
            rows: ids.len(),
            dim: encoder.dim(),
            data,
        },
    )?;
    let csv = PathBuf::from(format!("{}.csv", a.output.display()));
    loci_core::io::write_atomically(&csv, |w| {
        writeln!(w, "panorama_id")?;
        for id in &ids {
            writeln!(w, "{id}")?;
        }
        Ok(())
    })
    .with_context(|| format!("cannot write {}", csv.display()))?;
    eprintln!(
        "wrote {} ({} panoramas, {}-d) and {}",
        a.output.display(),
        ids.len(),
        encoder.dim(),
        csv.display()
    );
    Ok(())
}

#[derive(Args)]
pub struct PatchesArgs {
    /// Map file.
    #[arg(long)]
    pub map: PathBuf,
    /// Output CSV.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub grid: GridArgs,
}

pub fn run(c: WagCommand) -> Result<()> {
    match c {
        WagCommand::Embed(a) => embed(*a),
        WagCommand::EmbedPanoramas(a) => embed_panoramas(a),
        WagCommand::CalibrateSim(a) => crate::commands::calibrate::run(*a),
        WagCommand::Patches(a) => {
            loci_core::io::refuse_output_over_inputs(&a.output, &[("--map", &a.map)])?;
            let map = load_map(&a.map)?;
            let patches = a.grid.patches(&map)?;
            if let Some(dir) = a.output.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            loci_core::io::write_atomically(&a.output, |w| {
                writeln!(w, "patch,lat_deg,lon_deg,x_m,y_m")?;
                for (i, c) in patches.centres().iter().enumerate() {
                    let g = map.frame().to_geo(*c);
                    writeln!(w, "{i},{},{},{},{}", g.lat_deg, g.lon_deg, c.x, c.y)?;
                }
                Ok(())
            })
            .with_context(|| format!("cannot write {}", a.output.display()))?;
            eprintln!(
                "wrote {} patch centres ({} m patches) to {}",
                patches.len(),
                patches.side_m(),
                a.output.display()
            );
            Ok(())
        }
    }
}
