//! # loci-imagery
//!
//! Overhead imagery in, north-up square crops out. The WAG image expert embeds one crop per
//! overhead patch; `loci imagery crop` renders one for inspection.
//!
//! Three layouts a user meets are read ([`Imagery::open`]):
//! - **GeoTIFF** files or folders of them (a mosaic): georeferenced by their model
//!   transformation or tie point + pixel scale, in the CRS their GeoKeys name by EPSG code
//!   (or one given with [`ImageryOptions::crs`] for files whose CRS is user-defined).
//! - **XYZ / slippy tiles** (`{z}/{x}/{y}.png|jpg`, Web Mercator, rows counted from the north,
//!   the layout tile downloaders write): the deepest zoom present, or the one asked for.
//! - **VIGOR satellite folders** (`satellite_<lat>_<lon>.png`, 640×640 px at Web Mercator zoom
//!   20, centred on the position in the name): these also define the patch centres
//!   ([`Imagery::vigor_centres`]).
//!
//! Key design decision: every layout becomes the same thing — a list of georeferenced
//! rasters, each an affine pixel grid in some CRS — and a crop is computed the same way for
//! all: each output pixel's centre in the requested local transverse Mercator frame is mapped
//! exactly (frame → WGS84 → the raster's CRS via `proj4rs` → pixel coordinates) on a node grid
//! every [`NODE_STEP_PX`] output pixels and bilinearly between nodes (the mapping is smooth:
//! over a 73 m patch the interpolation error is far below a thousandth of a pixel; a test
//! checks it), then sampled bilinearly from the raster. Where several rasters cover a pixel,
//! the one whose centre is nearest the crop's centre wins; uncovered pixels are black.
//!
//! Rasters are decoded to 8-bit RGB on first use and kept in a least-recently-used cache of
//! bounded size. Single-band imagery is replicated to RGB; samples wider than 8 bits are
//! scaled as [`SampleRange`] documents (by default the 0.5–99.5 percentile stretch of each
//! file).

mod crop;
mod crs;
mod geotiff;
mod open;
mod raster;

pub use crs::Crs;
pub use geotiff::{GeoTiffHeader, read_header};
pub use raster::{Rgb8, SampleRange};

use loci_core::hash::StableHash;
use loci_core::{LatLon, LocalFrame, PointM};
use rstar::primitives::{GeomWithData, Rectangle};
use rstar::{AABB, RTree};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Output pixels between exactly projected nodes of a crop's mapping.
pub const NODE_STEP_PX: usize = 16;
/// Largest crop side, pixels.
pub const MAX_CROP_PX: usize = 8192;
/// Largest crop side, metres.
pub const MAX_CROP_SIDE_M: f64 = 100_000.0;
/// Web Mercator (EPSG:3857) half circumference, metres.
const MERCATOR_HALF_M: f64 = std::f64::consts::PI * 6_378_137.0;
/// Zoom level of VIGOR satellite patches.
pub const VIGOR_ZOOM: u8 = 20;
/// Largest picture (PNG/JPEG tile) side accepted, pixels.
const MAX_PICTURE_SIDE_PX: u32 = 20_000;

/// Errors of reading imagery.
#[derive(Debug, thiserror::Error)]
pub enum ImageryError {
    /// A file or folder cannot be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file that is not usable imagery.
    #[error("{}: {message}", path.display())]
    Bad {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A file whose CRS is not known.
    #[error("{}: unknown CRS: {message}; give it with --imagery-crs EPSG:<code>", path.display())]
    UnknownCrs {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A request that cannot be served (bad crop size, a point outside the imagery).
    #[error("{0}")]
    Request(String),
}

/// A 2-D affine map from continuous pixel coordinates `(u, v)` (u right, v down, the corner of
/// pixel (0, 0) at the origin) to model coordinates: `x = x0 + xu·u + xv·v`,
/// `y = y0 + yu·u + yv·v`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine {
    /// x at (0, 0).
    pub x0: f64,
    /// ∂x/∂u.
    pub xu: f64,
    /// ∂x/∂v.
    pub xv: f64,
    /// y at (0, 0).
    pub y0: f64,
    /// ∂y/∂u.
    pub yu: f64,
    /// ∂y/∂v.
    pub yv: f64,
}

impl Affine {
    /// Applies the map.
    pub fn apply(&self, u: f64, v: f64) -> (f64, f64) {
        (
            self.x0 + self.xu * u + self.xv * v,
            self.y0 + self.yu * u + self.yv * v,
        )
    }

