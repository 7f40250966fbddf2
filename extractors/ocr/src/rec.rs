//! Text recognition and orientation: rotated crops, the recogniser's and classifier's input
//! tensors, and CTC decoding of the recogniser's output.
//!
//! The recogniser (PP-OCRv4 `rec`) reads a crop scaled to 48 px high and outputs, for each of
//! `T` horizontal steps, a probability over `C` classes: class 0 is the CTC blank, classes
//! `1..=D` the dictionary's characters in order (the model's metadata `character`, one per
//! line), class `D + 1` a space. Greedy CTC decoding takes the most probable class per step,
//! merges runs of the same class and drops blanks; the line's score is the mean of the kept
//! steps' probabilities.

use crate::geom::RotatedRect;
use image::{Rgb, RgbImage};

/// Input height of the recogniser and the classifier, px.
pub const REC_HEIGHT_PX: u32 = 48;
/// Least input width of the recogniser, px (PP-OCRv4's `rec_img_shape` [3, 48, 320]).
pub const REC_MIN_WIDTH_PX: u32 = 320;
/// Most input width of the recogniser, px: a longer crop is squeezed to it (bounds the
/// memory an untrusted image can ask for; 32 times the height holds any sign line).
pub const REC_MAX_WIDTH_PX: u32 = 32 * REC_HEIGHT_PX;
/// Input width of the orientation classifier, px (`cls_image_shape` [3, 48, 192]).
pub const CLS_WIDTH_PX: u32 = 192;
/// Most pixels of one crop before it is scaled down (a box can be no larger than its view,
/// but the bound keeps the crop independent of that).
pub const MAX_CROP_PIXELS: u64 = 4096 * 4096;

/// The recogniser's classes: blank, the dictionary, space.
#[derive(Clone, Debug, PartialEq)]
pub struct Dictionary {
    chars: Vec<String>,
}

impl Dictionary {
    /// From the model metadata's `character` value: one character per line (a trailing
    /// newline is ignored); the space class is appended. Errors on an empty dictionary.
    pub fn from_metadata(text: &str) -> Result<Dictionary, loci_core::ValueError> {
        let mut chars: Vec<String> = text
            .strip_suffix('\n')
            .unwrap_or(text)
            .split('\n')
            .map(|l| l.strip_suffix('\r').unwrap_or(l).to_owned())
            .collect();
        if chars.iter().all(|c| c.is_empty()) {
            return Err(loci_core::ValueError::Empty {
                what: "the character dictionary".into(),
            });
        }
        chars.push(" ".into());
        Ok(Dictionary { chars })
    }

    /// Classes the model must output: blank + dictionary + space.
    pub fn classes(&self) -> usize {
        self.chars.len() + 1
    }

    /// The text of class `k` (`None` for the blank or beyond the dictionary).
    pub fn text_of(&self, k: usize) -> Option<&str> {
        k.checked_sub(1)
            .and_then(|i| self.chars.get(i))
            .map(String::as_str)
    }
}

/// One character of a decoded line and the output steps it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct DecodedChar {
    /// Its text (a dictionary entry or the space).
    pub text: String,
    /// First output step of its run.
    pub first_step: usize,
    /// Last output step of its run.
    pub last_step: usize,
    /// Its probability (the run's first step).
    pub prob: f32,
}

/// Greedy CTC decoding of one line: `probs` is `[steps, classes]` row-major. Returns the
/// kept characters with their steps.
pub fn ctc_decode_chars(probs: &[f32], classes: usize, dict: &Dictionary) -> Vec<DecodedChar> {
    let mut out: Vec<DecodedChar> = Vec::new();
    if classes == 0 {
        return out;
    }
    let mut prev = usize::MAX;
    for (t, step) in probs.chunks_exact(classes).enumerate() {
        let (mut k, mut p) = (0usize, f32::NEG_INFINITY);
        for (i, &v) in step.iter().enumerate() {
            if v > p {
                (k, p) = (i, v);
            }
        }
        if k != 0 && k == prev {
            if let Some(last) = out.last_mut() {
                last.last_step = t;
            }
        } else if k != 0
            && let Some(c) = dict.text_of(k)
        {
            out.push(DecodedChar {
                text: c.to_owned(),
                first_step: t,
                last_step: t,
                prob: p,
            });
        }
        prev = k;
    }
    out
}

