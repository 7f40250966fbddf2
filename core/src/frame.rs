//! The local metric frame: geographic coordinates ↔ metres.
//!
//! Every map has one [`LocalFrame`]: a transverse Mercator projection of the WGS84 ellipsoid
//! with scale factor 1 on a central meridian through the frame origin, shifted so that the
//! origin maps to (0, 0). `x_m` points east, `y_m` points north. Distances measured in this
//! frame differ from geodesic distances by less than 0.12 m anywhere within 30 km of the
//! origin (the scale error grows as x²/2R²; see the tests), which is far below the 20 m cell.
//!
//! The series are Krüger's, to sixth order in the third flattening (Karney 2011, "Transverse
//! Mercator with an accuracy of a few nanometers"), so the projection itself is exact to well
//! under a millimetre over a city or county.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// A point in the local metric frame, in metres: x east, y north of the frame origin.
pub type PointM = Point2<f64>;

/// A displacement in the local metric frame, in metres: x east, y north.
pub type VectorM = nalgebra::Vector2<f64>;

/// WGS84 semi-major axis, metres.
const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// A geographic position on WGS84, in degrees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatLon {
    /// Latitude in degrees, north positive, in [-90, 90].
    pub lat_deg: f64,
    /// Longitude in degrees, east positive, in [-180, 180].
    pub lon_deg: f64,
}

impl LatLon {
    /// A position from latitude and longitude in degrees.
    pub fn new(lat_deg: f64, lon_deg: f64) -> Self {
        LatLon { lat_deg, lon_deg }
    }

    /// True when both coordinates are finite and within their ranges.
    pub fn is_valid(&self) -> bool {
        self.lat_deg.is_finite()
            && self.lon_deg.is_finite()
            && self.lat_deg.abs() <= 90.0
            && self.lon_deg.abs() <= 180.0
    }
}

/// A geographic bounding box in degrees (west, south, east, north).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeoBox {
    /// Western edge, degrees longitude.
    pub west_deg: f64,
    /// Southern edge, degrees latitude.
    pub south_deg: f64,
    /// Eastern edge, degrees longitude.
    pub east_deg: f64,
    /// Northern edge, degrees latitude.
    pub north_deg: f64,
}

impl GeoBox {
    /// True when `p` lies inside the box (edges included).
    pub fn contains(&self, p: LatLon) -> bool {
        p.lat_deg >= self.south_deg
            && p.lat_deg <= self.north_deg
            && p.lon_deg >= self.west_deg
            && p.lon_deg <= self.east_deg
    }

    /// The box grown by `fraction` of its width and height on each side (0.1 = 10 % margin).
    pub fn with_margin(&self, fraction: f64) -> GeoBox {
        let dx = (self.east_deg - self.west_deg) * fraction;
        let dy = (self.north_deg - self.south_deg) * fraction;
        GeoBox {
            west_deg: self.west_deg - dx,
            south_deg: self.south_deg - dy,
            east_deg: self.east_deg + dx,
            north_deg: self.north_deg + dy,
        }
    }

    /// The centre of the box.
    pub fn centre(&self) -> LatLon {
        LatLon::new(
            0.5 * (self.south_deg + self.north_deg),
            0.5 * (self.west_deg + self.east_deg),
        )
    }

    /// True when the edges are finite, ordered (west < east, south < north) and in range.
    pub fn is_valid(&self) -> bool {
        LatLon::new(self.south_deg, self.west_deg).is_valid()
            && LatLon::new(self.north_deg, self.east_deg).is_valid()
            && self.west_deg < self.east_deg
            && self.south_deg < self.north_deg
    }
}

/// Krüger series coefficients for one ellipsoid.
#[derive(Clone, Copy, Debug)]
struct Series {
    /// Rectifying radius A, metres.
    a_rect_m: f64,
    /// First eccentricity.
    e: f64,
    alpha: [f64; 6],
    beta: [f64; 6],
}