    /// The inverse map; `None` when singular or not finite.
    pub fn inverse(&self) -> Option<Affine> {
        let det = self.xu * self.yv - self.xv * self.yu;
        if !(det.is_finite() && det != 0.0) {
            return None;
        }
        let (a, b, c, d) = (self.yv / det, -self.xv / det, -self.yu / det, self.xu / det);
        let inv = Affine {
            x0: -(a * self.x0 + b * self.y0),
            xu: a,
            xv: b,
            y0: -(c * self.x0 + d * self.y0),
            yu: c,
            yv: d,
        };
        [inv.x0, inv.xu, inv.xv, inv.y0, inv.yu, inv.yv]
            .iter()
            .all(|v| v.is_finite())
            .then_some(inv)
    }

    /// The same map with the pixel origin moved by `(du, dv)` pixels.
    pub fn shifted_pixels(&self, du: f64, dv: f64) -> Affine {
        let (x0, y0) = self.apply(du, dv);
        Affine { x0, y0, ..*self }
    }
}

/// How imagery is read.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageryOptions {
    /// The CRS of GeoTIFFs whose GeoKeys do not name an EPSG code (user-defined CRS); also
    /// overrides the GeoKeys when set.
    pub crs: Option<u16>,
    /// How samples wider than 8 bits become 8-bit.
    pub sample_range: SampleRange,
    /// Decoded rasters kept in memory, MiB.
    pub cache_mb: usize,
    /// Largest raster decoded at once, MiB of 8-bit RGB (bigger files must be tiled).
    pub max_raster_mb: usize,
    /// XYZ tiles: the zoom level to read (default the deepest present).
    pub zoom: Option<u8>,
}

impl Default for ImageryOptions {
    fn default() -> Self {
        ImageryOptions {
            crs: None,
            sample_range: SampleRange::default(),
            cache_mb: 1024,
            max_raster_mb: 1536,
            zoom: None,
        }
    }
}

/// The layout imagery was read in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// GeoTIFF file(s).
    GeoTiff,
    /// XYZ tiles at one zoom level.
    Xyz {
        /// The zoom level read.
        zoom: u8,
    },
    /// A VIGOR satellite folder.
    Vigor,
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Layout::GeoTiff => write!(f, "GeoTIFF"),
            Layout::Xyz { zoom } => write!(f, "XYZ tiles (zoom {zoom})"),
            Layout::Vigor => write!(f, "VIGOR satellite patches"),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Decode {
    GeoTiff,
    Picture,
}

/// One georeferenced raster of a source.
#[derive(Debug)]
struct Item {
    path: PathBuf,
    decode: Decode,
    crs: usize,
    pixel_from_model: Affine,
    width: usize,
    height: usize,
    centre: LatLon,
}

#[derive(Default)]
struct Cache {
    entries: HashMap<usize, (Arc<Rgb8>, u64)>,
    bytes: usize,
    tick: u64,
}

/// Georeferenced overhead imagery (see the crate docs).
pub struct Imagery {
    root: PathBuf,
    layout: Layout,
    crss: Vec<Crs>,
    items: Vec<Item>,
    tree: RTree<GeomWithData<Rectangle<[f64; 2]>, usize>>,
    cache: Mutex<Cache>,
    options: ImageryOptions,
    bounds: [f64; 4],
}

/// A rendered crop.
#[derive(Clone, Debug)]
pub struct Crop {
    /// Side in pixels.
    pub px: usize,
    /// Interleaved RGB, row-major from the north-west corner, `3 · px²` bytes.
    pub rgb: Vec<u8>,
    /// Pixels that some raster covered (the others are black).
    pub covered_px: usize,
}

impl Crop {
    /// Fraction of the crop's pixels covered by imagery.
    pub fn coverage(&self) -> f64 {
        self.covered_px as f64 / (self.px * self.px).max(1) as f64
    }

