//! `loci imagery crop|info`: render one north-up crop of overhead imagery, or describe it.

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use loci_core::{LatLon, LocalFrame, PointM};
use loci_imagery::{Crs, Imagery, ImageryOptions, SampleRange};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum ImageryCommand {
    /// Render the north-up square of side `--side-m` centred at (`--lat`, `--lon`),
    /// axis-aligned in a transverse Mercator frame centred there, `--px` × `--px` pixels,
    /// bilinear; pixels outside the imagery are black. Exit 1 when the centre is outside.
    Crop(CropArgs),
    /// Describe imagery: layout, rasters, CRSs, geographic bounds.
    Info {
        #[command(flatten)]
        imagery: ImageryArgs,
    },
}

/// How imagery is read (shared by `imagery` and `wag embed`).
#[derive(Args, Clone, Debug)]
pub struct ImageryArgs {
    /// A GeoTIFF, a folder of GeoTIFFs (a mosaic, searched recursively), an XYZ tile folder
    /// (`{z}/{x}/{y}.png|jpg`, Web Mercator) or a VIGOR folder (`satellite_<lat>_<lon>.png`).
    #[arg(long)]
    pub imagery: PathBuf,
    /// The CRS of GeoTIFFs whose GeoKeys name none (user-defined), e.g. `EPSG:27700`;
    /// overrides the GeoKeys when given.
    #[arg(long)]
    pub imagery_crs: Option<String>,
    /// How samples wider than 8 bits become 8-bit: `auto` (each file's 0.5–99.5 percentile
    /// stretch), `pLOW:pHIGH` (other percentiles) or `LOW:HIGH` (fixed values, e.g. `0:2047`).
    #[arg(long, default_value = "auto")]
    pub sample_range: String,
    /// XYZ tiles: the zoom level to read [default: the deepest present].
    #[arg(long)]
    pub imagery_zoom: Option<u8>,
    /// Decoded rasters kept in memory, MiB.
    #[arg(long, default_value_t = ImageryOptions::default().cache_mb)]
    pub imagery_cache_mb: usize,
}

impl ImageryArgs {
    /// The validated options.
    pub fn options(&self) -> Result<ImageryOptions> {
        let crs = match &self.imagery_crs {
            Some(t) => Some(Crs::parse(t).map_err(anyhow::Error::msg)?.code()),
            None => None,
        };
        Ok(ImageryOptions {
            crs,
            sample_range: SampleRange::parse(&self.sample_range).map_err(anyhow::Error::msg)?,
            zoom: self.imagery_zoom,
            cache_mb: self.imagery_cache_mb,
            ..ImageryOptions::default()
        })
    }

    /// Opens the imagery.
    pub fn open(&self) -> Result<Imagery> {
        Ok(Imagery::open(&self.imagery, &self.options()?)?)
    }
}

#[derive(Args)]
pub struct CropArgs {
    #[command(flatten)]
    pub imagery: ImageryArgs,
    /// Latitude of the crop centre, degrees.
    #[arg(long, allow_hyphen_values = true)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub lat: f64,
    /// Longitude of the crop centre, degrees.
    #[arg(long, allow_hyphen_values = true)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub lon: f64,
    /// Side of the square, metres.
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub side_m: f64,
    /// Side of the output, pixels.
    #[arg(long)]
    pub px: usize,
    /// Output PNG.
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn run(c: ImageryCommand) -> Result<()> {
    match c {
        ImageryCommand::Info { imagery } => {
            let img = imagery.open()?;
            println!("{}", img.describe());
            Ok(())
        }
        ImageryCommand::Crop(a) => {
            loci_core::io::refuse_output_over_inputs(
                &a.output,
                &[("--imagery", &a.imagery.imagery)],
            )?;
            let centre = LatLon::new(a.lat, a.lon);
            if !centre.is_valid() {
                bail!("--lat {} --lon {} is not a position on Earth", a.lat, a.lon);
            }
            let img = a.imagery.open()?;
            if !img.contains(centre) {
                bail!(
                    "the centre ({}, {}) is outside the imagery {}",
                    a.lat,
                    a.lon,
                    img.describe()
                );
            }
            let frame = LocalFrame::new(centre);
            let crop = img.crop(&frame, PointM::new(0.0, 0.0), a.side_m, a.px)?;
            if let Some(dir) = a.output.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            crop.save_png(&a.output)?;
            eprintln!(
                "wrote {} ({}×{} px, {} m a side, {:.1} % covered)",
                a.output.display(),
                a.px,
                a.px,
                a.side_m,
                100.0 * crop.coverage()
            );
            Ok(())
        }
    }
}
