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

mod crs;
mod geotiff;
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

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, ImageryError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io_err(dir))? {
        out.push(e.map_err(io_err(dir))?.path());
    }
    out.sort();
    Ok(out)
}

fn walk_tiffs(dir: &Path, out: &mut Vec<PathBuf>, depth: usize) -> Result<(), ImageryError> {
    for p in sorted_entries(dir)? {
        if p.is_dir() && depth < 8 {
            walk_tiffs(&p, out, depth + 1)?;
        } else if has_ext(&p, &["tif", "tiff"]) {
            out.push(p);
        }
    }
    Ok(())
}

fn numeric_name(p: &Path) -> Option<u32> {
    p.file_stem()?.to_str()?.parse().ok()
}

impl Imagery {
    /// Opens imagery at `path`: a GeoTIFF file, a folder of GeoTIFFs (searched recursively),
    /// an XYZ tile folder or a VIGOR satellite folder (recognised in that order of evidence:
    /// `satellite_*` pictures, numeric zoom folders, `.tif` files). Reads headers only.
    pub fn open(path: &Path, options: &ImageryOptions) -> Result<Imagery, ImageryError> {
        options
            .sample_range
            .validate()
            .map_err(ImageryError::Request)?;
        let meta = std::fs::metadata(path).map_err(io_err(path))?;
        let mut crss = CrsTable::default();
        let mut items = Vec::new();
        let layout;
        if meta.is_file() {
            layout = Layout::GeoTiff;
            items.push(geotiff_item(path, options, &mut crss)?);
        } else {
            let entries = sorted_entries(path)?;
            let vigor: Vec<&PathBuf> = entries
                .iter()
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .and_then(loci_core::grid::parse_vigor_satellite_name)
                        .is_some()
                })
                .collect();
            let zooms: Vec<(u32, &PathBuf)> = entries
                .iter()
                .filter(|p| p.is_dir())
                .filter_map(|p| numeric_name(p).filter(|z| *z <= 30).map(|z| (z, p)))
                .collect();
            if !vigor.is_empty() {
                layout = Layout::Vigor;
                let merc = crss.index(3857, path)?;
                let res_m = 2.0 * MERCATOR_HALF_M / (256.0 * f64::from(1u32 << VIGOR_ZOOM));
                for p in vigor {
                    let centre = p
                        .file_name()
                        .and_then(|n| n.to_str())
                        .and_then(loci_core::grid::parse_vigor_satellite_name)
                        .ok_or_else(|| bad(p, "not a VIGOR satellite name"))?;
                    let (w, h) = image::image_dimensions(p)
                        .map_err(|e| bad(p, format!("not a readable picture: {e}")))?;
                    check_picture_side(p, w, h)?;
                    let (cx, cy) = crss.get(merc).from_wgs84(centre).map_err(|m| bad(p, m))?;
                    let model_from_pixel = Affine {
                        x0: cx - f64::from(w) / 2.0 * res_m,
                        xu: res_m,
                        xv: 0.0,
                        y0: cy + f64::from(h) / 2.0 * res_m,
                        yu: 0.0,
                        yv: -res_m,
                    };
                    items.push(picture_item(p, merc, model_from_pixel, w, h, centre)?);
                }
            } else if !zooms.is_empty() {
                let zoom = match options.zoom {
                    Some(z) => u32::from(z),
                    None => zooms.iter().map(|(z, _)| *z).max().unwrap_or(0),
                };
                let dir = zooms
                    .iter()
                    .find(|(z, _)| *z == zoom)
                    .map(|(_, d)| (*d).clone())
                    .ok_or_else(|| {
                        bad(
                            path,
                            format!(
                                "no zoom level {zoom} in this tile folder (present: {})",
                                zooms
                                    .iter()
                                    .map(|(z, _)| z.to_string())
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            ),
                        )
                    })?;
                layout = Layout::Xyz { zoom: zoom as u8 };
                let merc = crss.index(3857, path)?;
                let n = f64::from(1u32 << zoom);
                let tile_m = 2.0 * MERCATOR_HALF_M / n;
                let mut size: Option<(u32, u32)> = None;
                for xdir in sorted_entries(&dir)?.into_iter().filter(|p| p.is_dir()) {
                    let Some(x) = numeric_name(&xdir) else {
                        continue;
                    };
                    for tile in sorted_entries(&xdir)? {
                        if !has_ext(&tile, &["png", "jpg", "jpeg"]) {
                            continue;
                        }
                        let Some(y) = numeric_name(&tile) else {
                            continue;
                        };
                        if f64::from(x) >= n || f64::from(y) >= n {
                            return Err(bad(
                                &tile,
                                format!("tile {zoom}/{x}/{y} does not exist at zoom {zoom}"),
                            ));
                        }
                        let (w, h) = match size {
                            Some(s) => s,
                            None => {
                                let s = image::image_dimensions(&tile).map_err(|e| {
                                    bad(&tile, format!("not a readable picture: {e}"))
                                })?;
                                check_picture_side(&tile, s.0, s.1)?;
                                size = Some(s);
                                s
                            }
                        };
                        let x0 = -MERCATOR_HALF_M + f64::from(x) * tile_m;
                        let y0 = MERCATOR_HALF_M - f64::from(y) * tile_m;
                        let model_from_pixel = Affine {
                            x0,
                            xu: tile_m / f64::from(w),
                            xv: 0.0,
                            y0,
                            yu: 0.0,
                            yv: -tile_m / f64::from(h),
                        };
                        let (cx, cy) =
                            model_from_pixel.apply(f64::from(w) / 2.0, f64::from(h) / 2.0);
                        let centre = crss.get(merc).to_wgs84(cx, cy).map_err(|m| bad(&tile, m))?;
                        items.push(picture_item(&tile, merc, model_from_pixel, w, h, centre)?);
                    }
                }
            } else {
                layout = Layout::GeoTiff;
                let mut tiffs = Vec::new();
                walk_tiffs(path, &mut tiffs, 0)?;
                for t in &tiffs {
                    items.push(geotiff_item(t, options, &mut crss)?);
                }
            }
        }
        if items.is_empty() {
            return Err(bad(
                path,
                "no imagery found: expected a GeoTIFF file, a folder of .tif files, an XYZ tile folder ({z}/{x}/{y}.png|jpg) or a VIGOR folder (satellite_<lat>_<lon>.png)",
            ));
        }
        let mut rects = Vec::with_capacity(items.len());
        let mut bounds = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for (i, item) in items.iter().enumerate() {
            let b = item_bounds(item, crss.get(item.crs))?;
            bounds = [
                bounds[0].min(b[0]),
                bounds[1].min(b[1]),
                bounds[2].max(b[2]),
                bounds[3].max(b[3]),
            ];
            rects.push(GeomWithData::new(
                Rectangle::from_corners([b[0], b[1]], [b[2], b[3]]),
                i,
            ));
        }
        Ok(Imagery {
            root: path.to_owned(),
            layout,
            crss: crss.0,
            items,
            tree: RTree::bulk_load(rects),
            cache: Mutex::new(Cache::default()),
            options: options.clone(),
            bounds,
        })
    }

    /// The layout read.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Number of rasters (files or tiles).
    pub fn rasters(&self) -> usize {
        self.items.len()
    }

    /// The EPSG codes of the rasters' CRSs.
    pub fn crs_codes(&self) -> Vec<u16> {
        self.crss.iter().map(Crs::code).collect()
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

    /// Renders the north-up square of side `side_m` metres centred at `centre_m` in `frame`,
    /// axis-aligned in that frame, `px × px` pixels (see the crate docs for how).
    pub fn crop(
        &self,
        frame: &LocalFrame,
        centre_m: PointM,
        side_m: f64,
        px: usize,
    ) -> Result<Crop, ImageryError> {
        if !(1..=MAX_CROP_PX).contains(&px) {
            return Err(ImageryError::Request(format!(
                "crop size {px} px is outside 1..={MAX_CROP_PX}"
            )));
        }
        if !(side_m.is_finite() && side_m > 0.0 && side_m <= MAX_CROP_SIDE_M) {
            return Err(ImageryError::Request(format!(
                "crop side {side_m} m is outside (0, {MAX_CROP_SIDE_M}]"
            )));
        }
        let pixel_m = side_m / px as f64;
        let local = |a: f64, b: f64| {
            PointM::new(
                centre_m.x - side_m / 2.0 + (b + 0.5) * pixel_m,
                centre_m.y + side_m / 2.0 - (a + 0.5) * pixel_m,
            )
        };
        // Candidate rasters: those whose bounds meet the crop's, nearest centre first.
        let corners: Vec<LatLon> = [
            (-0.5, -0.5),
            (-0.5, px as f64 - 0.5),
            (px as f64 - 0.5, -0.5),
            (px as f64 - 0.5, px as f64 - 0.5),
        ]
        .iter()
        .map(|&(a, b)| frame.to_geo(local(a, b)))
        .collect();
        let lo = [
            corners
                .iter()
                .map(|c| c.lon_deg)
                .fold(f64::INFINITY, f64::min),
            corners
                .iter()
                .map(|c| c.lat_deg)
                .fold(f64::INFINITY, f64::min),
        ];
        let hi = [
            corners
                .iter()
                .map(|c| c.lon_deg)
                .fold(f64::NEG_INFINITY, f64::max),
            corners
                .iter()
                .map(|c| c.lat_deg)
                .fold(f64::NEG_INFINITY, f64::max),
        ];
        let centre_geo = frame.to_geo(centre_m);
        let coslat = centre_geo.lat_deg.to_radians().cos();
        let mut candidates: Vec<(f64, usize)> = self
            .tree
            .locate_in_envelope_intersecting(&AABB::from_corners(lo, hi))
            .map(|r| {
                let c = self.items[r.data].centre;
                let d = ((c.lon_deg - centre_geo.lon_deg) * coslat).powi(2)
                    + (c.lat_deg - centre_geo.lat_deg).powi(2);
                (d, r.data)
            })
            .collect();
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));

        let nodes = node_positions(px);
        let mut filled = vec![false; px * px];
        let mut acc = vec![0.0f32; 3 * px * px];
        let mut covered = 0usize;
        let mut node_uv = vec![(f64::NAN, f64::NAN); nodes.len() * nodes.len()];
        for (_, i) in candidates {
            if covered == px * px {
                break;
            }
            let item = &self.items[i];
            let crs = &self.crss[item.crs];
            for (na, &a) in nodes.iter().enumerate() {
                for (nb, &b) in nodes.iter().enumerate() {
                    let g = frame.to_geo(local(a as f64, b as f64));
                    node_uv[na * nodes.len() + nb] = match crs.from_wgs84(g) {
                        Ok((x, y)) => item.pixel_from_model.apply(x, y),
                        Err(_) => (f64::NAN, f64::NAN),
                    };
                }
            }
            let (umin, umax, vmin, vmax) = node_uv.iter().fold(
                (
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                ),
                |(a, b, c, d), &(u, v)| (a.min(u), b.max(u), c.min(v), d.max(v)),
            );
            let margin = NODE_STEP_PX as f64;
            if umax < -margin
                || vmax < -margin
                || umin > item.width as f64 + margin
                || vmin > item.height as f64 + margin
            {
                continue;
            }
            let raster = self.raster(i)?;
            if raster.width() != item.width || raster.height() != item.height {
                return Err(bad(
                    &item.path,
                    format!(
                        "is {}×{} px, but the layout says {}×{} (tiles of one zoom level must share a size)",
                        raster.width(),
                        raster.height(),
                        item.width,
                        item.height
                    ),
                ));
            }
            for a in 0..px {
                let (ka, ta) = segment(&nodes, a);
                for b in 0..px {
                    let idx = a * px + b;
                    if filled[idx] {
                        continue;
                    }
                    let (kb, tb) = segment(&nodes, b);
                    let (u, v) = interpolate(&node_uv, nodes.len(), ka, ta, kb, tb);
                    if let Some(rgb) = raster.sample(u, v) {
                        acc[3 * idx..3 * idx + 3].copy_from_slice(&rgb);
                        filled[idx] = true;
                        covered += 1;
                    }
                }
            }
        }
        let rgb = acc
            .iter()
            .map(|v| v.round().clamp(0.0, 255.0) as u8)
            .collect();
        Ok(Crop {
            px,
            rgb,
            covered_px: covered,
        })
    }

    /// Exact source pixel coordinates of a crop's pixel centres in raster `i` (for tests of
    /// the node interpolation).
    #[doc(hidden)]
    pub fn exact_pixel_of(&self, i: usize, p: LatLon) -> Option<(f64, f64)> {
        let item = self.items.get(i)?;
        let (x, y) = self.crss[item.crs].from_wgs84(p).ok()?;
        Some(item.pixel_from_model.apply(x, y))
    }

    /// The decoded raster `i`, from the cache or decoded now.
    fn raster(&self, i: usize) -> Result<Arc<Rgb8>, ImageryError> {
        {
            let mut cache = self
                .cache
                .lock()
                .map_err(|_| ImageryError::Request("imagery cache poisoned".into()))?;
            cache.tick += 1;
            let tick = cache.tick;
            if let Some(e) = cache.entries.get_mut(&i) {
                e.1 = tick;
                return Ok(e.0.clone());
            }
        }
        let item = &self.items[i];
        let max_bytes = self.options.max_raster_mb.saturating_mul(1 << 20);
        let raster = Arc::new(match item.decode {
            Decode::GeoTiff => geotiff::decode(&item.path, &self.options.sample_range, max_bytes)?,
            Decode::Picture => decode_picture(&item.path, max_bytes)?,
        });
        let mut cache = self
            .cache
            .lock()
            .map_err(|_| ImageryError::Request("imagery cache poisoned".into()))?;
        let budget = self.options.cache_mb.saturating_mul(1 << 20);
        cache.tick += 1;
        let tick = cache.tick;
        if cache.entries.insert(i, (raster.clone(), tick)).is_none() {
            cache.bytes += raster.bytes();
        }
        while cache.bytes > budget && cache.entries.len() > 1 {
            let Some(oldest) = cache
                .entries
                .iter()
                .filter(|(k, _)| **k != i)
                .min_by_key(|(_, (_, t))| *t)
                .map(|(k, _)| *k)
            else {
                break;
            };
            if let Some((r, _)) = cache.entries.remove(&oldest) {
                cache.bytes -= r.bytes();
            }
        }
        Ok(raster)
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

fn check_picture_side(p: &Path, w: u32, h: u32) -> Result<(), ImageryError> {
    if w == 0 || h == 0 || w > MAX_PICTURE_SIDE_PX || h > MAX_PICTURE_SIDE_PX {
        return Err(bad(
            p,
            format!("{w}×{h} px is not a tile size (1..={MAX_PICTURE_SIDE_PX} px a side)"),
        ));
    }
    Ok(())
}

fn picture_item(
    p: &Path,
    crs: usize,
    model_from_pixel: Affine,
    w: u32,
    h: u32,
    centre: LatLon,
) -> Result<Item, ImageryError> {
    Ok(Item {
        path: p.to_owned(),
        decode: Decode::Picture,
        crs,
        pixel_from_model: model_from_pixel
            .inverse()
            .ok_or_else(|| bad(p, "degenerate georeferencing"))?,
        width: w as usize,
        height: h as usize,
        centre,
    })
}

/// The distinct CRSs of a source's rasters, each built once.
#[derive(Default)]
struct CrsTable(Vec<Crs>);

impl CrsTable {
    /// The index of EPSG `code`, built on first use; an unknown code names `file`.
    fn index(&mut self, code: u16, file: &Path) -> Result<usize, ImageryError> {
        if let Some(i) = self.0.iter().position(|c| c.code() == code) {
            return Ok(i);
        }
        let c = Crs::epsg(code).map_err(|message| ImageryError::UnknownCrs {
            path: file.to_owned(),
            message,
        })?;
        self.0.push(c);
        Ok(self.0.len() - 1)
    }

    /// CRS `i` (an index [`CrsTable::index`] returned).
    fn get(&self, i: usize) -> &Crs {
        &self.0[i]
    }
}

fn geotiff_item(
    path: &Path,
    options: &ImageryOptions,
    crss: &mut CrsTable,
) -> Result<Item, ImageryError> {
    if !has_ext(path, &["tif", "tiff"]) {
        return Err(bad(
            path,
            "not a GeoTIFF (.tif/.tiff); pass a GeoTIFF, or a folder of GeoTIFFs, XYZ tiles or VIGOR patches",
        ));
    }
    let header = geotiff::read_header(path)?;
    let code = match (options.crs, header.epsg) {
        (Some(c), _) | (None, Some(c)) => c,
        (None, None) => {
            return Err(ImageryError::UnknownCrs {
                path: path.to_owned(),
                message: header.epsg_missing.unwrap_or_else(|| "no EPSG code".into()),
            });
        }
    };
    let crs = crss.index(code, path)?;
    let pixel_from_model = header
        .model_from_pixel
        .inverse()
        .ok_or_else(|| bad(path, "degenerate georeferencing"))?;
    let (cx, cy) = header
        .model_from_pixel
        .apply(header.width as f64 / 2.0, header.height as f64 / 2.0);
    let centre = crss.get(crs).to_wgs84(cx, cy).map_err(|m| bad(path, m))?;
    Ok(Item {
        path: path.to_owned(),
        decode: Decode::GeoTiff,
        crs,
        pixel_from_model,
        width: header.width,
        height: header.height,
        centre,
    })
}

/// The item's geographic bounds `[lon_min, lat_min, lon_max, lat_max]`, from its border
/// sampled every eighth of a side (plus a small margin for the curvature between samples).
fn item_bounds(item: &Item, crs: &Crs) -> Result<[f64; 4], ImageryError> {
    let model_from_pixel = item
        .pixel_from_model
        .inverse()
        .ok_or_else(|| bad(&item.path, "degenerate georeferencing"))?;
    let (w, h) = (item.width as f64, item.height as f64);
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for k in 0..=8 {
        let t = f64::from(k) / 8.0;
        for (u, v) in [(t * w, 0.0), (t * w, h), (0.0, t * h), (w, t * h)] {
            let (x, y) = model_from_pixel.apply(u, v);
            let g = crs
                .to_wgs84(x, y)
                .map_err(|m| bad(&item.path, format!("lies outside its CRS's domain: {m}")))?;
            b = [
                b[0].min(g.lon_deg),
                b[1].min(g.lat_deg),
                b[2].max(g.lon_deg),
                b[3].max(g.lat_deg),
            ];
        }
    }
    let mx = (b[2] - b[0]) * 0.01;
    let my = (b[3] - b[1]) * 0.01;
    Ok([b[0] - mx, b[1] - my, b[2] + mx, b[3] + my])
}

fn decode_picture(path: &Path, max_bytes: usize) -> Result<Rgb8, ImageryError> {
    let mut reader = image::ImageReader::open(path)
        .map_err(io_err(path))?
        .with_guessed_format()
        .map_err(io_err(path))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_PICTURE_SIDE_PX);
    limits.max_image_height = Some(MAX_PICTURE_SIDE_PX);
    limits.max_alloc = Some(max_bytes as u64);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| bad(path, format!("cannot decode: {e}")))?
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Rgb8::new(w, h, img.into_raw()).ok_or_else(|| bad(path, "empty picture"))
}

