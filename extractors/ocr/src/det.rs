//! Text detection: a view → the detector's input tensor, and its probability map → text boxes
//! (the post-processing of a differentiable-binarisation (DB) detector such as PP-OCRv4's).
//!
//! Post-processing, step by step ([`boxes_from_map`]):
//! 1. binarise the map at `threshold` (a pixel is text when its probability is above it);
//! 2. dilate by a 2 × 2 square (joins strokes a pixel apart, as PaddleOCR's `use_dilation`);
//! 3. take 8-connected components in raster order, at most `max_candidates`;
//! 4. fit the minimum-area rectangle to each component's boundary pixels (their centres);
//!    drop it when its short side is under `min_side_px`;
//! 5. score it by the mean probability of the map's pixels whose centres lie within it (the
//!    rectangle grown by half a pixel); drop it under `box_threshold`;
//! 6. "unclip": the detector is trained on text regions shrunk by the Vatti rule, so the box
//!    is grown back by `d = area · unclip_ratio / perimeter` on every side (see
//!    [`crate::geom::RotatedRect::expanded`]); drop it when its short side is then under
//!    `min_side_px + 2`.

use crate::geom::{RotatedRect, min_area_rect};
use image::RgbImage;

/// Detector settings. Defaults: the values PP-OCRv4's own pipeline ships with
/// (`rapidocr_onnxruntime` 1.4.4, `config.yaml`, section `Det`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetOptions {
    /// Binarisation threshold of the probability map (0.3).
    pub threshold: f32,
    /// Least mean probability inside a box (0.5).
    pub box_threshold: f32,
    /// Growth of the shrunk text regions (1.6).
    pub unclip_ratio: f64,
    /// Most components looked at per map (1000).
    pub max_candidates: usize,
    /// Least short side of a box before unclipping, map px (3).
    pub min_side_px: f64,
    /// Dilate the binary map by 2 × 2 first (true).
    pub dilate: bool,
}

impl Default for DetOptions {
    fn default() -> Self {
        DetOptions {
            threshold: 0.3,
            box_threshold: 0.5,
            unclip_ratio: 1.6,
            max_candidates: 1000,
            min_side_px: 3.0,
            dilate: true,
        }
    }
}

/// A detected text box in map pixels with its score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectedBox {
    /// The unclipped box, map px.
    pub rect: RotatedRect,
    /// Mean probability inside the box before unclipping.
    pub score: f32,
}

/// The detector input size for an image of `width × height`: the longer side scaled to
/// `side_px` (kept aspect), both sides rounded to a multiple of 32 (the detector's stride),
/// at least 32.
pub fn input_size(width: u32, height: u32, side_px: u32) -> (u32, u32) {
    let long = width.max(height).max(1) as f64;
    let s = f64::from(side_px.max(32)) / long;
    let r = |v: u32| (((f64::from(v) * s) / 32.0).round() as u32).max(1) * 32;
    (r(width), r(height))
}

/// Writes `img`, resized to `(w, h)`, into `dst` as a planar BGR tensor `[3, h, w]` with
/// `(x / 255 − 0.5) / 0.5` (the PaddleOCR models read OpenCV's BGR order).
pub fn write_input(img: &RgbImage, w: u32, h: u32, dst: &mut [f32]) {
    let resized;
    let src = if img.dimensions() == (w, h) {
        img
    } else {
        resized = image::imageops::resize(img, w, h, image::imageops::FilterType::Triangle);
        &resized
    };
    let plane = (w as usize) * (h as usize);
    for (i, px) in src.pixels().enumerate() {
        for (c, &ch) in [2usize, 1, 0].iter().enumerate() {
            if let Some(d) = dst.get_mut(c * plane + i) {
                *d = (f32::from(px.0[ch]) / 255.0 - 0.5) / 0.5;
            }
        }
    }
}

