//! The road graph of a map: OSM `highway` polylines joined where they share a vertex.

use loci_core::{Geometry, LandmarkMap, PointM, RectM};
use std::collections::HashMap;

/// `highway` values that are not travelable ways (planned, disused, or areas/platforms).
pub const EXCLUDED_HIGHWAY_VALUES: [&str; 8] = [
    "proposed",
    "construction",
    "abandoned",
    "razed",
    "disused",
    "platform",
    "bus_stop",
    "elevator",
];

/// An undirected graph of road vertices (metres in the map frame) and segments.
#[derive(Clone, Debug, Default)]
pub struct RoadGraph {
    /// Vertex positions.
    pub nodes: Vec<PointM>,
    /// Adjacency: for each vertex, its neighbours.
    pub adjacency: Vec<Vec<u32>>,
}

impl RoadGraph {
    /// Builds the graph from the map's `highway` polylines (values in
    /// [`EXCLUDED_HIGHWAY_VALUES`] skipped). Ways are joined at vertices with bit-identical
    /// coordinates, which is exactly where they shared an OSM node. Segments with an end
    /// outside `bounds` are dropped, so every path stays on the filter grid.
    pub fn from_map(map: &LandmarkMap, bounds: &RectM) -> RoadGraph {
        let mut g = RoadGraph::default();
        let mut ids: HashMap<(u64, u64), u32> = HashMap::new();
        let mut id_of = |g: &mut RoadGraph, p: PointM| -> u32 {
            *ids.entry((p.x.to_bits(), p.y.to_bits()))
                .or_insert_with(|| {
                    g.nodes.push(p);
                    g.adjacency.push(Vec::new());
                    (g.nodes.len() - 1) as u32
                })
        };
        for l in map.landmarks() {
            let Geometry::Polyline(pts) = &l.geometry else {
                continue;
            };
            match map.bundle_of(l).get("highway") {
                Some(v) if !EXCLUDED_HIGHWAY_VALUES.contains(&v) => {}
                _ => continue,
            }
            for w in pts.windows(2) {
                if w[0] == w[1] || !bounds.contains(w[0]) || !bounds.contains(w[1]) {
                    continue;
                }
                let (a, b) = (id_of(&mut g, w[0]), id_of(&mut g, w[1]));
                if !g.adjacency[a as usize].contains(&b) {
                    g.adjacency[a as usize].push(b);
                    g.adjacency[b as usize].push(a);
                }
            }
        }
        g
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// True when the graph has no vertex.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Total length of all segments, metres.
    pub fn total_length_m(&self) -> f64 {
        let mut s = 0.0;
        for (a, nb) in self.adjacency.iter().enumerate() {
            for &b in nb {
                if (b as usize) > a {
                    s += (self.nodes[a] - self.nodes[b as usize]).norm();
                }
            }
        }
        s
    }

    /// Total length of the segments between vertices of `component`, metres.
    pub fn component_length_m(&self, component: &[u32]) -> f64 {
        let mut s = 0.0;
        for &a in component {
            for &b in &self.adjacency[a as usize] {
                if b > a {
                    s += (self.nodes[a as usize] - self.nodes[b as usize]).norm();
                }
            }
        }
        s
    }

    /// `n` points spread over the segments of the largest component, each segment chosen
    /// with probability proportional to its length and the point uniform along it (for
    /// calibration data at road positions).
    pub fn sample_points(&self, n: usize, rng: &mut impl rand::Rng) -> Vec<PointM> {
        let comp = self.largest_component();
        let segs: Vec<(PointM, PointM, f64)> = comp
            .iter()
            .flat_map(|&a| {
                self.adjacency[a as usize]
                    .iter()
                    .filter(move |&&b| b > a)
                    .map(move |&b| {
                        let (p, q) = (self.nodes[a as usize], self.nodes[b as usize]);
                        (p, q, (q - p).norm())
                    })
            })
            .collect();
        let mut cum = Vec::with_capacity(segs.len());
        let mut acc = 0.0;
        for s in &segs {
            acc += s.2;
            cum.push(acc);
        }
        if acc <= 0.0 {
            return Vec::new();
        }
        (0..n)
            .map(|_| {
                let u = rng.random::<f64>() * acc;
                let i = cum.partition_point(|&c| c <= u).min(segs.len() - 1);
                let (p, q, _) = segs[i];
                p + (q - p) * rng.random::<f64>()
            })
            .collect()
    }

    /// The vertices of the connected component with the largest total segment length.
    pub fn largest_component(&self) -> Vec<u32> {
        let mut comp = vec![u32::MAX; self.len()];
        let mut best: (f64, Vec<u32>) = (-1.0, Vec::new());
        for start in 0..self.len() {
            if comp[start] != u32::MAX {
                continue;
            }
            let mut members = vec![start as u32];
            comp[start] = start as u32;
            let mut len2 = 0.0;
            let mut i = 0;
            while i < members.len() {
                let a = members[i] as usize;
                for &b in &self.adjacency[a] {
                    len2 += (self.nodes[a] - self.nodes[b as usize]).norm();
                    if comp[b as usize] == u32::MAX {
                        comp[b as usize] = start as u32;
                        members.push(b);
                    }
                }
                i += 1;
            }
            if len2 > best.0 {
                best = (len2, members);
            }
        }
        best.1
    }
}
