//! Landmark geometry in the local metric frame and exact intersection with axis-aligned
//! rectangles (patch footprints).

use crate::frame::PointM;
use serde::{Deserialize, Serialize};

/// An axis-aligned rectangle in the local frame, metres. Edges are inclusive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RectM {
    /// Minimum corner (south-west).
    pub min: PointM,
    /// Maximum corner (north-east).
    pub max: PointM,
}

impl RectM {
    /// A rectangle from its corners; `min` must be component-wise ≤ `max`.
    pub fn new(min: PointM, max: PointM) -> RectM {
        RectM { min, max }
    }

    /// The square of side `side_m` centred on `centre`.
    pub fn square(centre: PointM, side_m: f64) -> RectM {
        let h = 0.5 * side_m;
        RectM::new(
            PointM::new(centre.x - h, centre.y - h),
            PointM::new(centre.x + h, centre.y + h),
        )
    }

    /// Smallest rectangle holding all `points`; `None` for an empty iterator.
    pub fn bounding<'a, I: IntoIterator<Item = &'a PointM>>(points: I) -> Option<RectM> {
        let mut it = points.into_iter();
        let first = *it.next()?;
        let mut r = RectM::new(first, first);
        for p in it {
            r.min.x = r.min.x.min(p.x);
            r.min.y = r.min.y.min(p.y);
            r.max.x = r.max.x.max(p.x);
            r.max.y = r.max.y.max(p.y);
        }
        Some(r)
    }

    /// Width (east-west extent), metres.
    pub fn width_m(&self) -> f64 {
        self.max.x - self.min.x
    }

    /// Height (north-south extent), metres.
    pub fn height_m(&self) -> f64 {
        self.max.y - self.min.y
    }

    /// Area, square metres.
    pub fn area_m2(&self) -> f64 {
        self.width_m() * self.height_m()
    }

    /// True when `p` is inside or on the boundary.
    pub fn contains(&self, p: PointM) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    /// True when the two rectangles share at least one point.
    pub fn intersects(&self, other: &RectM) -> bool {
        self.min.x <= other.max.x
            && other.min.x <= self.max.x
            && self.min.y <= other.max.y
            && other.min.y <= self.max.y
    }

