//! Decoded rasters: 8-bit RGB in memory, and how other sample formats become it.

use loci_core::ValueError;

/// An 8-bit RGB raster, row-major, interleaved (`3 · width · height` bytes).
///
/// Invariant: `data.len() == 3 · width · height`, both sides ≥ 1.
#[derive(Debug)]
pub struct Rgb8 {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl Rgb8 {
    /// From interleaved RGB bytes; `None` when the length does not match or a side is 0.
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Option<Rgb8> {
        (width > 0 && height > 0 && width.checked_mul(height)?.checked_mul(3)? == data.len())
            .then_some(Rgb8 {
                width,
                height,
                data,
            })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.data.len()
    }

    /// Bilinear sample at continuous pixel coordinates `(u, v)`: pixel (c, r) covers
    /// `[c, c+1) × [r, r+1)` and its value sits at its centre `(c + ½, r + ½)`. Outside the
    /// pixel centres the edge pixels are extended. `None` when `(u, v)` lies outside
    /// `[0, width) × [0, height)`.
    pub fn sample(&self, u: f64, v: f64) -> Option<[f32; 3]> {
        if !(u >= 0.0 && v >= 0.0 && u < self.width as f64 && v < self.height as f64) {
            return None;
        }
        let fx = (u - 0.5).max(0.0);
        let fy = (v - 0.5).max(0.0);
        let c0 = (fx.floor() as usize).min(self.width - 1);
        let r0 = (fy.floor() as usize).min(self.height - 1);
        let c1 = (c0 + 1).min(self.width - 1);
        let r1 = (r0 + 1).min(self.height - 1);
        let tx = (fx - c0 as f64).clamp(0.0, 1.0) as f32;
        let ty = (fy - r0 as f64).clamp(0.0, 1.0) as f32;
        let px = |c: usize, r: usize, k: usize| f32::from(self.data[3 * (r * self.width + c) + k]);
        let mut out = [0.0f32; 3];
        for (k, o) in out.iter_mut().enumerate() {
            let top = px(c0, r0, k) * (1.0 - tx) + px(c1, r0, k) * tx;
            let bottom = px(c0, r1, k) * (1.0 - tx) + px(c1, r1, k) * tx;
            *o = top * (1.0 - ty) + bottom * ty;
        }
        Some(out)
    }
}

/// How samples wider than 8 bits (16-bit integers, floats) become 8-bit.
///
/// Each value `v` maps to `round(255 · clamp((v − low) / (high − low), 0, 1))`, with one
/// `(low, high)` for all bands of a file so that colour balance is kept.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SampleRange {
    /// `low`/`high` are the given percentiles of all the file's samples (computed per file,
    /// exactly: a histogram for 16-bit, a selection for floats). The default, 0.5 / 99.5,
    /// is the usual display stretch of 11- and 12-bit satellite products stored as 16-bit.
    Percentiles {
        /// Lower percentile, in [0, 100).
        low_pct: f64,
        /// Upper percentile, in (low_pct, 100].
        high_pct: f64,
    },
    /// A fixed range for every file (e.g. `0:2047` for 11-bit data), comparable across files.
    Fixed {
        /// Value mapped to 0.
        low: f64,
        /// Value mapped to 255.
        high: f64,
    },
}

impl Default for SampleRange {
    fn default() -> Self {
        SampleRange::Percentiles {
            low_pct: 0.5,
            high_pct: 99.5,
        }
    }
}

impl SampleRange {
    /// Parses `auto` (the default percentiles), `pLOW:pHIGH` (percentiles, e.g. `p2:p98`) or
    /// `LOW:HIGH` (fixed values, e.g. `0:2047`).
    pub fn parse(text: &str) -> Result<SampleRange, ValueError> {
        let t = text.trim();
        if t == "auto" {
            return Ok(SampleRange::default());
        }
        let bad = || ValueError::Unparsable {
            text: text.to_owned(),
            expected:
                "a sample range; write auto, pLOW:pHIGH (e.g. p0.5:p99.5) or LOW:HIGH (e.g. 0:2047)"
                    .into(),
        };
        let (a, b) = t.split_once(':').ok_or_else(bad)?;
        let range = match (a.strip_prefix('p'), b.strip_prefix('p')) {
            (Some(a), Some(b)) => SampleRange::Percentiles {
                low_pct: a.parse().map_err(|_| bad())?,
                high_pct: b.parse().map_err(|_| bad())?,
            },
            (None, None) => SampleRange::Fixed {
                low: a.parse().map_err(|_| bad())?,
                high: b.parse().map_err(|_| bad())?,
            },
            _ => return Err(bad()),
        };
        range.validate()?;
        Ok(range)
    }

