//! Equirectangular panorama → square pinhole views.
//!
//! # Conventions
//! - The panorama is north-aligned with **north at the image centre** (the VIGOR layout):
//!   column `u` (pixel centres at `u + 0.5`) looks at azimuth
//!   `φ = 360° · ((u + 0.5) / W − 0.5)`, clockwise from north (east is +90°, to the right of
//!   the centre); row `v` looks at elevation `θ = 90° − 180° · (v + 0.5) / H` (the top row is
//!   the zenith). The image must be 2:1.
//! - A view at **yaw ψ** (degrees clockwise from north) looks horizontally at azimuth ψ; its
//!   pixel `(i, j)` of an `N × N` view with field of view `f` has image-plane coordinates
//!   `x = (2 (i + 0.5) / N − 1) · tan(f/2)` (right) and `y = (1 − 2 (j + 0.5) / N) · tan(f/2)`
//!   (up), i.e. the ray `forward + x · right + y · up`. World vertical lines are columns, and
//!   the four 90° views at yaw 0°, 90°, 180°, 270° tile the horizon: the right edge of one is
//!   the left edge of the next.
//! - Sampling is bilinear, wrapping around in azimuth and clamped at the poles.

use image::{Rgb, RgbImage};
use std::path::{Path, PathBuf};

/// The yaws of the four views the extractor sends (paper §Approach A), degrees.
pub const VIEW_YAWS_DEG: [f64; 4] = [0.0, 90.0, 180.0, 270.0];

/// Field of view of each view (paper §Approach A: four square 90° views), degrees.
pub const VIEW_FOV_DEG: f64 = 90.0;

/// Default view side for VIGOR-sized panoramas (docs/method.md: 1024 px; 2048 for larger ones).
pub const DEFAULT_VIEW_PX: u32 = 1024;

/// Errors reading or projecting a panorama.
#[derive(Debug, thiserror::Error)]
pub enum PanoramaError {
    /// The image could not be read or decoded.
    #[error("{}: cannot read the panorama image: {message}", path.display())]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// The image is not 2:1.
    #[error("{}: not an equirectangular panorama: {width}×{height} px is not 2:1", path.display())]
    NotEquirectangular {
        /// The file (empty for in-memory images).
        path: PathBuf,
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// A view of zero size or a field of view outside (0°, 180°).
    #[error("bad view: {0}")]
    BadView(String),
}

/// A north-aligned equirectangular panorama (RGB).
#[derive(Clone, Debug)]
pub struct Panorama {
    image: RgbImage,
}

impl Panorama {
    /// Wraps an image; errors unless it is 2:1.
    pub fn new(image: RgbImage) -> Result<Panorama, PanoramaError> {
        Self::checked(image, Path::new(""))
    }

    fn checked(image: RgbImage, path: &Path) -> Result<Panorama, PanoramaError> {
        let (w, h) = image.dimensions();
        if h == 0 || w != 2 * h {
            return Err(PanoramaError::NotEquirectangular {
                path: path.to_owned(),
                width: w,
                height: h,
            });
        }
        Ok(Panorama { image })
    }

    /// Reads a JPEG or PNG file.
    pub fn open(path: &Path) -> Result<Panorama, PanoramaError> {
        let img = image::ImageReader::open(path)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| PanoramaError::Unreadable {
                path: path.to_owned(),
                message: e.to_string(),
            })?
            .decode()
            .map_err(|e| PanoramaError::Unreadable {
                path: path.to_owned(),
                message: e.to_string(),
            })?;
        Self::checked(img.to_rgb8(), path)
    }

    /// The image.
    pub fn image(&self) -> &RgbImage {
        &self.image
    }

    /// Continuous pixel coordinates (u, v) of the direction at azimuth `azimuth_deg`
    /// (clockwise from north) and elevation `elevation_deg`; pixel centres are at
    /// half-integers.
    pub fn pixel_of(&self, azimuth_deg: f64, elevation_deg: f64) -> (f64, f64) {
        let (w, h) = (self.image.width() as f64, self.image.height() as f64);
        let u = (azimuth_deg / 360.0 + 0.5).rem_euclid(1.0) * w;
        let v = (90.0 - elevation_deg) / 180.0 * h;
        (u, v)
    }