/// Greedy CTC decoding of one line: `probs` is `[steps, classes]` row-major. Returns the text
/// and the mean probability of its kept steps (0 for an empty line).
pub fn ctc_decode(probs: &[f32], classes: usize, dict: &Dictionary) -> (String, f32) {
    let chars = ctc_decode_chars(probs, classes, dict);
    let text: String = chars.iter().map(|c| c.text.as_str()).collect();
    (text, mean_prob(&chars))
}

/// Mean probability of `chars` (0 for none).
pub fn mean_prob(chars: &[DecodedChar]) -> f32 {
    if chars.is_empty() {
        return 0.0;
    }
    (chars.iter().map(|c| f64::from(c.prob)).sum::<f64>() / chars.len() as f64) as f32
}

/// Least blank gap between two letters, as a share of the line's ink height, that is a
/// word space. A space in common sign fonts is 0.25–0.35 em and letters are set 0.05–0.15 em
/// apart, against an ink height of 0.7 (capitals) to 1 em (with ascenders and descenders).
pub const WORD_GAP_RATIO: f64 = 0.3;

/// Joins decoded characters, putting back word spaces the recogniser left out.
///
/// PP-OCRv4's recogniser was trained mostly on Chinese text and often drops the space
/// between Latin words ("HOTELASTORIA"). The line image tells: between two letters or digits
/// that are not already separated by a space, the longest run of ink-free columns of the
/// recogniser's input (`line`, 48 px high, as fed to the model; `step_px` columns per output
/// step) is measured between the centres of their steps; a run of at least
/// [`WORD_GAP_RATIO`] times the line's ink height is a space. Ink is the minority side of
/// the line's Otsu threshold (dark text on light or light on dark).
pub fn join_with_word_gaps(chars: &[DecodedChar], line: &image::GrayImage, step_px: f64) -> String {
    let mut text = String::new();
    let ink = ink_mask(line);
    let (w, h) = (line.width() as usize, line.height() as usize);
    let column_has_ink = |x: usize| (0..h).any(|y| ink[y * w + x]);
    let rows: Vec<usize> = (0..h).filter(|&y| (0..w).any(|x| ink[y * w + x])).collect();
    let ink_height = match (rows.first(), rows.last()) {
        (Some(a), Some(b)) => (b - a + 1) as f64,
        _ => 0.0,
    };
    let wordy = |s: &str| s.chars().all(|c| c.is_alphanumeric() && !is_cjk(c));
    for (i, c) in chars.iter().enumerate() {
        if i > 0 && ink_height > 0.0 && step_px > 0.0 {
            let prev = &chars[i - 1];
            if wordy(&prev.text) && wordy(&c.text) {
                let from = (((prev.last_step as f64) + 0.5) * step_px) as usize;
                let to = ((((c.first_step as f64) + 0.5) * step_px) as usize).min(w);
                let (mut run, mut best) = (0usize, 0usize);
                for x in from.min(to)..to {
                    if column_has_ink(x) {
                        run = 0;
                    } else {
                        run += 1;
                        best = best.max(run);
                    }
                }
                if best as f64 >= WORD_GAP_RATIO * ink_height {
                    text.push(' ');
                }
            }
        }
        text.push_str(&c.text);
    }
    text
}

fn is_cjk(c: char) -> bool {
    matches!(c as u32, 0x2E80..=0x9FFF | 0xAC00..=0xD7AF | 0xF900..=0xFAFF | 0xFF00..=0xFFEF)
}