    /// Checks the bounds are finite and ordered.
    pub fn validate(&self) -> Result<(), ValueError> {
        match *self {
            SampleRange::Percentiles { low_pct, high_pct } => {
                if (0.0..100.0).contains(&low_pct) && high_pct > low_pct && high_pct <= 100.0 {
                    Ok(())
                } else {
                    Err(ValueError::out_of_range(
                        "percentiles",
                        format!("{low_pct}:{high_pct}"),
                        "must satisfy 0 ≤ low < high ≤ 100",
                    ))
                }
            }
            SampleRange::Fixed { low, high } => {
                if low.is_finite() && high.is_finite() && high > low {
                    Ok(())
                } else {
                    Err(ValueError::out_of_range(
                        "range",
                        format!("{low}:{high}"),
                        "must be finite with low < high",
                    ))
                }
            }
        }
    }

    /// `(low, high)` for 16-bit samples.
    pub(crate) fn bounds_u16(&self, samples: &[u16]) -> (f64, f64) {
        match *self {
            SampleRange::Fixed { low, high } => (low, high),
            SampleRange::Percentiles { low_pct, high_pct } => {
                let mut hist = vec![0u64; 65536];
                for &s in samples {
                    hist[usize::from(s)] += 1;
                }
                let at = |pct: f64| -> f64 {
                    let n = samples.len() as f64;
                    let rank = ((pct / 100.0) * (n - 1.0)).round().max(0.0) as u64;
                    let mut seen = 0u64;
                    for (v, &c) in hist.iter().enumerate() {
                        seen += c;
                        if seen > rank {
                            return v as f64;
                        }
                    }
                    65535.0
                };
                widen(at(low_pct), at(high_pct))
            }
        }
    }

    /// `(low, high)` for float samples (non-finite samples ignored).
    pub(crate) fn bounds_f64(&self, samples: &[f64]) -> (f64, f64) {
        match *self {
            SampleRange::Fixed { low, high } => (low, high),
            SampleRange::Percentiles { low_pct, high_pct } => {
                let mut finite: Vec<f64> =
                    samples.iter().copied().filter(|v| v.is_finite()).collect();
                if finite.is_empty() {
                    return (0.0, 1.0);
                }
                let n = finite.len();
                let mut at = |pct: f64| -> f64 {
                    let rank = (((pct / 100.0) * (n as f64 - 1.0)).round() as usize).min(n - 1);
                    let (_, v, _) = finite.select_nth_unstable_by(rank, f64::total_cmp);
                    *v
                };
                let lo = at(low_pct);
                let hi = at(high_pct);
                widen(lo, hi)
            }
        }
    }
}

/// A range that is never empty (a constant image maps to mid-grey rather than dividing by 0).
fn widen(low: f64, high: f64) -> (f64, f64) {
    if high > low {
        (low, high)
    } else {
        (low - 0.5, low + 0.5)
    }
}

/// One sample scaled to 8 bits by `(low, high)`.
#[inline]
pub(crate) fn scale_to_u8(v: f64, (low, high): (f64, f64)) -> u8 {
    if !v.is_finite() {
        return 0;
    }
    let t = ((v - low) / (high - low)).clamp(0.0, 1.0);
    (t * 255.0).round() as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_sampling_is_exact_at_centres_and_linear_between() {
        // 2 × 1 raster: 0 and 200 in the red band.
        let r = Rgb8::new(2, 1, vec![0, 0, 0, 200, 0, 0]).unwrap();
        assert_eq!(r.sample(0.5, 0.5).unwrap()[0], 0.0);
        assert_eq!(r.sample(1.5, 0.5).unwrap()[0], 200.0);
        assert_eq!(r.sample(1.0, 0.5).unwrap()[0], 100.0);
        // Edges extend the edge pixel; outside is None.
        assert_eq!(r.sample(0.1, 0.9).unwrap()[0], 0.0);
        assert!(r.sample(2.0, 0.5).is_none());
        assert!(r.sample(-0.01, 0.5).is_none());
        assert!(r.sample(f64::NAN, 0.5).is_none());
    }

    #[test]
    fn sample_ranges_parse_and_scale() {
        assert_eq!(SampleRange::parse("auto").unwrap(), SampleRange::default());
        assert_eq!(
            SampleRange::parse("0:2047").unwrap(),
            SampleRange::Fixed {
                low: 0.0,
                high: 2047.0
            }
        );
        assert!(SampleRange::parse("p2:p98").is_ok());
        assert!(SampleRange::parse("p98:p2").is_err());
        assert!(SampleRange::parse("5:5").is_err());
        assert!(SampleRange::parse("p1:7").is_err());
        let samples: Vec<u16> = (0..=1000).collect();
        let b = SampleRange::Percentiles {
            low_pct: 10.0,
            high_pct: 90.0,
        }
        .bounds_u16(&samples);
        assert_eq!(b, (100.0, 900.0));
        assert_eq!(scale_to_u8(100.0, b), 0);
        assert_eq!(scale_to_u8(900.0, b), 255);
        assert_eq!(scale_to_u8(500.0, b), 128);
        let f: Vec<f64> = (0..=1000).map(f64::from).collect();
        assert_eq!(
            SampleRange::Percentiles {
                low_pct: 10.0,
                high_pct: 90.0
            }
            .bounds_f64(&f),
            (100.0, 900.0)
        );
    }
}