    /// True when the closed segment `a`–`b` shares at least one point with the rectangle
    /// (Liang–Barsky clipping).
    pub fn intersects_segment(&self, a: PointM, b: PointM) -> bool {
        let d = b - a;
        let mut t0 = 0.0_f64;
        let mut t1 = 1.0_f64;
        let checks = [
            (-d.x, a.x - self.min.x),
            (d.x, self.max.x - a.x),
            (-d.y, a.y - self.min.y),
            (d.y, self.max.y - a.y),
        ];
        for (p, q) in checks {
            if p == 0.0 {
                if q < 0.0 {
                    return false;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }
}

/// One polygon: an exterior ring and zero or more holes. Rings are closed implicitly (the
/// last vertex connects back to the first; a repeated closing vertex is allowed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Polygon {
    /// Exterior ring, at least three distinct vertices.
    pub exterior: Vec<PointM>,
    /// Holes (inner rings), each at least three distinct vertices.
    pub holes: Vec<Vec<PointM>>,
}

impl Polygon {
    /// Even-odd point-in-polygon test over all rings (holes subtract).
    pub fn contains(&self, p: PointM) -> bool {
        let mut inside = ring_contains(&self.exterior, p);
        for h in &self.holes {
            if ring_contains(h, p) {
                inside = !inside;
            }
        }
        inside
    }

    fn rings(&self) -> impl Iterator<Item = &Vec<PointM>> {
        std::iter::once(&self.exterior).chain(self.holes.iter())
    }
}

/// Even-odd crossing test of one ring.
pub fn ring_contains(ring: &[PointM], p: PointM) -> bool {
    let n = ring.len();
    if n < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a.y > p.y) != (b.y > p.y) {
            let x_cross = (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x;
            if p.x < x_cross {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Segments of a ring including the closing one.
fn ring_segments(ring: &[PointM]) -> impl Iterator<Item = (PointM, PointM)> + '_ {
    let n = ring.len();
    (0..n).map(move |i| (ring[i], ring[(i + 1) % n]))
}

/// The geometry of one landmark (docs/method.md: node → point; way → polygon when closed with
/// at least 4 coordinates, else polyline; multipolygon relation → polygons with holes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Geometry {
    /// A single position.
    Point(PointM),
    /// An open chain of at least two vertices.
    Polyline(Vec<PointM>),
    /// One or more polygons (a closed way gives one; a multipolygon relation may give many).
    Polygons(Vec<Polygon>),
}

/// The three geometry kinds counted in map statistics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GeometryKind {
    /// [`Geometry::Point`].
    Point,
    /// [`Geometry::Polyline`].
    Polyline,
    /// [`Geometry::Polygons`].
    Polygon,
}

impl Geometry {
    /// Which kind this is.
    pub fn kind(&self) -> GeometryKind {
        match self {
            Geometry::Point(_) => GeometryKind::Point,
            Geometry::Polyline(_) => GeometryKind::Polyline,
            Geometry::Polygons(_) => GeometryKind::Polygon,
        }
    }

    /// Axis-aligned bounding box; `None` only for an empty polyline or polygon list.
    pub fn bounding_box(&self) -> Option<RectM> {
        match self {
            Geometry::Point(p) => Some(RectM::new(*p, *p)),
            Geometry::Polyline(v) => RectM::bounding(v.iter()),
            Geometry::Polygons(ps) => RectM::bounding(ps.iter().flat_map(|p| p.exterior.iter())),
        }
    }

    /// Exact test: does the geometry share at least one point with `rect`? A polygon
    /// intersects when its boundary crosses the rectangle, when it lies inside it, or when it
    /// covers it (a rectangle wholly inside a hole does not intersect).
    pub fn intersects_rect(&self, rect: &RectM) -> bool {
        match self {
            Geometry::Point(p) => rect.contains(*p),
            Geometry::Polyline(v) => match v.as_slice() {
                [] => false,
                [p] => rect.contains(*p),
                _ => v.windows(2).any(|w| rect.intersects_segment(w[0], w[1])),
            },
            Geometry::Polygons(ps) => ps.iter().any(|poly| {
                poly.rings()
                    .any(|r| ring_segments(r).any(|(a, b)| rect.intersects_segment(a, b)))
                    || poly.contains(rect.min)
            }),
        }
    }

    /// The same geometry moved by `offset_m` (every vertex, holes included).
    pub fn translated(&self, offset_m: crate::VectorM) -> Geometry {
        let mv = |v: &[PointM]| v.iter().map(|p| p + offset_m).collect::<Vec<_>>();
        match self {
            Geometry::Point(p) => Geometry::Point(p + offset_m),
            Geometry::Polyline(v) => Geometry::Polyline(mv(v)),
            Geometry::Polygons(ps) => Geometry::Polygons(
                ps.iter()
                    .map(|p| Polygon {
                        exterior: mv(&p.exterior),
                        holes: p.holes.iter().map(|h| mv(h)).collect(),
                    })
                    .collect(),
            ),
        }
    }

    /// A representative position: the point, the middle vertex of a polyline, or the
    /// vertex mean of the first polygon's exterior.
    pub fn anchor(&self) -> Option<PointM> {
        match self {
            Geometry::Point(p) => Some(*p),
            Geometry::Polyline(v) => v.get(v.len() / 2).copied(),
            Geometry::Polygons(ps) => {
                let ext = &ps.first()?.exterior;
                if ext.is_empty() {
                    return None;
                }
                let sum = ext
                    .iter()
                    .fold(nalgebra::Vector2::zeros(), |s, p| s + p.coords);
                Some(PointM::from(sum / ext.len() as f64))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> PointM {
        PointM::new(x, y)
    }

    fn square_ring(x0: f64, y0: f64, s: f64) -> Vec<PointM> {
        vec![p(x0, y0), p(x0 + s, y0), p(x0 + s, y0 + s), p(x0, y0 + s)]
    }

    #[test]
    fn segment_rect_cases() {
        let r = RectM::new(p(0.0, 0.0), p(10.0, 10.0));
        assert!(r.intersects_segment(p(-5.0, 5.0), p(15.0, 5.0))); // crosses
        assert!(r.intersects_segment(p(2.0, 2.0), p(3.0, 3.0))); // inside
        assert!(r.intersects_segment(p(-5.0, 0.0), p(5.0, 0.0))); // on an edge
        assert!(r.intersects_segment(p(-1.0, 11.0), p(11.0, -1.0))); // diagonal
        assert!(!r.intersects_segment(p(-5.0, 11.0), p(15.0, 11.0))); // above
        assert!(!r.intersects_segment(p(11.0, 0.0), p(20.0, 9.0))); // right
        assert!(!r.intersects_segment(p(-3.0, 8.0), p(2.0, 13.0))); // misses the corner
        assert!(r.intersects_segment(p(-3.0, 7.0), p(3.0, 13.0))); // touches corner region
    }

    #[test]
    fn long_street_touches_every_square_it_crosses() {
        let street = Geometry::Polyline(vec![p(0.0, 5.0), p(100.0, 5.0)]);
        let hits = (0..12)
            .filter(|i| street.intersects_rect(&RectM::square(p(*i as f64 * 10.0, 0.0), 12.0)))
            .count();
        assert_eq!(hits, 11); // centres 0..=100 touch; the square at 110 starts at 104
    }

    #[test]
    fn polygon_cases_including_holes() {
        let poly = Geometry::Polygons(vec![Polygon {
            exterior: square_ring(0.0, 0.0, 100.0),
            holes: vec![square_ring(30.0, 30.0, 40.0)],
        }]);
        // Rectangle fully inside the polygon body, not touching any ring: intersects.
        assert!(poly.intersects_rect(&RectM::square(p(10.0, 10.0), 5.0)));
        // Rectangle fully inside the hole: does not intersect.
        assert!(!poly.intersects_rect(&RectM::square(p(50.0, 50.0), 10.0)));
        // Rectangle covering the whole polygon: intersects.
        assert!(poly.intersects_rect(&RectM::square(p(50.0, 50.0), 500.0)));
        // Rectangle straddling the hole edge.
        assert!(poly.intersects_rect(&RectM::square(p(30.0, 50.0), 4.0)));
        // Rectangle outside.
        assert!(!poly.intersects_rect(&RectM::square(p(150.0, 50.0), 20.0)));
        // Polygon entirely inside the rectangle.
        let small = Geometry::Polygons(vec![Polygon {
            exterior: square_ring(1.0, 1.0, 2.0),
            holes: vec![],
        }]);
        assert!(small.intersects_rect(&RectM::square(p(2.0, 2.0), 50.0)));
    }

    #[test]
    fn point_on_boundary_counts() {
        let g = Geometry::Point(p(5.0, 0.0));
        assert!(g.intersects_rect(&RectM::new(p(0.0, 0.0), p(5.0, 5.0))));
        assert!(!g.intersects_rect(&RectM::new(p(0.0, 0.1), p(5.0, 5.0))));
    }
}