/// The text boxes of a `width × height` probability map (row-major), in map pixels, in
/// raster order of their components. A map whose length is not `width · height` gives none.
pub fn boxes_from_map(
    prob: &[f32],
    width: usize,
    height: usize,
    o: &DetOptions,
) -> Vec<DetectedBox> {
    let n = width.saturating_mul(height);
    if n == 0 || prob.len() != n {
        return Vec::new();
    }
    let raw: Vec<bool> = prob.iter().map(|&p| p > o.threshold).collect();
    let bitmap = if o.dilate {
        dilated(&raw, width, height)
    } else {
        raw
    };
    // Component labels: 0 unvisited, else 1-based.
    let mut label = vec![0u32; n];
    let mut out = Vec::new();
    let mut components = 0usize;
    let mut stack = Vec::new();
    let mut members = Vec::new();
    for start in 0..n {
        if !bitmap[start] || label[start] != 0 {
            continue;
        }
        if components >= o.max_candidates {
            break;
        }
        components += 1;
        let id = components as u32;
        members.clear();
        label[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            members.push(i);
            let (x, y) = ((i % width) as i64, (i / width) as i64);
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    let (xx, yy) = (x + dx, y + dy);
                    if (dx, dy) == (0, 0)
                        || xx < 0
                        || yy < 0
                        || xx >= width as i64
                        || yy >= height as i64
                    {
                        continue;
                    }
                    let j = yy as usize * width + xx as usize;
                    if bitmap[j] && label[j] == 0 {
                        label[j] = id;
                        stack.push(j);
                    }
                }
            }
        }
        let boundary = boundary_of(&members, &label, id, width, height);
        let Some(rect) = min_area_rect(&boundary) else {
            continue;
        };
        if rect.width_px.min(rect.height_px) < o.min_side_px {
            continue;
        }
        let score = mean_inside(prob, width, height, &rect);
        if score < o.box_threshold {
            continue;
        }
        let perimeter = 2.0 * (rect.width_px + rect.height_px);
        let grown = rect.expanded(rect.area_px2() * o.unclip_ratio / perimeter);
        if grown.width_px.min(grown.height_px) < o.min_side_px + 2.0 {
            continue;
        }
        out.push(DetectedBox { rect: grown, score });
    }
    out
}

/// `raw` dilated by the 2 × 2 square up and to the left (PP-OCR's `use_dilation`).
fn dilated(raw: &[bool], width: usize, height: usize) -> Vec<bool> {
    let mut d = vec![false; raw.len()];
    for y in 0..height {
        for x in 0..width {
            let at = |xx: usize, yy: usize| raw[yy * width + xx];
            d[y * width + x] = at(x, y)
                || (x > 0 && at(x - 1, y))
                || (y > 0 && at(x, y - 1))
                || (x > 0 && y > 0 && at(x - 1, y - 1));
        }
    }
    d
}

/// The boundary pixels of component `id` (its `members`): those with a 4-neighbour outside
/// the component or the map.
fn boundary_of(
    members: &[usize],
    label: &[u32],
    id: u32,
    width: usize,
    height: usize,
) -> Vec<[f64; 2]> {
    let inside = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && x < width as i64
            && y < height as i64
            && label[y as usize * width + x as usize] == id
    };
    members
        .iter()
        .filter_map(|&i| {
            let (x, y) = ((i % width) as i64, (i / width) as i64);
            let edge =
                !inside(x - 1, y) || !inside(x + 1, y) || !inside(x, y - 1) || !inside(x, y + 1);
            edge.then_some([x as f64, y as f64])
        })
        .collect()
}

