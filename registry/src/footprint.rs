//! An up-front estimate of the memory a composite map and a run over it need, so that a
//! target larger than the machine allows is refused before anything is built.

use crate::error::Result;
use loci_core::{Geometry, LandmarkMap};
use loci_eval::compose::ComposeOptions;

/// Bytes of one landmark beyond its vertices (struct, index entry, bundle id).
const LANDMARK_OVERHEAD_BYTES: f64 = 96.0;
/// Bytes per vertex (two f64).
const VERTEX_BYTES: f64 = 16.0;
/// Bytes per cell of one run: log-weights, a scratch copy, the cell → patch lists (16
/// patches of 4 bytes on the patch lattice), per worker buffers.
const CELL_BYTES: f64 = 4.0 + 4.0 + 64.0 + 8.0;
/// Bytes per patch: centre, landmark lists, per-expert log-likelihood buffers.
const PATCH_BYTES: f64 = 16.0 + 48.0 + 16.0;
/// Bytes per unique bundle of the learned matcher's map side (a 256-d f32 embedding plus
/// features).
const BUNDLE_BYTES: f64 = 1400.0;

fn vertices(g: &Geometry) -> usize {
    match g {
        Geometry::Point(_) => 1,
        Geometry::Polyline(v) => v.len(),
        Geometry::Polygons(ps) => ps
            .iter()
            .map(|p| p.exterior.len() + p.holes.iter().map(Vec::len).sum::<usize>())
            .sum(),
    }
}

/// Estimated bytes of the composite for `opts` and a run over it (18.25 m cells, 36.5 m
/// patch stride).
pub fn estimate_bytes(sources: &[LandmarkMap], opts: &ComposeOptions) -> f64 {
    let (mut lm, mut vx, mut bundles, mut area) = (0usize, 0usize, 0usize, 0.0f64);
    for s in sources {
        lm += s.landmarks().len();
        vx += s
            .landmarks()
            .iter()
            .map(|l| vertices(&l.geometry))
            .sum::<usize>();
        bundles += s.bundles().len();
        area += s.counts().area_km2;
    }
    let lm = lm.max(1) as f64;
    let per_landmark = LANDMARK_OVERHEAD_BYTES + VERTEX_BYTES * vx as f64 / lm;
    // Copies needed for both targets.
    let copies = (opts.target_landmarks as f64 / lm)
        .max(opts.target_km2 / area.max(1e-9))
        .max(1.0);
    let landmarks = copies * lm;
    let cells = opts.target_km2 * 1e6 / (18.25 * 18.25);
    let patches = opts.target_km2 * 1e6 / (36.5 * 36.5);
    landmarks * per_landmark
        + cells * CELL_BYTES
        + patches * PATCH_BYTES
        + copies * bundles as f64 * BUNDLE_BYTES
}

/// Refuses a target whose estimate exceeds what this process may allocate
/// ([`loci_core::memory::check`]), with the figures.
pub fn check(sources: &[LandmarkMap], opts: &ComposeOptions) -> Result<()> {
    loci_core::memory::check(
        &format!(
            "a composite of {} km² with {} landmarks (map, cells, patches, the matcher's map side)",
            opts.target_km2, opts.target_landmarks
        ),
        estimate_bytes(sources, opts),
        "lower --target-km2 / --target-landmarks",
    )?;
    Ok(())
}

/// The peak resident set size of this process so far, MB (`VmHWM` of /proc/self/status).
pub fn peak_rss_mb() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// The current resident set size of this process, MB (`VmRSS` of /proc/self/status).
pub fn current_rss_mb() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}