    /// Bilinear sample at continuous pixel coordinates (wraps in u, clamps in v).
    pub fn sample(&self, u: f64, v: f64) -> [f32; 3] {
        let (w, h) = (self.image.width() as i64, self.image.height() as i64);
        let (x, y) = (u - 0.5, v - 0.5);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let px = |xi: i64, yi: i64| -> [f32; 3] {
            let xi = xi.rem_euclid(w) as u32;
            let yi = yi.clamp(0, h - 1) as u32;
            let Rgb(c) = *self.image.get_pixel(xi, yi);
            [c[0] as f32, c[1] as f32, c[2] as f32]
        };
        let (a, b, c, d) = (
            px(x0, y0),
            px(x0 + 1, y0),
            px(x0, y0 + 1),
            px(x0 + 1, y0 + 1),
        );
        let mut out = [0.0f32; 3];
        for k in 0..3 {
            let top = a[k] + (b[k] - a[k]) * fx;
            let bottom = c[k] + (d[k] - c[k]) * fx;
            out[k] = top + (bottom - top) * fy;
        }
        out
    }

    /// The square pinhole view at `yaw_deg` with field of view `fov_deg`, `side_px` pixels a
    /// side (pitch 0, no roll).
    pub fn view(
        &self,
        yaw_deg: f64,
        fov_deg: f64,
        side_px: u32,
    ) -> Result<RgbImage, PanoramaError> {
        let table = directions(fov_deg, side_px)?;
        Ok(self.view_from(&table, yaw_deg, side_px))
    }

    /// A view from the ray directions of a camera at yaw 0 ([`directions`]): a camera at
    /// yaw ψ sees the same directions turned by ψ in azimuth.
    fn view_from(&self, table: &[(f64, f64)], yaw_deg: f64, side_px: u32) -> RgbImage {
        let mut out = RgbImage::new(side_px, side_px);
        for j in 0..side_px {
            for i in 0..side_px {
                let (az, el) = table[(j * side_px + i) as usize];
                let (u, v) = self.pixel_of(az + yaw_deg, el);
                let c = self.sample(u, v);
                out.put_pixel(
                    i,
                    j,
                    Rgb([
                        c[0].round().clamp(0.0, 255.0) as u8,
                        c[1].round().clamp(0.0, 255.0) as u8,
                        c[2].round().clamp(0.0, 255.0) as u8,
                    ]),
                );
            }
        }
        out
    }

    /// The four 90° views at yaw 0°, 90°, 180°, 270° (north, east, south, west), rendered
    /// on a thread each (the same pixels as one after the other).
    pub fn four_views(&self, side_px: u32) -> Result<Vec<RgbImage>, PanoramaError> {
        let table = directions(VIEW_FOV_DEG, side_px)?;
        let table = &table;
        Ok(std::thread::scope(|s| {
            let handles: Vec<_> = VIEW_YAWS_DEG
                .iter()
                .map(|&y| (y, s.spawn(move || self.view_from(table, y, side_px))))
                .collect();
            handles
                .into_iter()
                .map(|(y, h)| {
                    // A panicking render thread is a bug; render on this thread instead.
                    h.join()
                        .unwrap_or_else(|_| self.view_from(table, y, side_px))
                })
                .collect()
        }))
    }
}

/// (azimuth, elevation) in degrees of every pixel centre of a camera at yaw 0, row-major.
fn directions(fov_deg: f64, side_px: u32) -> Result<Vec<(f64, f64)>, PanoramaError> {
    let camera = Pinhole::new(0.0, fov_deg, side_px)?;
    let mut t = Vec::with_capacity((side_px as usize).pow(2));
    for j in 0..side_px {
        for i in 0..side_px {
            t.push(camera.direction_of(i as f64 + 0.5, j as f64 + 0.5));
        }
    }
    Ok(t)
}