/// Output-pixel positions of the exactly projected nodes: every [`NODE_STEP_PX`] and the last.
fn node_positions(px: usize) -> Vec<usize> {
    let mut nodes: Vec<usize> = (0..px).step_by(NODE_STEP_PX).collect();
    if nodes.last() != Some(&(px - 1)) {
        nodes.push(px - 1);
    }
    nodes
}

/// The node segment containing output pixel `j` and the position within it.
fn segment(nodes: &[usize], j: usize) -> (usize, f64) {
    if nodes.len() == 1 {
        return (0, 0.0);
    }
    let k = (j / NODE_STEP_PX).min(nodes.len() - 2);
    let (a, b) = (nodes[k], nodes[k + 1]);
    (k, (j - a) as f64 / (b - a) as f64)
}

fn interpolate(uv: &[(f64, f64)], n: usize, ka: usize, ta: f64, kb: usize, tb: f64) -> (f64, f64) {
    if n == 1 {
        return uv[0];
    }
    let at = |a: usize, b: usize| uv[a * n + b];
    let (p00, p01, p10, p11) = (
        at(ka, kb),
        at(ka, kb + 1),
        at(ka + 1, kb),
        at(ka + 1, kb + 1),
    );
    let lerp = |x: f64, y: f64, t: f64| x + (y - x) * t;
    let u = lerp(lerp(p00.0, p01.0, tb), lerp(p10.0, p11.0, tb), ta);
    let v = lerp(lerp(p00.1, p01.1, tb), lerp(p10.1, p11.1, tb), ta);
    (u, v)
}

#[cfg(test)]
mod tests;