/// Mean of the map over the pixels whose centres lie within `rect` grown by half a pixel.
fn mean_inside(prob: &[f32], width: usize, height: usize, rect: &RotatedRect) -> f32 {
    let [x0, y0, x1, y1] = rect.bounds();
    let clamp = |v: f64, hi: usize| v.clamp(0.0, (hi.saturating_sub(1)) as f64) as usize;
    let (xa, xb) = (clamp(x0.floor(), width), clamp(x1.ceil(), width));
    let (ya, yb) = (clamp(y0.floor(), height), clamp(y1.ceil(), height));
    let (mut sum, mut count) = (0.0f64, 0usize);
    for y in ya..=yb {
        for x in xa..=xb {
            if rect.contains([x as f64, y as f64], 0.5) {
                sum += f64::from(prob[y * width + x]);
                count += 1;
            }
        }
    }
    if count == 0 {
        0.0
    } else {
        (sum / count as f64) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_sizes_are_multiples_of_32() {
        assert_eq!(input_size(1024, 1024, 736), (736, 736));
        assert_eq!(input_size(1024, 1024, 1000), (992, 992));
        assert_eq!(input_size(2000, 500, 960), (960, 256));
        assert_eq!(input_size(10, 10, 0), (32, 32));
    }

    /// The hand-worked map of the module docs: a 10 × 3 block of 0.9 in a 20 × 8 map of 0.
    #[test]
    fn hand_worked_map_gives_the_hand_worked_box() {
        let (w, h) = (20usize, 8usize);
        let mut m = vec![0.0f32; w * h];
        for y in 3..=5 {
            for x in 5..=14 {
                m[y * w + x] = 0.9;
            }
        }
        let o = DetOptions::default();
        let b = boxes_from_map(&m, w, h, &o);
        assert_eq!(b.len(), 1, "{b:?}");
        let b = b[0];
        // Dilation makes the component x 5..=15, y 3..=6: boundary centres span 10 × 3,
        // centred at (10, 4.5).
        // Pixels within the rectangle grown by ½: x 5..=15 × y 3..=6 = 44, 30 of them 0.9:
        // score 27 / 44.
        assert!((b.score - 27.0 / 44.0).abs() < 1e-6, "{}", b.score);
        // d = (10 · 3) · 1.6 / (2 · 13) = 48 / 26.
        let d = 48.0 / 26.0;
        assert!(
            (b.rect.width_px - (10.0 + 2.0 * d)).abs() < 1e-9,
            "{:?}",
            b.rect
        );
        assert!(
            (b.rect.height_px - (3.0 + 2.0 * d)).abs() < 1e-9,
            "{:?}",
            b.rect
        );
        assert!((b.rect.center_px[0] - 10.0).abs() < 1e-9);
        assert!((b.rect.center_px[1] - 4.5).abs() < 1e-9);
        // Without dilation the boundary centres span 9 × 2: under the least side of 3.
        let o2 = DetOptions { dilate: false, ..o };
        assert!(boxes_from_map(&m, w, h, &o2).is_empty());
        // A faint block fails the box threshold; a thin line the least side.
        let faint: Vec<f32> = m.iter().map(|v| v * 0.5).collect();
        assert!(boxes_from_map(&faint, w, h, &o).is_empty());
        let mut line = vec![0.0f32; w * h];
        for x in 2..18 {
            line[4 * w + x] = 0.9;
        }
        assert!(boxes_from_map(&line, w, h, &o2).is_empty());
        // A wrong length is no boxes, not a panic.
        assert!(boxes_from_map(&m[1..], w, h, &o).is_empty());
    }

    #[test]
    fn two_blocks_are_two_boxes_in_raster_order_and_candidates_are_capped() {
        let (w, h) = (40usize, 12usize);
        let mut m = vec![0.0f32; w * h];
        for y in 2..=4 {
            for x in 20..=35 {
                m[y * w + x] = 0.8;
            }
        }
        for y in 7..=10 {
            for x in 2..=12 {
                m[y * w + x] = 0.95;
            }
        }
        let o = DetOptions::default();
        let b = boxes_from_map(&m, w, h, &o);
        assert_eq!(b.len(), 2);
        assert!(b[0].rect.center_px[1] < b[1].rect.center_px[1]);
        let capped = DetOptions {
            max_candidates: 1,
            ..o
        };
        assert_eq!(boxes_from_map(&m, w, h, &capped).len(), 1);
    }
}
