//! Plane geometry of text boxes: convex hulls, minimum-area rectangles and their expansion.
//!
//! Coordinates are pixels of one image, x to the right and y down; a pixel's centre is at its
//! integer coordinates (the convention of the detection map's connected components).

/// A rectangle of any orientation.
///
/// Invariants: `width_px ≥ 0`, `height_px ≥ 0`, and `angle_rad ∈ (−π/4, π/4]`: the *width*
/// edge is the one closest to horizontal, so reading direction is along the width for
/// horizontal text (vertical text has `height_px > width_px`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RotatedRect {
    /// Centre, px.
    pub center_px: [f64; 2],
    /// Extent along the width axis `(cos a, sin a)`, px.
    pub width_px: f64,
    /// Extent along the height axis `(−sin a, cos a)` (downwards when `a = 0`), px.
    pub height_px: f64,
    /// Angle of the width axis from the x axis, radians, clockwise on screen (y is down).
    pub angle_rad: f64,
}

impl RotatedRect {
    /// Unit vectors of the width and height axes.
    pub fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.angle_rad.sin_cos();
        ([c, s], [-s, c])
    }

    /// Corners: top-left, top-right, bottom-right, bottom-left (in the rectangle's own frame).
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (u, v) = self.axes();
        let (hw, hh) = (self.width_px / 2.0, self.height_px / 2.0);
        let [cx, cy] = self.center_px;
        let at = |a: f64, b: f64| [cx + a * u[0] + b * v[0], cy + a * u[1] + b * v[1]];
        [at(-hw, -hh), at(hw, -hh), at(hw, hh), at(-hw, hh)]
    }

    /// Area, px².
    pub fn area_px2(&self) -> f64 {
        self.width_px * self.height_px
    }

    /// The axis-aligned bounds `[x_min, y_min, x_max, y_max]` of the corners.
    pub fn bounds(&self) -> [f64; 4] {
        let c = self.corners();
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for [x, y] in c {
            b[0] = b[0].min(x);
            b[1] = b[1].min(y);
            b[2] = b[2].max(x);
            b[3] = b[3].max(y);
        }
        b
    }

    /// Whether `p` lies within the rectangle grown by `margin_px` on every side.
    pub fn contains(&self, p: [f64; 2], margin_px: f64) -> bool {
        let (u, v) = self.axes();
        let d = [p[0] - self.center_px[0], p[1] - self.center_px[1]];
        let a = d[0] * u[0] + d[1] * u[1];
        let b = d[0] * v[0] + d[1] * v[1];
        a.abs() <= self.width_px / 2.0 + margin_px && b.abs() <= self.height_px / 2.0 + margin_px
    }

    /// The rectangle offset outwards by `distance_px` on every side — the DB detector's
    /// "unclip". Offsetting a rectangle's outline by `d` gives a rounded rectangle whose
    /// minimum-area bounding rectangle is exactly this one, `(w + 2d) × (h + 2d)`.
    pub fn expanded(&self, distance_px: f64) -> RotatedRect {
        RotatedRect {
            width_px: self.width_px + 2.0 * distance_px,
            height_px: self.height_px + 2.0 * distance_px,
            ..*self
        }
    }

    /// The same rectangle in an image scaled by `(sx, sy)`. Exact for `sx == sy`; otherwise
    /// the corners are scaled and the rectangle refitted to them.
    pub fn scaled(&self, sx: f64, sy: f64) -> RotatedRect {
        if (sx - sy).abs() <= 1e-12 * sx.abs().max(1.0) {
            return RotatedRect {
                center_px: [self.center_px[0] * sx, self.center_px[1] * sy],
                width_px: self.width_px * sx,
                height_px: self.height_px * sx,
                angle_rad: self.angle_rad,
            };
        }
        let pts: Vec<[f64; 2]> = self
            .corners()
            .iter()
            .map(|[x, y]| [x * sx, y * sy])
            .collect();
        min_area_rect(&pts).unwrap_or(*self)
    }
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// The convex hull of `points` (Andrew's monotone chain), counter-clockwise in a y-up frame,
/// without collinear points; non-finite points are ignored.
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p: Vec<[f64; 2]> = points
        .iter()
        .copied()
        .filter(|q| q[0].is_finite() && q[1].is_finite())
        .collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

