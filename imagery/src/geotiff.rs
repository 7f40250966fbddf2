//! GeoTIFF files: the georeferencing tags (model transformation or tie point + pixel scale,
//! the GeoKey directory's CRS and raster type) and the pixels, as 8-bit RGB.

use crate::raster::{Rgb8, SampleRange, scale_to_u8};
use crate::{Affine, ImageryError};
use std::fs::File;
use std::io::BufReader;
use std::path::Path;
use tiff::decoder::{Decoder, DecodingResult, Limits};
use tiff::tags::Tag;

/// GeoKey ids (GeoTIFF 1.1 §7).
const GT_MODEL_TYPE: u16 = 1024;
const GT_RASTER_TYPE: u16 = 1025;
const GEOGRAPHIC_TYPE: u16 = 2048;
const PROJECTED_CS_TYPE: u16 = 3072;
/// `GTRasterTypeGeoKey` value: the tie point refers to a pixel's centre, not its corner.
const RASTER_PIXEL_IS_POINT: u16 = 2;
/// The GeoKey value for a user-defined CRS.
const USER_DEFINED: u16 = 32767;
/// Largest IFD value read (tags with millions of entries are not georeferencing).
const MAX_IFD_VALUE_BYTES: usize = 16 << 20;

/// What a GeoTIFF's header says, read without decoding its pixels.
#[derive(Clone, Debug)]
pub struct GeoTiffHeader {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Model (CRS) coordinates from continuous pixel coordinates (corner of pixel (0,0) at 0).
    pub model_from_pixel: Affine,
    /// The EPSG code of the CRS in the GeoKeys, when it names one.
    pub epsg: Option<u16>,
    /// Why there is no EPSG code (user-defined CRS, no GeoKeys), when there is none.
    pub epsg_missing: Option<String>,
}

fn bad(path: &Path, message: impl Into<String>) -> ImageryError {
    ImageryError::Bad {
        path: path.to_owned(),
        message: message.into(),
    }
}

fn open(path: &Path, buffer_bytes: usize) -> Result<Decoder<BufReader<File>>, ImageryError> {
    let file = File::open(path).map_err(|source| ImageryError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut limits = Limits::default();
    limits.decoding_buffer_size = buffer_bytes;
    limits.ifd_value_size = MAX_IFD_VALUE_BYTES;
    Decoder::new(BufReader::new(file))
        .map(|d| d.with_limits(limits))
        .map_err(|e| bad(path, format!("not a readable TIFF: {e}")))
}

/// Reads the georeferencing of a GeoTIFF.
pub fn read_header(path: &Path) -> Result<GeoTiffHeader, ImageryError> {
    let mut dec = open(path, 64 << 20)?;
    let (w, h) = dec
        .dimensions()
        .map_err(|e| bad(path, format!("no dimensions: {e}")))?;
    let (width, height) = (w as usize, h as usize);
    if width == 0 || height == 0 {
        return Err(bad(path, format!("empty image ({width}×{height} px)")));
    }
    let keys: Vec<u16> = match dec.find_tag(Tag::GeoKeyDirectoryTag) {
        Ok(None) => Vec::new(),
        Ok(Some(v)) => v.into_u16_vec().map_err(|e| {
            bad(
                path,
                format!("GeoKeyDirectory is not a list of shorts: {e}"),
            )
        })?,
        Err(e) => return Err(bad(path, format!("GeoKeyDirectory: {e}"))),
    };
    let pixel_is_point = geo_key(&keys, GT_RASTER_TYPE) == Some(RASTER_PIXEL_IS_POINT);
    let mut model_from_pixel = model_transform(&mut dec, path)?;
    if pixel_is_point {
        // The model position names the centre of pixel (0, 0): the corner is half a pixel off.
        model_from_pixel = model_from_pixel.shifted_pixels(-0.5, -0.5);
    }
    if model_from_pixel.inverse().is_none() {
        return Err(bad(
            path,
            "the georeferencing is degenerate (zero pixel size)",
        ));
    }
    let (epsg, epsg_missing) = epsg_of(&keys);
    Ok(GeoTiffHeader {
        width,
        height,
        model_from_pixel,
        epsg,
        epsg_missing,
    })
}

/// A numeric tag as `f64`s (`None` when absent).
fn f64_tag(
    dec: &mut Decoder<BufReader<File>>,
    path: &Path,
    tag: Tag,
) -> Result<Option<Vec<f64>>, ImageryError> {
    match dec.find_tag(tag) {
        Ok(None) => Ok(None),
        Ok(Some(v)) => v
            .into_f64_vec()
            .map(Some)
            .map_err(|e| bad(path, format!("tag {tag:?} is not a list of numbers: {e}"))),
        Err(e) => Err(bad(path, format!("tag {tag:?}: {e}"))),
    }
}

/// The value of GeoKey `id` stored inline in the GeoKeyDirectory `keys` (a header of 4
/// shorts, then entries `(id, location, count, value)`; location 0 = inline).
fn geo_key(keys: &[u16], id: u16) -> Option<u16> {
    let n = usize::from(*keys.get(3)?);
    keys.get(4..)?
        .chunks_exact(4)
        .take(n)
        .find(|e| e[0] == id && e[1] == 0)
        .map(|e| e[3])
}

/// The pixel → model map of the ModelTransformation tag, or of one tie point and the pixel
/// scale (several tie points, a warped georeferencing, are refused).
fn model_transform(
    dec: &mut Decoder<BufReader<File>>,
    path: &Path,
) -> Result<Affine, ImageryError> {
    Ok(
        if let Some(m) = f64_tag(dec, path, Tag::ModelTransformationTag)? {
            if m.len() != 16 {
                return Err(bad(
                    path,
                    format!("ModelTransformation has {} values, not 16", m.len()),
                ));
            }
            finite_values(path, "ModelTransformation", &m)?;
            Affine {
                x0: m[3],
                xu: m[0],
                xv: m[1],
                y0: m[7],
                yu: m[4],
                yv: m[5],
            }
        } else {
            let tie = f64_tag(dec, path, Tag::ModelTiepointTag)?
            .ok_or_else(|| bad(path, "no georeferencing: neither ModelTransformation nor ModelTiepoint (is this a plain TIFF?)"))?;
            let scale = f64_tag(dec, path, Tag::ModelPixelScaleTag)?
                .ok_or_else(|| bad(path, "ModelTiepoint without ModelPixelScale"))?;
            if tie.len() < 6 || scale.len() < 2 {
                return Err(bad(
                    path,
                    "ModelTiepoint needs 6 values and ModelPixelScale 2",
                ));
            }
            if tie.len() > 6 {
                return Err(bad(
                    path,
                    format!(
                        "{} tie points (a warped, not an affine, georeferencing); rectify the image first (e.g. gdalwarp)",
                        tie.len() / 6
                    ),
                ));
            }
            finite_values(path, "ModelTiepoint", &tie)?;
            finite_values(path, "ModelPixelScale", &scale)?;
            let (i, j, x, y) = (tie[0], tie[1], tie[3], tie[4]);
            let (sx, sy) = (scale[0], scale[1]);
            if sx == 0.0 || sy == 0.0 {
                return Err(bad(
                    path,
                    format!("ModelPixelScale is {sx} × {sy}: a pixel size of zero"),
                ));
            }
            Affine {
                x0: x - i * sx,
                xu: sx,
                xv: 0.0,
                y0: y + j * sy,
                yu: 0.0,
                yv: -sy,
            }
        },
    )
}

/// Refuses a georeferencing tag with a value that is not a finite number, naming it.
fn finite_values(path: &Path, tag: &str, values: &[f64]) -> Result<(), ImageryError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(bad(
            path,
            format!(
                "{tag} value {} of {} is {} (the georeferencing must be finite numbers)",
                i + 1,
                values.len(),
                loci_core::error::number(values[i])
            ),
        )),
        None => Ok(()),
    }
}