    /// Writes the crop as a PNG (temporary file, then rename).
    pub fn save_png(&self, path: &Path) -> Result<(), ImageryError> {
        let io = |source| ImageryError::Io {
            path: path.to_owned(),
            source,
        };
        let img = image::RgbImage::from_raw(self.px as u32, self.px as u32, self.rgb.clone())
            .ok_or_else(|| ImageryError::Request("crop buffer size mismatch".into()))?;
        loci_core::io::write_atomically(path, |w| {
            let mut buf = std::io::Cursor::new(Vec::new());
            img.write_to(&mut buf, image::ImageFormat::Png)
                .map_err(std::io::Error::other)?;
            w.write_all(buf.get_ref())
        })
        .map_err(io)
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ImageryError + '_ {
    move |source| ImageryError::Io {
        path: path.to_owned(),
        source,
    }
}

fn bad(path: &Path, message: impl Into<String>) -> ImageryError {
    ImageryError::Bad {
        path: path.to_owned(),
        message: message.into(),
    }
}

fn has_ext(p: &Path, exts: &[&str]) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| exts.iter().any(|x| e.eq_ignore_ascii_case(x)))
}

impl Imagery {
    /// The layout read.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Number of rasters (files or tiles).
    pub fn rasters(&self) -> usize {
        self.items.len()
    }

    /// One line for messages: path, layout, rasters, CRSs and the geographic bounds.
    pub fn describe(&self) -> String {
        format!(
            "{} ({}, {} raster{}, {}; lat {:.6}..{:.6}, lon {:.6}..{:.6})",
            self.root.display(),
            self.layout,
            self.items.len(),
            if self.items.len() == 1 { "" } else { "s" },
            self.crss
                .iter()
                .map(|c| format!("EPSG:{}", c.code()))
                .collect::<Vec<_>>()
                .join(", "),
            self.bounds[1],
            self.bounds[3],
            self.bounds[0],
            self.bounds[2]
        )
    }

    /// The patch centres a VIGOR folder defines (in file-name order); `None` for other layouts.
    pub fn vigor_centres(&self) -> Option<Vec<LatLon>> {
        (self.layout == Layout::Vigor).then(|| self.items.iter().map(|i| i.centre).collect())
    }

    /// Whether some raster covers the point.
    pub fn contains(&self, p: LatLon) -> bool {
        let env = AABB::from_point([p.lon_deg, p.lat_deg]);
        self.tree
            .locate_in_envelope_intersecting(&env)
            .any(|r| self.item_pixel(r.data, p).is_some())
    }

    fn item_pixel(&self, i: usize, p: LatLon) -> Option<(f64, f64)> {
        let item = &self.items[i];
        let (x, y) = self.crss[item.crs].from_wgs84(p).ok()?;
        let (u, v) = item.pixel_from_model.apply(x, y);
        (u >= 0.0 && v >= 0.0 && u < item.width as f64 && v < item.height as f64).then_some((u, v))
    }

    /// Fraction of a `k × k` grid of points over the square footprint that some raster
    /// covers, without decoding pixels.
    pub fn coverage(&self, frame: &LocalFrame, centre_m: PointM, side_m: f64, k: usize) -> f64 {
        let k = k.max(1);
        let mut inside = 0usize;
        for a in 0..k {
            for b in 0..k {
                let fx = (b as f64 + 0.5) / k as f64 - 0.5;
                let fy = 0.5 - (a as f64 + 0.5) / k as f64;
                let p = frame.to_geo(PointM::new(
                    centre_m.x + fx * side_m,
                    centre_m.y + fy * side_m,
                ));
                if self.contains(p) {
                    inside += 1;
                }
            }
        }
        inside as f64 / (k * k) as f64
    }

    /// Exact source pixel coordinates of a crop's pixel centres in raster `i` (for tests of
    /// the node interpolation).
    #[doc(hidden)]
    pub fn exact_pixel_of(&self, i: usize, p: LatLon) -> Option<(f64, f64)> {
        let item = self.items.get(i)?;
        let (x, y) = self.crss[item.crs].from_wgs84(p).ok()?;
        Some(item.pixel_from_model.apply(x, y))
    }

    /// A hash of the imagery's content: the layout, the options that change pixels, and every
    /// raster's relative path and bytes. Reads every file once.
    pub fn content_hash(&self) -> Result<u64, ImageryError> {
        let mut h = StableHash::new();
        h.part(self.layout.to_string().as_bytes());
        h.part(format!("{:?}|{:?}", self.options.crs, self.options.sample_range).as_bytes());
        for item in &self.items {
            let rel = item.path.strip_prefix(&self.root).unwrap_or(&item.path);
            h.part(rel.to_string_lossy().as_bytes());
            let bytes = std::fs::read(&item.path).map_err(io_err(&item.path))?;
            h.part(&bytes);
        }
        Ok(h.finish())
    }
}

#[cfg(test)]
use crop::{interpolate, node_positions, segment};

#[cfg(test)]
mod tests;
