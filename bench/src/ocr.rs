//! `loci bench ocr`: the OCR extractor on one panorama — decoding, the pinhole views (four,
//! and four seam views unless `--no-seam-views`),
//! text detection, orientation, recognition — with the models loaded once beforehand.

use super::median;
use crate::{Result, bail};
use clap::Args;
use loci_extractor_ocr::{OcrExtractor, OcrOptions};

/// `loci bench ocr`: the panorama and repeats of the OCR extractor.
#[derive(Args)]
pub struct OcrBenchArgs {
    /// The equirectangular panorama (JPEG or PNG, 2:1); the default holds eight signs.
    #[arg(long, default_value = "data/city-panorama-signs.png")]
    pub panorama: std::path::PathBuf,
    /// Side of each view, px (0: the extractor's rule, 1024 for panoramas up to 4096 px).
    #[arg(long, default_value_t = 0)]
    pub view_px: u32,
    /// Longer side of the detector's input, px.
    #[arg(long, default_value_t = OcrOptions::default().det_side_px)]
    pub det_side_px: u32,
    /// Lines per recogniser batch.
    #[arg(long, default_value_t = OcrOptions::default().rec_batch_size)]
    pub rec_batch_size: usize,
    /// ONNX Runtime threads per model (0: every core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Untimed warm-up readings.
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
    /// Read only the four views (not the four seam views as well), as `--ocr-no-seam-views`.
    #[arg(long)]
    pub no_seam_views: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(serde::Serialize)]
struct OcrBench {
    panorama: String,
    panorama_px: [u32; 2],
    view_px: u32,
    det_side_px: u32,
    rec_batch_size: usize,
    threads: usize,
    /// Views read: 8 with the seam views, else 4.
    views: usize,
    load_ms: f64,
    decode_ms: f64,
    views_ms: f64,
    det_ms: f64,
    cls_ms: f64,
    rec_ms: f64,
    total_ms: f64,
    lines_read: usize,
    annotations: usize,
    repeats: usize,
}

pub fn run(a: &OcrBenchArgs) -> Result<()> {
    use loci_extractor_vlm::pinhole::Panorama;
    if a.repeats == 0 {
        bail!("--repeats must be >= 1");
    }
    let threads = if a.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        a.threads
    };
    let options = OcrOptions {
        view_px: a.view_px,
        det_side_px: a.det_side_px,
        rec_batch_size: a.rec_batch_size,
        threads,
        seam_views: !a.no_seam_views,
        ..OcrOptions::default()
    };
    let t = std::time::Instant::now();
    let x = OcrExtractor::new(options, &loci_registry::models::models_dir())?;
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let pano = Panorama::open(&a.panorama)?;
    for _ in 0..a.warmup {
        x.read(&pano)?;
    }
    let (mut decode, mut views, mut det, mut cls, mut rec, mut total) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut lines, mut annotations) = (0, 0);
    for _ in 0..a.repeats {
        let t = std::time::Instant::now();
        let p = Panorama::open(&a.panorama)?;
        let d = t.elapsed().as_secs_f64() * 1e3;
        let t = std::time::Instant::now();
        let r = x.read(&p)?;
        let all = t.elapsed().as_secs_f64() * 1e3;
        let (dm, cm, rm) = (
            r.timing.det_s * 1e3,
            r.timing.cls_s * 1e3,
            r.timing.rec_s * 1e3,
        );
        decode.push(d);
        views.push((all - dm - cm - rm).max(0.0));
        det.push(dm);
        cls.push(cm);
        rec.push(rm);
        total.push(d + all);
        lines = r.texts.len();
        annotations = r.annotations.len();
    }
    let size = [pano.image().width(), pano.image().height()];
    let view_px = if a.view_px == 0 {
        loci_extractor_vlm::extract::ViewOptions::default().side_for(&pano)
    } else {
        a.view_px
    };
    let b = OcrBench {
        panorama: a.panorama.display().to_string(),
        panorama_px: size,
        view_px,
        det_side_px: a.det_side_px,
        rec_batch_size: a.rec_batch_size,
        threads,
        views: if a.no_seam_views { 4 } else { 8 },
        load_ms,
        decode_ms: median(&mut decode),
        views_ms: median(&mut views),
        det_ms: median(&mut det),
        cls_ms: median(&mut cls),
        rec_ms: median(&mut rec),
        total_ms: median(&mut total),
        lines_read: lines,
        annotations,
        repeats: a.repeats,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&b)?);
    } else {
        println!(
            "ocr: {} ({}×{} px), {} views of {} px, detector {} px, {} threads: {:.0} ms per panorama (median of {}) — decode {:.0}, views {:.0}, detection {:.0}, orientation {:.0}, recognition {:.0} ms; {} lines read, {} annotations; models loaded once in {:.0} ms",
            b.panorama,
            size[0],
            size[1],
            b.views,
            b.view_px,
            b.det_side_px,
            b.threads,
            b.total_ms,
            b.repeats,
            b.decode_ms,
            b.views_ms,
            b.det_ms,
            b.cls_ms,
            b.rec_ms,
            b.lines_read,
            b.annotations,
            b.load_ms
        );
    }
    Ok(())
}