/// The EPSG code of the GeoKeys, or why there is none.
fn epsg_of(keys: &[u16]) -> (Option<u16>, Option<String>) {
    if keys.is_empty() {
        (None, Some("no GeoKeyDirectory".to_owned()))
    } else {
        match geo_key(keys, GT_MODEL_TYPE) {
            Some(1) => match geo_key(keys, PROJECTED_CS_TYPE) {
                Some(USER_DEFINED) | None => (
                    None,
                    Some(
                        "a user-defined projected CRS (no EPSG code in ProjectedCSTypeGeoKey)"
                            .into(),
                    ),
                ),
                Some(c) => (Some(c), None),
            },
            Some(2) => match geo_key(keys, GEOGRAPHIC_TYPE) {
                Some(USER_DEFINED) | None => (
                    None,
                    Some(
                        "a user-defined geographic CRS (no EPSG code in GeographicTypeGeoKey)"
                            .into(),
                    ),
                ),
                Some(c) => (Some(c), None),
            },
            Some(t) => (
                None,
                Some(format!(
                    "model type {t} (only projected = 1 and geographic = 2 are supported)"
                )),
            ),
            None => (None, Some("no GTModelTypeGeoKey".into())),
        }
    }
}

/// The bands of a colour type that make the RGB picture: 1 (gray, replicated) or 3.
fn bands_used(colortype: tiff::ColorType, path: &Path) -> Result<usize, ImageryError> {
    Ok(match colortype {
        tiff::ColorType::Gray(_) | tiff::ColorType::GrayA(_) => 1,
        tiff::ColorType::RGB(_) | tiff::ColorType::RGBA(_) => 3,
        tiff::ColorType::Multiband { num_samples, .. } if num_samples >= 3 => 3,
        tiff::ColorType::Multiband {
            num_samples: 1 | 2, ..
        } => 1,
        other => {
            return Err(bad(
                path,
                format!("colour type {other:?} is not supported (gray, RGB, RGBA or multiband)"),
            ));
        }
    })
}