/// The minimum-area rectangle enclosing `points` (one of its sides lies on a hull edge, so
/// every hull edge direction is tried), normalised to the [`RotatedRect`] invariants. `None`
/// for no finite point; a single point gives a zero-size rectangle.
pub fn min_area_rect(points: &[[f64; 2]]) -> Option<RotatedRect> {
    let hull = convex_hull(points);
    let first = *hull.first()?;
    if hull.len() == 1 {
        return Some(RotatedRect {
            center_px: first,
            width_px: 0.0,
            height_px: 0.0,
            angle_rad: 0.0,
        });
    }
    let mut best: Option<(f64, RotatedRect)> = None;
    for i in 0..hull.len() {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        if len <= 0.0 {
            continue;
        }
        let (u, v) = ([dx / len, dy / len], [-dy / len, dx / len]);
        let (mut lo_u, mut hi_u, mut lo_v, mut hi_v) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for q in &hull {
            let pu = q[0] * u[0] + q[1] * u[1];
            let pv = q[0] * v[0] + q[1] * v[1];
            lo_u = lo_u.min(pu);
            hi_u = hi_u.max(pu);
            lo_v = lo_v.min(pv);
            hi_v = hi_v.max(pv);
        }
        let area = (hi_u - lo_u) * (hi_v - lo_v);
        if best.as_ref().is_none_or(|(b, _)| area < *b - 1e-9) {
            let (mu, mv) = ((lo_u + hi_u) / 2.0, (lo_v + hi_v) / 2.0);
            let rect = RotatedRect {
                center_px: [mu * u[0] + mv * v[0], mu * u[1] + mv * v[1]],
                width_px: hi_u - lo_u,
                height_px: hi_v - lo_v,
                angle_rad: dy.atan2(dx),
            };
            best = Some((area, normalised(rect)));
        }
    }
    best.map(|(_, r)| r)
}

/// Turns the rectangle by quarter turns (swapping width and height) until its angle is in
/// (−π/4, π/4]; the point set it covers is unchanged.
fn normalised(mut r: RotatedRect) -> RotatedRect {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    let mut a = r.angle_rad.rem_euclid(PI); // [0, π): a half turn is the same rectangle
    if a > PI - FRAC_PI_4 {
        a -= PI;
    }
    if a > FRAC_PI_4 {
        a -= FRAC_PI_2;
        std::mem::swap(&mut r.width_px, &mut r.height_px);
    }
    r.angle_rad = a;
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn hull_drops_inner_and_collinear_points() {
        let pts = [
            [0.0, 0.0],
            [2.0, 0.0],
            [4.0, 0.0],
            [4.0, 3.0],
            [0.0, 3.0],
            [2.0, 1.0],
            [f64::NAN, 1.0],
        ];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4, "{h:?}");
        for c in [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]] {
            assert!(h.contains(&c), "{c:?} in {h:?}");
        }
    }

    #[test]
    fn axis_aligned_box_is_its_own_rectangle() {
        // Pixel centres of a 10 × 3 block at x 5..=14, y 3..=5.
        let mut pts = Vec::new();
        for y in 3..=5 {
            for x in 5..=14 {
                pts.push([f64::from(x), f64::from(y)]);
            }
        }
        let r = min_area_rect(&pts).unwrap_or_else(|| panic!("a rectangle"));
        assert!(close(r.width_px, 9.0) && close(r.height_px, 2.0), "{r:?}");
        assert!(
            close(r.center_px[0], 9.5) && close(r.center_px[1], 4.0),
            "{r:?}"
        );
        assert!(close(r.angle_rad, 0.0), "{r:?}");
        // Unclipping by the DB rule: d = area · 1.6 / perimeter.
        let d = r.area_px2() * 1.6 / (2.0 * (r.width_px + r.height_px));
        let e = r.expanded(d);
        assert!(close(e.width_px, 9.0 + 2.0 * 18.0 * 1.6 / 22.0), "{e:?}");
    }

    #[test]
    fn rotated_rectangle_is_recovered_with_width_along_the_text() {
        // A 40 × 10 rectangle turned 20° clockwise on screen, sampled on its outline.
        let truth = RotatedRect {
            center_px: [50.0, 30.0],
            width_px: 40.0,
            height_px: 10.0,
            angle_rad: 20f64.to_radians(),
        };
        let c = truth.corners();
        let mut pts = Vec::new();
        for k in 0..4 {
            let (a, b) = (c[k], c[(k + 1) % 4]);
            for t in 0..=10 {
                let t = f64::from(t) / 10.0;
                pts.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
            }
        }
        let r = min_area_rect(&pts).unwrap_or_else(|| panic!("a rectangle"));
        assert!(
            (r.width_px - 40.0).abs() < 1e-6 && (r.height_px - 10.0).abs() < 1e-6,
            "{r:?}"
        );
        assert!((r.angle_rad - truth.angle_rad).abs() < 1e-6, "{r:?}");
        assert!(r.contains([50.0, 30.0], 0.0) && !r.contains([75.0, 30.0], 0.0));
        // A vertical one keeps its height as the long side (angle normalised, sides swapped).
        let tall = RotatedRect {
            angle_rad: 90f64.to_radians(),
            ..truth
        };
        let r = min_area_rect(&tall.corners()).unwrap_or_else(|| panic!("a rectangle"));
        assert!(
            (r.width_px - 10.0).abs() < 1e-6 && (r.height_px - 40.0).abs() < 1e-6,
            "{r:?}"
        );
        assert!(r.angle_rad.abs() < 1e-6, "{r:?}");
        assert!(min_area_rect(&[]).is_none());
    }
}