/// The ink pixels of a grey line image: the smaller side of its Otsu threshold.
fn ink_mask(line: &image::GrayImage) -> Vec<bool> {
    let mut hist = [0u64; 256];
    for p in line.pixels() {
        hist[usize::from(p.0[0])] += 1;
    }
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return Vec::new();
    }
    let sum_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &n)| i as f64 * n as f64)
        .sum();
    let (mut w0, mut sum0, mut best, mut threshold) = (0u64, 0.0f64, -1.0f64, 0usize);
    for (t, &n) in hist.iter().enumerate() {
        w0 += n;
        sum0 += t as f64 * n as f64;
        let w1 = total - w0;
        if w0 == 0 || w1 == 0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0 as f64, (sum_all - sum0) / w1 as f64);
        let between = w0 as f64 * w1 as f64 * (m0 - m1).powi(2);
        if between > best {
            (best, threshold) = (between, t);
        }
    }
    let dark = line
        .pixels()
        .filter(|p| usize::from(p.0[0]) <= threshold)
        .count();
    let dark_is_ink = dark * 2 <= line.pixels().len();
    line.pixels()
        .map(|p| (usize::from(p.0[0]) <= threshold) == dark_is_ink)
        .collect()
}

/// The pixels of `rect` cut out of `img` and straightened: an image `round(width) ×
/// round(height)` (at least 1 × 1, scaled down to at most [`MAX_CROP_PIXELS`]) sampled
/// bilinearly along the rectangle's axes (outside the image: the nearest edge pixel). A
/// crop at least 1.5 times higher than wide is turned a quarter counter-clockwise (vertical
/// text reads top to bottom).
pub fn crop(img: &RgbImage, rect: &RotatedRect) -> RgbImage {
    let (mut w, mut h) = (
        rect.width_px.round().max(1.0),
        rect.height_px.round().max(1.0),
    );
    let px = w * h;
    if px > MAX_CROP_PIXELS as f64 {
        let s = (MAX_CROP_PIXELS as f64 / px).sqrt();
        w = (w * s).floor().max(1.0);
        h = (h * s).floor().max(1.0);
    }
    let (wi, hi) = (w as u32, h as u32);
    let (u, v) = rect.axes();
    let (sx, sy) = (rect.width_px / w, rect.height_px / h);
    let [cx, cy] = rect.center_px;
    let mut out = RgbImage::new(wi, hi);
    for j in 0..hi {
        for i in 0..wi {
            let a = (f64::from(i) + 0.5 - w / 2.0) * sx;
            let b = (f64::from(j) + 0.5 - h / 2.0) * sy;
            // Continuous coordinates with pixel centres at integers.
            let x = cx + a * u[0] + b * v[0];
            let y = cy + a * u[1] + b * v[1];
            out.put_pixel(i, j, bilinear(img, x, y));
        }
    }
    if f64::from(hi) >= 1.5 * f64::from(wi) {
        image::imageops::rotate270(&out)
    } else {
        out
    }
}

fn bilinear(img: &RgbImage, x: f64, y: f64) -> Rgb<u8> {
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    if w == 0 || h == 0 {
        return Rgb([0, 0, 0]);
    }
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let at = |xi: f64, yi: f64| {
        let xi = (xi as i64).clamp(0, w - 1) as u32;
        let yi = (yi as i64).clamp(0, h - 1) as u32;
        img.get_pixel(xi, yi).0
    };
    let (p00, p10, p01, p11) = (
        at(x0, y0),
        at(x0 + 1.0, y0),
        at(x0, y0 + 1.0),
        at(x0 + 1.0, y0 + 1.0),
    );
    let mut o = [0u8; 3];
    for c in 0..3 {
        let top = f64::from(p00[c]) * (1.0 - fx) + f64::from(p10[c]) * fx;
        let bot = f64::from(p01[c]) * (1.0 - fx) + f64::from(p11[c]) * fx;
        o[c] = (top * (1.0 - fy) + bot * fy).round().clamp(0.0, 255.0) as u8;
    }
    Rgb(o)
}

/// The width a crop takes at the input height: `ceil(48 · w / h)`, within `[1, max_px]`.
pub fn scaled_width(crop: &RgbImage, max_px: u32) -> u32 {
    let (w, h) = crop.dimensions();
    let r = f64::from(w) / f64::from(h.max(1));
    ((f64::from(REC_HEIGHT_PX) * r).ceil() as u32).clamp(1, max_px.max(1))
}