/// The decoded samples as 8-bit RGB: `index(i, band)` is where sample `band` of pixel `i`
/// lies in `result`; samples wider than 8 bits are scaled by `range`.
fn to_rgb8(
    result: &DecodingResult,
    pixels: usize,
    bands_used: usize,
    index: &dyn Fn(usize, usize) -> usize,
    range: &SampleRange,
    path: &Path,
) -> Result<Vec<u8>, ImageryError> {
    let mut out = vec![0u8; pixels * 3];
    let fill = |out: &mut [u8], value: &dyn Fn(usize, usize) -> u8| {
        for (i, px) in out.chunks_exact_mut(3).enumerate() {
            for (k, o) in px.iter_mut().enumerate() {
                *o = value(i, if bands_used == 1 { 0 } else { k });
            }
        }
    };
    match result {
        DecodingResult::U8(v) => fill(&mut out, &|i, b| v[index(i, b)]),
        DecodingResult::U16(v) => {
            let used: Vec<u16> = (0..pixels)
                .flat_map(|i| (0..bands_used).map(move |b| (i, b)))
                .map(|(i, b)| v[index(i, b)])
                .collect();
            let bounds = range.bounds_u16(&used);
            fill(&mut out, &|i, b| {
                scale_to_u8(f64::from(v[index(i, b)]), bounds)
            });
        }
        DecodingResult::I16(v) => {
            let as_f: Vec<f64> = v.iter().map(|&s| f64::from(s)).collect();
            let bounds = range.bounds_f64(&as_f);
            fill(&mut out, &|i, b| scale_to_u8(as_f[index(i, b)], bounds));
        }
        DecodingResult::F32(v) => {
            let as_f: Vec<f64> = v.iter().map(|&s| f64::from(s)).collect();
            let bounds = range.bounds_f64(&as_f);
            fill(&mut out, &|i, b| scale_to_u8(as_f[index(i, b)], bounds));
        }
        DecodingResult::F64(v) => {
            let bounds = range.bounds_f64(v);
            fill(&mut out, &|i, b| scale_to_u8(v[index(i, b)], bounds));
        }
        _ => {
            return Err(bad(
                path,
                "sample format not supported (8/16-bit unsigned, 16-bit signed, 32/64-bit float)",
            ));
        }
    }
    Ok(out)
}

fn bytes_per_sample(r: &DecodingResult) -> usize {
    match r {
        DecodingResult::U8(_) => 1,
        DecodingResult::U16(_) | DecodingResult::I16(_) => 2,
        DecodingResult::F32(_) => 4,
        _ => 8,
    }
}

/// Decodes a GeoTIFF's pixels to 8-bit RGB: gray (and gray + alpha) is replicated to three
/// bands, RGB(A) and multiband images keep their first three bands, samples wider than 8 bits
/// are scaled by `range`. Planar (band-sequential) files are read plane by plane.
pub fn decode(path: &Path, range: &SampleRange, max_bytes: usize) -> Result<Rgb8, ImageryError> {
    let mut dec = open(path, max_bytes)?;
    let (w, h) = dec
        .dimensions()
        .map_err(|e| bad(path, format!("no dimensions: {e}")))?;
    let (width, height) = (w as usize, h as usize);
    let colortype = dec
        .colortype()
        .map_err(|e| bad(path, format!("colour type: {e}")))?;
    let spp = usize::from(colortype.num_samples());
    let bands_used = bands_used(colortype, path)?;
    let pixels = width
        .checked_mul(height)
        .filter(|n| n.checked_mul(3).is_some_and(|b| b <= max_bytes))
        .ok_or_else(|| {
            bad(
                path,
                format!(
                    "{width}×{height} px is more than the {} MiB raster limit; split it into tiles (e.g. gdal_retile.py) or raise the limit",
                    max_bytes >> 20
                ),
            )
        })?;
    let planar = dec
        .find_tag_unsigned::<u16>(Tag::PlanarConfiguration)
        .ok()
        .flatten()
        == Some(2);
    let mut result = DecodingResult::U8(Vec::new());
    let layout = dec
        .read_image_to_buffer(&mut result)
        .map_err(|e| bad(path, format!("cannot decode pixels: {e}")))?;
    // Sample `band` of pixel `i` as f64, whatever the layout.
    let plane_len = pixels;
    let index = |i: usize, band: usize| -> usize {
        if planar {
            band * plane_len + i
        } else {
            i * spp + band
        }
    };
    let needed = if planar {
        plane_len * spp
    } else {
        pixels * spp
    };
    let got = match &result {
        DecodingResult::U8(v) => v.len(),
        DecodingResult::U16(v) => v.len(),
        DecodingResult::F32(v) => v.len(),
        DecodingResult::F64(v) => v.len(),
        DecodingResult::I16(v) => v.len(),
        _ => 0,
    };
    if got < needed || layout.complete_len > got * bytes_per_sample(&result) {
        return Err(bad(
            path,
            format!(
                "decoded {got} samples, {needed} expected (an unsupported layout or sample format)"
            ),
        ));
    }
    let out = to_rgb8(&result, pixels, bands_used, &index, range, path)?;
    Rgb8::new(width, height, out).ok_or_else(|| bad(path, "pixel buffer size mismatch"))
}