/// A horizontal pinhole camera: yaw, field of view and size.
#[derive(Clone, Copy, Debug)]
pub struct Pinhole {
    yaw_rad: f64,
    half_tan: f64,
    side_px: f64,
}

impl Pinhole {
    /// A camera at `yaw_deg` (clockwise from north) with a square field of view `fov_deg`.
    pub fn new(yaw_deg: f64, fov_deg: f64, side_px: u32) -> Result<Pinhole, PanoramaError> {
        if side_px == 0 {
            return Err(PanoramaError::BadView("side of 0 px".into()));
        }
        if !(fov_deg > 0.0 && fov_deg < 180.0) {
            return Err(PanoramaError::BadView(format!(
                "field of view {fov_deg}° is not in (0°, 180°)"
            )));
        }
        Ok(Pinhole {
            yaw_rad: yaw_deg.to_radians(),
            half_tan: (fov_deg.to_radians() / 2.0).tan(),
            side_px: side_px as f64,
        })
    }

    /// (azimuth, elevation) in degrees of the ray through continuous view pixel (i, j).
    pub fn direction_of(&self, i: f64, j: f64) -> (f64, f64) {
        let x = (2.0 * i / self.side_px - 1.0) * self.half_tan;
        let y = (1.0 - 2.0 * j / self.side_px) * self.half_tan;
        let (s, c) = self.yaw_rad.sin_cos();
        // forward = (east s, north c, up 0), right = (c, −s, 0), up = (0, 0, 1).
        let east = s + x * c;
        let north = c - x * s;
        let up = y;
        let az = east.atan2(north).to_degrees();
        let el = up.atan2(east.hypot(north)).to_degrees();
        (az, el)
    }

    /// Continuous view pixel (i, j) of the direction (azimuth, elevation), or `None` behind
    /// the camera.
    pub fn pixel_of(&self, azimuth_deg: f64, elevation_deg: f64) -> Option<(f64, f64)> {
        let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
        let (east, north, up) = (el.cos() * az.sin(), el.cos() * az.cos(), el.sin());
        let (s, c) = self.yaw_rad.sin_cos();
        let forward = east * s + north * c;
        if forward <= 1e-9 {
            return None;
        }
        let right = east * c - north * s;
        let x = right / forward / self.half_tan;
        let y = up / forward / self.half_tan;
        Some((
            (x + 1.0) * self.side_px / 2.0,
            (1.0 - y) * self.side_px / 2.0,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_directions_and_pixels_are_inverse() {
        for yaw in VIEW_YAWS_DEG {
            let cam = Pinhole::new(yaw, 90.0, 512).unwrap_or_else(|e| panic!("{e}"));
            for (i, j) in [(0.5, 0.5), (256.0, 256.0), (511.5, 100.0), (30.0, 480.0)] {
                let (az, el) = cam.direction_of(i, j);
                let (i2, j2) = cam.pixel_of(az, el).unwrap_or((f64::NAN, f64::NAN));
                assert!(
                    (i - i2).abs() < 1e-9 && (j - j2).abs() < 1e-9,
                    "{yaw} {i} {j}"
                );
            }
            // The centre looks at the yaw on the horizon; the right edge 45° clockwise.
            let (az, el) = cam.direction_of(256.0, 256.0);
            assert!(((az - yaw + 540.0).rem_euclid(360.0) - 180.0).abs() < 1e-9 && el.abs() < 1e-9);
            let (az, _) = cam.direction_of(512.0, 256.0);
            assert!(((az - yaw - 45.0 + 540.0).rem_euclid(360.0) - 180.0).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_sizes_are_refused() {
        let e = Panorama::new(RgbImage::new(300, 200))
            .err()
            .map(|e| e.to_string());
        assert!(e.unwrap_or_default().contains("300×200 px is not 2:1"));
        assert!(Pinhole::new(0.0, 180.0, 10).is_err());
        assert!(Pinhole::new(0.0, 90.0, 0).is_err());
    }
}