/// `crop` scaled to 48 px high and [`scaled_width`] wide (at most `batch_width`).
pub fn line_image(crop: &RgbImage, batch_width: u32) -> RgbImage {
    let w = scaled_width(crop, batch_width);
    image::imageops::resize(
        crop,
        w,
        REC_HEIGHT_PX,
        image::imageops::FilterType::Triangle,
    )
}

/// Writes `line` (a [`line_image`]) into the planar BGR tensor `dst` of shape
/// `[3, 48, batch_width]` with `(x/255 − 0.5)/0.5`; the columns to the right stay 0 (the
/// padding PaddleOCR uses).
pub fn write_line_tensor(line: &RgbImage, batch_width: u32, dst: &mut [f32]) {
    let (bw, plane) = (
        batch_width as usize,
        (batch_width as usize) * REC_HEIGHT_PX as usize,
    );
    for (x, y, px) in line.enumerate_pixels() {
        if x >= batch_width {
            continue;
        }
        for (c, &ch) in [2usize, 1, 0].iter().enumerate() {
            if let Some(d) = dst.get_mut(c * plane + y as usize * bw + x as usize) {
                *d = (f32::from(px.0[ch]) / 255.0 - 0.5) / 0.5;
            }
        }
    }
}

/// [`line_image`] then [`write_line_tensor`].
pub fn write_line_input(crop: &RgbImage, batch_width: u32, dst: &mut [f32]) {
    write_line_tensor(&line_image(crop, batch_width), batch_width, dst);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dict() -> Dictionary {
        Dictionary::from_metadata("a\nb\nc\n").unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn dictionary_has_blank_and_space() {
        let d = dict();
        assert_eq!(d.classes(), 5);
        assert_eq!(d.text_of(0), None);
        assert_eq!(d.text_of(1), Some("a"));
        assert_eq!(d.text_of(4), Some(" "));
        assert_eq!(d.text_of(5), None);
        assert!(Dictionary::from_metadata("").is_err());
    }

    /// A hand-worked output: steps argmax a, a, blank, a, b, b, space, c, blank.
    #[test]
    fn ctc_merges_repeats_and_drops_blanks() {
        let d = dict();
        let rows: [[f32; 5]; 9] = [
            [0.1, 0.8, 0.05, 0.05, 0.0],
            [0.2, 0.6, 0.1, 0.1, 0.0],
            [0.9, 0.05, 0.05, 0.0, 0.0],
            [0.3, 0.7, 0.0, 0.0, 0.0],
            [0.0, 0.1, 0.9, 0.0, 0.0],
            [0.0, 0.0, 0.5, 0.2, 0.3],
            [0.1, 0.0, 0.0, 0.0, 0.9],
            [0.2, 0.0, 0.0, 0.8, 0.0],
            [0.95, 0.0, 0.0, 0.05, 0.0],
        ];
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        let (text, score) = ctc_decode(&flat, 5, &d);
        assert_eq!(text, "aab c");
        // Kept: 0.8 (a), 0.7 (a after a blank), 0.9 (b), 0.9 (space), 0.8 (c).
        assert!(
            (score - (0.8 + 0.7 + 0.9 + 0.9 + 0.8) / 5.0).abs() < 1e-6,
            "{score}"
        );
        let (t, s) = ctc_decode(&[1.0, 0.0, 0.0, 0.0, 0.0], 5, &d);
        assert_eq!((t.as_str(), s), ("", 0.0));
        // A class beyond the dictionary is skipped, not an index panic.
        let (t, _) = ctc_decode(&[0.0, 0.0, 1.0], 3, &d);
        assert_eq!(t, "b");
        assert_eq!(ctc_decode(&[0.5; 4], 0, &d).0, "");
    }

    /// A hand-made line: ink columns 4..12 and 14..22 (letters 2 px apart) and 40..48 (18 px
    /// after), rows 10..38 (ink height 28: a space needs 0.3 · 28 = 8.4 px).
    #[test]
    fn word_gaps_become_spaces() {
        let mut line = image::GrayImage::from_pixel(80, 48, image::Luma([230]));
        for x in (4..12).chain(14..22).chain(40..48) {
            for y in 10..38 {
                line.put_pixel(x, y, image::Luma([20]));
            }
        }
        let c = |t: &str, a: usize, b: usize| DecodedChar {
            text: t.into(),
            first_step: a,
            last_step: b,
            prob: 0.9,
        };
        let chars = [c("A", 0, 1), c("B", 2, 2), c("C", 5, 5)];
        assert_eq!(join_with_word_gaps(&chars, &line, 8.0), "AB C");
        // Light text on dark: the same.
        let inverted = image::GrayImage::from_fn(80, 48, |x, y| {
            image::Luma([255 - line.get_pixel(x, y).0[0]])
        });
        assert_eq!(join_with_word_gaps(&chars, &inverted, 8.0), "AB C");
        // An existing space is kept, not doubled; punctuation is never split off.
        let spaced = [c("A", 0, 1), c(" ", 3, 3), c("C", 5, 5)];
        assert_eq!(join_with_word_gaps(&spaced, &line, 8.0), "A C");
        let dash = [c("A", 0, 1), c("-", 3, 3), c("C", 5, 5)];
        assert_eq!(join_with_word_gaps(&dash, &line, 8.0), "A-C");
        // A blank image or no step width: the characters as decoded.
        let blank = image::GrayImage::from_pixel(80, 48, image::Luma([200]));
        assert_eq!(join_with_word_gaps(&chars, &blank, 8.0), "ABC");
        assert_eq!(join_with_word_gaps(&chars, &line, 0.0), "ABC");
    }

    #[test]
    fn crops_straighten_a_rotated_box() {
        // A white image with a black bar at rows 10..=12, columns 5..=34.
        let mut img = RgbImage::from_pixel(40, 30, Rgb([255, 255, 255]));
        for y in 10..=12 {
            for x in 5..=34 {
                img.put_pixel(x, y, Rgb([0, 0, 0]));
            }
        }
        let r = RotatedRect {
            center_px: [19.5, 11.0],
            width_px: 30.0,
            height_px: 9.0,
            angle_rad: 0.0,
        };
        let c = crop(&img, &r);
        assert_eq!(c.dimensions(), (30, 9));
        assert_eq!(c.get_pixel(15, 4).0, [0, 0, 0]);
        assert_eq!(c.get_pixel(15, 0).0, [255, 255, 255]);
        // The same bar seen through a box turned a quarter: tall crop, turned back.
        let tall = RotatedRect {
            width_px: 9.0,
            height_px: 30.0,
            ..r
        };
        let c = crop(&img, &tall);
        assert_eq!(c.dimensions(), (30, 9));
        // Enormous boxes are bounded.
        let huge = RotatedRect {
            width_px: 1e7,
            height_px: 1e3,
            ..r
        };
        let c = crop(&img, &huge);
        assert!(u64::from(c.width()) * u64::from(c.height()) <= MAX_CROP_PIXELS);
    }

    #[test]
    fn line_inputs_are_padded_with_zeros() {
        let img = RgbImage::from_pixel(96, 24, Rgb([255, 0, 0]));
        assert_eq!(scaled_width(&img, REC_MAX_WIDTH_PX), 192);
        let bw = 320u32;
        let mut t = vec![0.0f32; 3 * 48 * bw as usize];
        write_line_input(&img, bw, &mut t);
        let plane = 48 * bw as usize;
        // BGR: channel 0 is blue (0 → −1), channel 2 red (255 → 1); column 200 is padding.
        assert!((t[10 * bw as usize + 5] + 1.0).abs() < 1e-6);
        assert!((t[2 * plane + 10 * bw as usize + 5] - 1.0).abs() < 1e-6);
        assert_eq!(t[2 * plane + 10 * bw as usize + 200], 0.0);
    }
}
