//! The road prior as an expert plugin: a robot driving on roads is near a road, so patches
//! whose centre is far from every OSM road (a landmark tagged `highway=*` with a polyline
//! geometry) are less likely: `ll = −min(d, cap_m)² / (2 σ²)`, d the distance from the patch
//! centre to the nearest road segment. This is the strong prior of Zhou et al. that the LOCI
//! paper removed; as a plugin it can be switched on and tempered per experiment.
//!
//! Options (strict): `sigma_m` (default 15), `cap_m` (default 60).

use loci_core::{ComponentError, Evidence, Expert, Geometry, LandmarkMap, Observation, PointM};
use loci_plugin::{Configure, PluginConfig};
use serde::{Deserialize, Serialize};

/// The expert: a per-patch log-likelihood computed once at configuration.
pub struct RoadPrior {
    ll: Vec<f32>,
    sigma_m: f64,
    roads: usize,
}

/// The plugin's options; their doc comments and defaults are its schema.
#[derive(Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RoadPriorOptions {
    /// σ of the Gaussian in the distance to the nearest road, metres.
    pub sigma_m: f64,
    /// Distances are capped here (patches farther from every road), metres.
    pub cap_m: f64,
}

impl Default for RoadPriorOptions {
    fn default() -> Self {
        RoadPriorOptions {
            sigma_m: 15.0,
            cap_m: 60.0,
        }
    }
}

/// Distance from `p` to the segment `a–b`.
fn segment_distance(p: PointM, a: PointM, b: PointM) -> f64 {
    let ab = b - a;
    let t = if ab.norm_squared() > 0.0 {
        ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// Road segments bucketed on a square grid of side `cell_m` for nearest-road queries.
struct Buckets {
    cell_m: f64,
    map: std::collections::HashMap<(i64, i64), Vec<(PointM, PointM)>>,
}

impl Buckets {
    fn new(segments: &[(PointM, PointM)], cell_m: f64) -> Buckets {
        let mut map: std::collections::HashMap<(i64, i64), Vec<(PointM, PointM)>> =
            Default::default();
        for &(a, b) in segments {
            let (x0, x1) = (a.x.min(b.x), a.x.max(b.x));
            let (y0, y1) = (a.y.min(b.y), a.y.max(b.y));
            let c = |v: f64| (v / cell_m).floor() as i64;
            for i in c(x0)..=c(x1) {
                for j in c(y0)..=c(y1) {
                    map.entry((i, j)).or_default().push((a, b));
                }
            }
        }
        Buckets { cell_m, map }
    }

    /// Distance to the nearest segment, or `cap` when none is within it.
    fn nearest(&self, p: PointM, cap: f64) -> f64 {
        let r = (cap / self.cell_m).ceil() as i64;
        let (ci, cj) = (
            (p.x / self.cell_m).floor() as i64,
            (p.y / self.cell_m).floor() as i64,
        );
        let mut best = cap;
        for i in ci - r..=ci + r {
            for j in cj - r..=cj + r {
                if let Some(segs) = self.map.get(&(i, j)) {
                    for &(a, b) in segs {
                        best = best.min(segment_distance(p, a, b));
                    }
                }
            }
        }
        best
    }
}

impl Configure for RoadPrior {
    fn options_schema() -> Result<String, String> {
        loci_plugin::options_schema::<RoadPriorOptions>()
    }
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: RoadPriorOptions = config.options()?;
        if !(o.sigma_m > 0.0 && o.cap_m > 0.0) {
            return Err(format!(
                "sigma_m and cap_m must be > 0, got {} and {}",
                o.sigma_m, o.cap_m
            ));
        }
        let path = config
            .context
            .map_path
            .as_ref()
            .ok_or("the context names no map file (`map_path`)")?;
        let map = LandmarkMap::load(path).map_err(|e| e.to_string())?;
        let mut segments = Vec::new();
        let mut roads = 0;
        for l in map.landmarks() {
            let is_road = map.bundles()[l.bundle as usize].get("highway").is_some();
            if let (true, Geometry::Polyline(pts)) = (is_road, &l.geometry) {
                roads += 1;
                segments.extend(pts.windows(2).map(|w| (w[0], w[1])));
            }
        }
        if segments.is_empty() {
            return Err(format!(
                "{}: the map has no roads (highway polylines)",
                path.display()
            ));
        }
        let buckets = Buckets::new(&segments, o.cap_m.max(10.0));
        let s2 = 2.0 * o.sigma_m * o.sigma_m;
        let ll = config
            .context
            .patch_centres_m
            .iter()
            .map(|&[x, y]| {
                let d = buckets.nearest(PointM::new(x, y), o.cap_m);
                (-(d * d) / s2) as f32
            })
            .collect();
        Ok(RoadPrior {
            ll,
            sigma_m: o.sigma_m,
            roads,
        })
    }
}

impl Expert for RoadPrior {
    fn name(&self) -> &str {
        "road-prior"
    }
    fn describe(&self) -> String {
        format!("road-prior({} roads, σ = {} m)", self.roads, self.sigma_m)
    }
    fn patches(&self) -> usize {
        self.ll.len()
    }
    fn log_likelihood(
        &self,
        _observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        if patch_ll.len() != self.ll.len() {
            return Err(ComponentError::new(
                "road-prior",
                format!(
                    "{} patches expected, buffer has {}",
                    self.ll.len(),
                    patch_ll.len()
                ),
            ));
        }
        patch_ll.copy_from_slice(&self.ll);
        Ok(Evidence::Informative)
    }
}

loci_plugin::export_expert!(
    RoadPrior,
    "road-prior",
    env!("CARGO_PKG_VERSION"),
    "road prior: patches near OSM roads are more likely (Zhou et al.)"
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_distance_and_buckets_agree_with_brute_force() {
        let segs = vec![
            (PointM::new(0.0, 0.0), PointM::new(100.0, 0.0)),
            (PointM::new(50.0, -50.0), PointM::new(50.0, 80.0)),
        ];
        let b = Buckets::new(&segs, 20.0);
        for &(x, y) in &[(10.0, 5.0), (60.0, 30.0), (200.0, 200.0), (-10.0, -10.0)] {
            let p = PointM::new(x, y);
            let brute = segs
                .iter()
                .map(|&(a, c)| segment_distance(p, a, c))
                .fold(60.0, f64::min);
            assert!((b.nearest(p, 60.0) - brute).abs() < 1e-9, "{x},{y}");
        }
        assert!(
            (segment_distance(PointM::new(10.0, 5.0), segs[0].0, segs[0].1) - 5.0).abs() < 1e-12
        );
    }
}