impl Series {
    fn wgs84() -> Series {
        let f = WGS84_F;
        let n = f / (2.0 - f);
        let (n2, n3) = (n * n, n * n * n);
        let (n4, n5, n6) = (n3 * n, n3 * n2, n3 * n3);
        let a_rect_m = WGS84_A_M / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0);
        let alpha = [
            n / 2.0 - 2.0 / 3.0 * n2 + 5.0 / 16.0 * n3 + 41.0 / 180.0 * n4 - 127.0 / 288.0 * n5
                + 7891.0 / 37800.0 * n6,
            13.0 / 48.0 * n2 - 3.0 / 5.0 * n3 + 557.0 / 1440.0 * n4 + 281.0 / 630.0 * n5
                - 1983433.0 / 1935360.0 * n6,
            61.0 / 240.0 * n3 - 103.0 / 140.0 * n4
                + 15061.0 / 26880.0 * n5
                + 167603.0 / 181440.0 * n6,
            49561.0 / 161280.0 * n4 - 179.0 / 168.0 * n5 + 6601661.0 / 7257600.0 * n6,
            34729.0 / 80640.0 * n5 - 3418889.0 / 1995840.0 * n6,
            212378941.0 / 319334400.0 * n6,
        ];
        let beta = [
            n / 2.0 - 2.0 / 3.0 * n2 + 37.0 / 96.0 * n3 - 1.0 / 360.0 * n4 - 81.0 / 512.0 * n5
                + 96199.0 / 604800.0 * n6,
            1.0 / 48.0 * n2 + 1.0 / 15.0 * n3 - 437.0 / 1440.0 * n4 + 46.0 / 105.0 * n5
                - 1118711.0 / 3870720.0 * n6,
            17.0 / 480.0 * n3 - 37.0 / 840.0 * n4 - 209.0 / 4480.0 * n5 + 5569.0 / 90720.0 * n6,
            4397.0 / 161280.0 * n4 - 11.0 / 504.0 * n5 - 830251.0 / 7257600.0 * n6,
            4583.0 / 161280.0 * n5 - 108847.0 / 3991680.0 * n6,
            20648693.0 / 638668800.0 * n6,
        ];
        let e = (f * (2.0 - f)).sqrt();
        Series {
            a_rect_m,
            e,
            alpha,
            beta,
        }
    }

    /// Transverse Mercator (k0 = 1) of latitude `phi` and longitude `lam` relative to the
    /// central meridian, both radians. Returns (easting, northing) in metres.
    fn forward(&self, phi: f64, lam: f64) -> (f64, f64) {
        let e = self.e;
        let s = phi.sin();
        let t = (s.atanh() - e * (e * s).atanh()).sinh();
        let xi_p = t.atan2(lam.cos());
        let eta_p = (lam.sin() / (1.0 + t * t).sqrt()).atanh();
        let mut xi = xi_p;
        let mut eta = eta_p;
        for (j, a) in self.alpha.iter().enumerate() {
            let k = 2.0 * (j as f64 + 1.0);
            xi += a * (k * xi_p).sin() * (k * eta_p).cosh();
            eta += a * (k * xi_p).cos() * (k * eta_p).sinh();
        }
        (self.a_rect_m * eta, self.a_rect_m * xi)
    }

    /// Inverse of [`Series::forward`]: (easting, northing) metres → (phi, lam) radians.
    fn inverse(&self, x: f64, y: f64) -> (f64, f64) {
        let xi = y / self.a_rect_m;
        let eta = x / self.a_rect_m;
        let mut xi_p = xi;
        let mut eta_p = eta;
        for (j, b) in self.beta.iter().enumerate() {
            let k = 2.0 * (j as f64 + 1.0);
            xi_p -= b * (k * xi).sin() * (k * eta).cosh();
            eta_p -= b * (k * xi).cos() * (k * eta).sinh();
        }
        let chi = (xi_p.sin() / eta_p.cosh()).asin();
        let lam = eta_p.sinh().atan2(xi_p.cos());
        // Conformal latitude → geodetic latitude by fixed-point iteration; converges to 1e-15
        // rad in a handful of steps for the WGS84 eccentricity.
        let e = self.e;
        let base = (std::f64::consts::FRAC_PI_4 + chi / 2.0).tan();
        let mut phi = chi;
        for _ in 0..12 {
            let es = e * phi.sin();
            let next = 2.0 * (base * ((1.0 + es) / (1.0 - es)).powf(e / 2.0)).atan()
                - std::f64::consts::FRAC_PI_2;
            let done = (next - phi).abs() < 1e-15;
            phi = next;
            if done {
                break;
            }
        }
        (phi, lam)
    }
}

/// The map's local metric frame (see the module docs).
///
/// Invariant: `to_local(origin) == (0, 0)` and `to_geo(to_local(p)) == p` to better than a
/// micrometre within a few hundred kilometres of the origin.
///
/// Serialised as its origin alone; the series are rebuilt on load.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(from = "LatLon", into = "LatLon")]
pub struct LocalFrame {
    origin: LatLon,
    series: Series,
    /// Northing of the origin on the central meridian, metres.
    origin_northing_m: f64,
}

