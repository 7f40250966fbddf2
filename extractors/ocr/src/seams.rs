//! Signs across view seams: the four 90° views meet at azimuths 45°, 135°, 225° and 315°, and
//! a sign on such a seam is cut in two ("PANETTERIA" read as `Panett` and `eria`). Signs do not
//! avoid seams, so the extractor also reads four views turned by 45° ([`TURNED_YAWS_DEG`]):
//! every seam of one set is the centre of a view of the other. Each text is then kept once
//! ([`keep_once`]): lines that cover the same stretch of the panorama (their azimuth spans
//! overlap by more than half of the narrower one, and their elevation spans overlap) are one
//! sign, read from the view where it is not cut by the view's edge and lies nearest the
//! centre.

use crate::engine::Line;
use loci_extractor_vlm::pinhole::{Pinhole, VIEW_FOV_DEG};

/// Yaws of the turned views, degrees: the seams of the four standard views.
pub const TURNED_YAWS_DEG: [f64; 4] = [45.0, 135.0, 225.0, 315.0];

/// A box within this share of the view's side from its left or right edge is cut by it.
const EDGE_SHARE: f64 = 0.01;

/// Where a line lies on the panorama.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Span {
    /// Azimuth span, degrees (`az0 < az1`, continuous across north).
    az0: f64,
    az1: f64,
    /// Elevation span, degrees.
    el0: f64,
    el1: f64,
    /// Whether the box touches its view's left or right edge.
    cut: bool,
    /// Angle of its centre from its view's centre, degrees.
    off_centre_deg: f64,
}

/// `a − b` wrapped into (−180°, 180°].
fn wrapped(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    if d > 180.0 { d - 360.0 } else { d }
}

/// The span of `line` as a view at yaw 0 (`camera`) sees it: azimuths relative to the view's
/// centre.
fn span(line: &Line, camera: &Pinhole, side_px: f64) -> Span {
    let [x0, y0, x1, y1] = line.rect.bounds();
    let (xc, yc) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let az = |x: f64| wrapped(camera.direction_of(x, yc).0, 0.0);
    let (r0, r1) = (az(x0), az(x1));
    let (el_top, el_bottom) = (camera.direction_of(xc, y0).1, camera.direction_of(xc, y1).1);
    let margin = (EDGE_SHARE * side_px).max(2.0);
    Span {
        az0: r0.min(r1),
        az1: r0.max(r1),
        el0: el_bottom.min(el_top),
        el1: el_bottom.max(el_top),
        cut: x0 <= margin || x1 >= side_px - margin,
        off_centre_deg: az(xc).abs(),
    }
}

/// Whether two spans are one sign: azimuths overlapping by more than half of the narrower
/// span (compared across north), elevations overlapping.
fn same_sign(a: &Span, b: &Span) -> bool {
    let (ca, cb) = ((a.az0 + a.az1) / 2.0, (b.az0 + b.az1) / 2.0);
    // `b` moved by whole turns next to `a`.
    let shift = ((ca - cb) / 360.0).round() * 360.0;
    let (b0, b1) = (b.az0 + shift, b.az1 + shift);
    let overlap = a.az1.min(b1) - a.az0.max(b0);
    let narrower = (a.az1 - a.az0).min(b1 - b0).max(1e-6);
    overlap > 0.5 * narrower && a.el1.min(b.el1) > a.el0.max(b.el0)
}

/// The lines to keep of `lines` read from views at `yaws_deg` (index = `Line::view`) of
/// `side_px` pixels: each sign once, from the view where it is whole and most central (then
/// the higher recognition score). Lines keep their order.
pub fn keep_once(lines: Vec<Line>, yaws_deg: &[f64], side_px: u32) -> Vec<Line> {
    let Ok(camera) = Pinhole::new(0.0, VIEW_FOV_DEG, side_px) else {
        return lines;
    };
    let side = f64::from(side_px);
    let spans: Vec<Span> = lines
        .iter()
        .map(|l| {
            let yaw = yaws_deg.get(l.view).copied().unwrap_or(0.0);
            // The camera at yaw 0 sees the directions of one at `yaw` turned by `yaw`.
            let mut s = span(l, &camera, side);
            s.az0 += yaw;
            s.az1 += yaw;
            s
        })
        .collect();
    let mut order: Vec<usize> = (0..lines.len()).collect();
    order.sort_by(|&a, &b| {
        let (sa, sb) = (&spans[a], &spans[b]);
        sa.cut
            .cmp(&sb.cut)
            .then(sa.off_centre_deg.total_cmp(&sb.off_centre_deg))
            .then(lines[b].score.total_cmp(&lines[a].score))
            .then(a.cmp(&b))
    });
    let mut kept: Vec<usize> = Vec::new();
    for i in order {
        if !kept.iter().any(|&k| same_sign(&spans[k], &spans[i])) {
            kept.push(i);
        }
    }
    kept.sort_unstable();
    let mut keep = vec![false; lines.len()];
    for k in kept {
        keep[k] = true;
    }
    lines
        .into_iter()
        .zip(keep)
        .filter_map(|(l, k)| k.then_some(l))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::RotatedRect;

    fn line(view: usize, x0: f64, x1: f64, text: &str) -> Line {
        Line {
            view,
            rect: RotatedRect {
                center_px: [(x0 + x1) / 2.0, 520.0],
                width_px: x1 - x0,
                height_px: 40.0,
                angle_rad: 0.0,
            },
            det_score: 0.9,
            text: text.into(),
            score: 0.95,
            turned: false,
        }
    }

    #[test]
    fn a_sign_on_a_seam_is_kept_whole_from_the_turned_view_and_others_once() {
        let yaws = [0.0, 90.0, 180.0, 270.0, 45.0, 135.0, 225.0, 315.0];
        let lines = vec![
            // "PANETTERIA" on the seam at 225°: the end of view 180, the start of view 270,
            // and whole in the middle of view 225.
            line(2, 900.0, 1024.0, "PANETT"),
            line(3, 0.0, 90.0, "ERIA"),
            line(6, 400.0, 620.0, "PANETTERIA"),
            // A sign at 10°: whole in view 0 (10° off centre) and view 315 (55°: not seen)
            // and in view 45 (35° off centre): kept from view 0.
            line(0, 560.0, 640.0, "KAHVILA"),
            line(4, 130.0, 215.0, "KAHVILA"),
            // A separate sign beside it on the same row.
            line(0, 700.0, 760.0, "24"),
        ];
        let kept: Vec<(usize, String)> = keep_once(lines, &yaws, 1024)
            .into_iter()
            .map(|l| (l.view, l.text))
            .collect();
        assert_eq!(
            kept,
            [
                (6, "PANETTERIA".to_owned()),
                (0, "KAHVILA".to_owned()),
                (0, "24".to_owned())
            ]
        );
    }

    #[test]
    fn spans_are_compared_across_north() {
        let a = Span {
            az0: 355.0,
            az1: 365.0,
            el0: 0.0,
            el1: 2.0,
            cut: false,
            off_centre_deg: 0.0,
        };
        let b = Span {
            az0: -2.0,
            az1: 3.0,
            ..a
        };
        assert!(same_sign(&a, &b));
        let c = Span {
            el0: 5.0,
            el1: 6.0,
            ..b
        };
        assert!(!same_sign(&a, &c));
    }
}
