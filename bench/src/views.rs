//! `loci bench views`: decoding a panorama, the four pinhole views and their JPEG encoding.

use super::median;
use crate::{Result, bail};
use clap::Args;

/// `loci bench views`: the panorama and repeats of the extraction input.
#[derive(Args)]
pub struct ViewsBenchArgs {
    /// The equirectangular panorama (JPEG or PNG, 2:1).
    #[arg(long, default_value = "data/city-panorama.png")]
    pub panorama: std::path::PathBuf,
    /// Side of each view, px.
    #[arg(long, default_value_t = loci_extractor_vlm::pinhole::DEFAULT_VIEW_PX)]
    pub view_px: u32,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(serde::Serialize)]
struct ViewsBench {
    panorama: String,
    panorama_px: [u32; 2],
    view_px: u32,
    decode_ms: f64,
    render_four_views_ms: f64,
    jpeg_encode_ms: f64,
    jpeg_bytes: usize,
}

pub fn run(a: &ViewsBenchArgs) -> Result<()> {
    use loci_extractor_vlm::extract::{ViewOptions, encode_views};
    use loci_extractor_vlm::pinhole::Panorama;
    if a.repeats == 0 {
        bail!("--repeats must be >= 1");
    }
    let (mut decode, mut render, mut total, mut bytes) = (vec![], vec![], vec![], 0);
    let mut size = [0, 0];
    for _ in 0..a.repeats {
        let t = std::time::Instant::now();
        let pano = Panorama::open(&a.panorama)?;
        decode.push(t.elapsed().as_secs_f64() * 1e3);
        size = [pano.image().width(), pano.image().height()];
        let t = std::time::Instant::now();
        let views = pano.four_views(a.view_px)?;
        render.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(&views);
        let t = std::time::Instant::now();
        let enc = encode_views(
            &pano,
            &ViewOptions {
                side_px: Some(a.view_px),
                ..ViewOptions::default()
            },
        )?;
        total.push(t.elapsed().as_secs_f64() * 1e3);
        bytes = enc.iter().map(|e| e.bytes.len()).sum();
    }
    let (d, r, t) = (median(&mut decode), median(&mut render), median(&mut total));
    let b = ViewsBench {
        panorama: a.panorama.display().to_string(),
        panorama_px: size,
        view_px: a.view_px,
        decode_ms: d,
        render_four_views_ms: r,
        jpeg_encode_ms: (t - r).max(0.0),
        jpeg_bytes: bytes,
    };
    if a.json {
        println!("{}", serde_json::to_string(&b)?);
    } else {
        println!(
            "{} ({}×{} px) → 4 views of {} px: decode {d:.1} ms, render {r:.1} ms, JPEG {:.1} ms ({} KB for the four)",
            b.panorama,
            size[0],
            size[1],
            a.view_px,
            b.jpeg_encode_ms,
            bytes / 1024
        );
    }
    Ok(())
}