impl From<LatLon> for LocalFrame {
    fn from(origin: LatLon) -> Self {
        LocalFrame::new(origin)
    }
}

impl From<LocalFrame> for LatLon {
    fn from(frame: LocalFrame) -> Self {
        frame.origin
    }
}

impl PartialEq for LocalFrame {
    fn eq(&self, other: &Self) -> bool {
        self.origin == other.origin
    }
}

impl LocalFrame {
    /// A frame centred on `origin`.
    pub fn new(origin: LatLon) -> LocalFrame {
        let series = Series::wgs84();
        let (_, origin_northing_m) = series.forward(origin.lat_deg.to_radians(), 0.0);
        LocalFrame {
            origin,
            series,
            origin_northing_m,
        }
    }

    /// The geographic position of (0, 0).
    pub fn origin(&self) -> LatLon {
        self.origin
    }

    /// Geographic position → point in the local frame, metres.
    pub fn to_local(&self, p: LatLon) -> PointM {
        let lam = (p.lon_deg - self.origin.lon_deg).to_radians();
        let (x, y) = self.series.forward(p.lat_deg.to_radians(), lam);
        PointM::new(x, y - self.origin_northing_m)
    }

    /// Point in the local frame, metres → geographic position.
    pub fn to_geo(&self, point_m: PointM) -> LatLon {
        let (phi, lam) = self
            .series
            .inverse(point_m.x, point_m.y + self.origin_northing_m);
        LatLon::new(phi.to_degrees(), self.origin.lon_deg + lam.to_degrees())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use geographiclib_rs::{DirectGeodesic, Geodesic, InverseGeodesic};
    use rand::{Rng, SeedableRng};

    fn geodesic_m(a: LatLon, b: LatLon) -> f64 {
        let g = Geodesic::wgs84();
        let s12: f64 = g.inverse(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg);
        s12
    }

    /// Random points within 30 km of the origin, placed with the geodesic direct problem so
    /// that the sample is defined independently of the projection under test.
    fn points_within_30_km(origin: LatLon, n: usize, seed: u64) -> Vec<LatLon> {
        let g = Geodesic::wgs84();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let az: f64 = rng.random_range(-180.0..180.0);
                let s: f64 = 30_000.0 * rng.random::<f64>().sqrt();
                let (lat, lon): (f64, f64) = g.direct(origin.lat_deg, origin.lon_deg, az, s);
                LatLon::new(lat, lon)
            })
            .collect()
    }

    #[test]
    fn distances_agree_with_geodesics_within_half_a_metre_inside_30_km() {
        // Helsinki, Chicago, the equator and a far-north origin.
        for origin in [
            LatLon::new(60.17, 24.94),
            LatLon::new(41.88, -87.63),
            LatLon::new(0.0, 10.0),
            LatLon::new(69.65, 18.96),
        ] {
            let frame = LocalFrame::new(origin);
            let pts = points_within_30_km(origin, 400, 7);
            let mut worst = 0.0_f64;
            for (i, &p) in pts.iter().enumerate() {
                // From the origin.
                let d_local = frame.to_local(p).coords.norm();
                worst = worst.max((d_local - geodesic_m(origin, p)).abs());
                // Between pairs of sample points (up to 60 km apart).
                let q = pts[(i * 7 + 3) % pts.len()];
                let d_pair = (frame.to_local(p) - frame.to_local(q)).norm();
                worst = worst.max((d_pair - geodesic_m(p, q)).abs());
            }
            assert!(worst < 0.5, "origin {origin:?}: worst error {worst} m");
        }
    }

    #[test]
    fn origin_maps_to_zero_and_round_trips() {
        let origin = LatLon::new(60.17, 24.94);
        let frame = LocalFrame::new(origin);
        let o = frame.to_local(origin);
        assert!(o.coords.norm() < 1e-9);
        for p in points_within_30_km(origin, 200, 11) {
            let back = frame.to_geo(frame.to_local(p));
            let err_m = geodesic_m(p, back);
            assert!(err_m < 1e-6, "round trip error {err_m} m");
        }
    }

    #[test]
    fn axes_point_east_and_north() {
        let frame = LocalFrame::new(LatLon::new(60.0, 25.0));
        let east = frame.to_local(LatLon::new(60.0, 25.01));
        let north = frame.to_local(LatLon::new(60.01, 25.0));
        assert!(east.x > 500.0 && east.y.abs() < 5.0);
        assert!(north.y > 1000.0 && north.x.abs() < 1e-9);
    }
}
