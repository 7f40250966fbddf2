//! A synthetic county from real maps: copies of real landmark maps ("tiles") placed side by
//! side in one local frame until the composite reaches a target area and landmark count —
//! the workload of `loci bench step` at the paper's largest scale (Veluwe: 628 km², ≥ 420k
//! landmarks).
//!
//! - Which tiles: copies of the source with the largest extent until the tiles' areas reach
//!   the target area, then copies of the source with the most landmarks per km² until the
//!   target landmark count is reached, then more of the source with the most named bundles
//!   per km² until the target number of unique bundles is reached (real maps are far sparser than Veluwe's 669
//!   landmarks per km² — Liechtenstein has 61, central Helsinki 5,300 —, so area and
//!   landmarks come from different sources).
//! - Where: guillotine packing into a strip of fixed width, each tile at the lowest free
//!   place that holds it (small tiles fill the space beside big ones), `gap_m` between
//!   tiles; nothing overlaps. Several strip widths are tried (√ of the target area, and
//!   multiples of the big tile's width) and the one with the smallest extent is kept.
//! - Geometry is real: every landmark keeps its source geometry in metres, moved by its
//!   tile's offset (the composite's frame is the first source's).
//! - Names are made unique per copy: in the k-th copy (k ≥ 2) of a source, the values of
//!   the free-text instance keys — `name`, `short_name`, `addr:street` (a street's name),
//!   `brand`, `operator`, `ref`, `inscription`, `description` — get the suffix ` #k` (e.g.
//!   `Rathaus` → `Rathaus #2`), so that a named place is not an exact duplicate of its
//!   original; house numbers stay numbers, and landmarks without such a key stay as they are
//!   (repeated `building=yes` is what real maps hold too).
//! - The composite stops growing once its extent reaches the target area and it holds the
//!   target number of landmarks.

use crate::error::EvalError;
use loci_core::{GeoBox, LandmarkInput, LandmarkMap, PointM, RectM, TagBundle, VectorM};

/// Keys whose values are made unique per copy.
pub const UNIQUE_PER_COPY_KEYS: [&str; 8] = [
    "name",
    "short_name",
    "addr:street",
    "brand",
    "operator",
    "ref",
    "inscription",
    "description",
];
/// Largest number of tiles a composite may have.
pub const MAX_TILES: usize = 10_000;

/// What to build.
#[derive(Clone, Debug, PartialEq)]
pub struct ComposeOptions {
    /// Target area of the composite's extent, km².
    pub target_km2: f64,
    /// Target number of landmarks.
    pub target_landmarks: usize,
    /// Target number of unique tag bundles (more tiles of the source with the most named
    /// bundles are added until it is reached).
    pub target_bundles: usize,
    /// Gap between tiles, metres.
    pub gap_m: f64,
    /// The most landmarks a composite may have: a plan that needs more to reach its targets
    /// (a large area from small sources) is refused, naming the target that drives it.
    pub max_landmarks: usize,
}

/// The default [`ComposeOptions::max_landmarks`]: 3.5 × the paper's largest map (Veluwe,
/// 420,000 landmarks), about 2 GB of matcher scores per panorama at the learned matcher.
pub const DEFAULT_MAX_LANDMARKS: usize = 1_500_000;

impl Default for ComposeOptions {
    /// The Veluwe figures of the paper's dataset table.
    fn default() -> Self {
        ComposeOptions {
            target_km2: 628.0,
            target_landmarks: 420_000,
            target_bundles: 120_000,
            gap_m: 200.0,
            max_landmarks: DEFAULT_MAX_LANDMARKS,
        }
    }
}

/// One placed tile.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Tile {
    /// Index of the source map.
    pub source: usize,
    /// Which copy of that source (0 = the original names).
    pub copy: usize,
    /// Offset added to the source's geometry, metres.
    pub offset_m: [f64; 2],
    /// The tile's extent in the composite, metres.
    pub extent_m: [f64; 4],
    /// Landmarks it holds.
    pub landmarks: usize,
}

fn renamed(tags: &TagBundle, copy: usize) -> TagBundle {
    if copy == 0 || !UNIQUE_PER_COPY_KEYS.iter().any(|k| tags.get(k).is_some()) {
        return tags.clone();
    }
    let suffix = format!(" #{}", copy + 1);
    TagBundle::pruned(tags.iter().map(|(k, v)| {
        if UNIQUE_PER_COPY_KEYS.contains(&k) {
            (k, format!("{v}{suffix}"))
        } else {
            (k, v.to_owned())
        }
    }))
}

/// Builds the composite (see the module docs). Errors on no sources, an empty source, bad
/// targets, or more than [`MAX_TILES`] tiles needed.
pub fn compose(
    sources: &[LandmarkMap],
    opts: &ComposeOptions,
) -> Result<(LandmarkMap, Vec<Tile>), EvalError> {
    check_inputs(sources, opts)?;
    let (mut order, biggest) = tile_order(sources, opts)?;
    add_named_copies(sources, opts, &mut order);
    let sum_lm: usize = order.iter().map(|&i| sources[i].landmarks().len()).sum();
    if sum_lm > opts.max_landmarks {
        return Err(EvalError::Compose(too_many_landmarks(
            sources, opts, &order, sum_lm,
        )));
    }
    let (places, sizes) = placement(sources, &order, biggest, opts)?;
    assemble(sources, &order, &places, &sizes, sum_lm)
}

/// Why a plan of `sum_lm` landmarks is refused: which target needs that many tiles.
fn too_many_landmarks(
    sources: &[LandmarkMap],
    opts: &ComposeOptions,
    order: &[usize],
    sum_lm: usize,
) -> String {
    let area_km2: f64 = order
        .iter()
        .map(|&i| sources[i].extent_m().area_m2() / 1e6)
        .sum();
    let driver = if sum_lm > opts.target_landmarks.saturating_mul(2) {
        let per_tile = area_km2 / order.len().max(1) as f64;
        if area_km2 >= opts.target_km2 && per_tile * 2.0 < opts.target_km2 {
            format!(
                "the area target {} km² with tiles of {per_tile:.1} km² on average",
                opts.target_km2
            )
        } else {
            format!("the unique-bundle target {}", opts.target_bundles)
        }
    } else {
        format!("the landmark target {}", opts.target_landmarks)
    };
    format!(
        "reaching the targets needs {} tiles and {sum_lm} landmarks ({driver}), more than the limit of {} landmarks; lower the targets (0 turns the landmark and bundle targets off) or raise --max-landmarks",
        order.len(),
        opts.max_landmarks
    )
}

/// Sources and targets a composite can be built from.
fn check_inputs(sources: &[LandmarkMap], opts: &ComposeOptions) -> Result<(), EvalError> {
    if sources.is_empty() {
        return Err(EvalError::Compose("no source maps".into()));
    }
    if !(opts.target_km2.is_finite() && opts.target_km2 > 0.0 && opts.target_km2 <= 100_000.0) {
        return Err(EvalError::Compose(format!(
            "target area {} km² is outside (0, 100000]",
            opts.target_km2
        )));
    }
    if !(opts.gap_m.is_finite() && opts.gap_m >= 0.0) {
        return Err(EvalError::Compose(format!(
            "gap {} m must be finite and ≥ 0",
            opts.gap_m
        )));
    }
    for (i, s) in sources.iter().enumerate() {
        if s.landmarks().is_empty() {
            return Err(EvalError::Compose(format!(
                "source {i} ({}) has no landmarks",
                s.source()
            )));
        }
    }
    Ok(())
}

/// Which tiles, in order (and the biggest source): the fewest copies of the biggest source
/// that, with the copies of the densest the landmark target then needs, reach the targets.
fn tile_order(
    sources: &[LandmarkMap],
    opts: &ComposeOptions,
) -> Result<(Vec<usize>, usize), EvalError> {
    let area = |i: usize| sources[i].extent_m().area_m2();
    let density = |i: usize| sources[i].landmarks().len() as f64 / area(i).max(1.0);
    let biggest = (0..sources.len())
        .max_by(|&a, &b| area(a).total_cmp(&area(b)).then(b.cmp(&a)))
        .ok_or_else(|| EvalError::Compose("no sources".into()))?;
    let densest = (0..sources.len())
        .max_by(|&a, &b| density(a).total_cmp(&density(b)).then(b.cmp(&a)))
        .ok_or_else(|| EvalError::Compose("no sources".into()))?;
    // The fewest big tiles whose area, with the dense tiles the landmark target then needs,
    // reaches the target area.
    let target_area_m2 = opts.target_km2 * 1e6;
    let lm = |i: usize| sources[i].landmarks().len();
    let mut order: Vec<usize> = Vec::new();
    for n_big in 0..=MAX_TILES {
        let n_dense = if biggest == densest {
            0
        } else {
            opts.target_landmarks
                .saturating_sub(n_big * lm(biggest))
                .div_ceil(lm(densest))
        };
        let a = n_big as f64 * area(biggest) + n_dense as f64 * area(densest);
        let l = n_big * lm(biggest) + n_dense * lm(densest);
        if a >= target_area_m2 && l >= opts.target_landmarks {
            if n_big + n_dense > MAX_TILES {
                break;
            }
            order.extend(std::iter::repeat_n(biggest, n_big));
            order.extend(std::iter::repeat_n(densest, n_dense));
            break;
        }
    }
    if order.is_empty() {
        return Err(EvalError::Compose(format!(
            "{MAX_TILES} tiles do not reach {} km² and {} landmarks",
            opts.target_km2, opts.target_landmarks
        )));
    }
    Ok((order, biggest))
}

/// More copies of the source richest in named bundles until the unique-bundle target is met.
fn add_named_copies(sources: &[LandmarkMap], opts: &ComposeOptions, order: &mut Vec<usize>) {
    let area = |i: usize| sources[i].extent_m().area_m2();
    // Unique bundles: the union of the unnamed bundles of the sources used, plus every named
    // bundle once per copy. More copies of the source with the most named bundles until the
    // target is met.
    let named = |b: &TagBundle| UNIQUE_PER_COPY_KEYS.iter().any(|k| b.get(k).is_some());
    let named_count: Vec<usize> = sources
        .iter()
        .map(|s| s.bundles().iter().filter(|b| named(b)).count())
        .collect();
    let estimate = |order: &[usize]| -> usize {
        let mut unnamed = std::collections::HashSet::new();
        let mut used = vec![false; sources.len()];
        for &i in order {
            used[i] = true;
        }
        for (s, _) in sources.iter().zip(&used).filter(|(_, u)| **u) {
            unnamed.extend(s.bundles().iter().filter(|b| !named(b)));
        }
        unnamed.len() + order.iter().map(|&i| named_count[i]).sum::<usize>()
    };
    // The source with the most named bundles per km² (adding area is what the other targets
    // already did).
    let per_area = |i: usize| named_count[i] as f64 / area(i).max(1.0);
    if let Some(richest) =
        (0..sources.len()).max_by(|&a, &b| per_area(a).total_cmp(&per_area(b)).then(b.cmp(&a)))
        && named_count[richest] > 0
    {
        while estimate(order) < opts.target_bundles && order.len() < MAX_TILES {
            order.push(richest);
        }
    }
}

/// Where each tile goes: the strip width with the smallest extent; the tiles' places and
/// sizes, in `order`.
#[allow(clippy::type_complexity)]
fn placement(
    sources: &[LandmarkMap],
    order: &[usize],
    biggest: usize,
    opts: &ComposeOptions,
) -> Result<(Vec<(f64, f64)>, Vec<(f64, f64)>), EvalError> {
    let sizes: Vec<(f64, f64)> = order
        .iter()
        .map(|&i| {
            (
                sources[i].extent_m().width_m(),
                sources[i].extent_m().height_m(),
            )
        })
        .collect();
    let widest = sizes.iter().map(|s| s.0).fold(0.0, f64::max);
    let big_w = sources[biggest].extent_m().width_m() + opts.gap_m;
    let mut widths = vec![(opts.target_km2 * 1e6).sqrt().max(widest)];
    for k in 1..=8 {
        widths.push((k as f64 * big_w - opts.gap_m).max(widest));
    }
    let mut best: Option<(f64, Vec<(f64, f64)>)> = None;
    for w in widths {
        let places = pack(&sizes, w, opts.gap_m).map_err(EvalError::Compose)?;
        let (mx, my) = places
            .iter()
            .zip(&sizes)
            .fold((0.0f64, 0.0f64), |(a, b), (p, s)| {
                (a.max(p.0 + s.0), b.max(p.1 + s.1))
            });
        let a = mx * my;
        if best.as_ref().is_none_or(|(b, _)| a < *b) {
            best = Some((a, places));
        }
    }
    let (_, places) = best.ok_or_else(|| EvalError::Compose("no packing".into()))?;
    Ok((places, sizes))
}

/// The composite map of the tiles at their places.
fn assemble(
    sources: &[LandmarkMap],
    order: &[usize],
    places: &[(f64, f64)],
    sizes: &[(f64, f64)],
    sum_lm: usize,
) -> Result<(LandmarkMap, Vec<Tile>), EvalError> {
    let mut copies = vec![0usize; sources.len()];
    let mut tiles: Vec<Tile> = Vec::new();
    let mut inputs: Vec<LandmarkInput> = Vec::with_capacity(sum_lm);
    let mut extent: Option<RectM> = None;
    for ((&si, &(x, y)), &(w, h)) in order.iter().zip(places).zip(sizes) {
        let src = &sources[si];
        let e = src.extent_m();
        let offset = VectorM::new(x - e.min.x, y - e.min.y);
        let copy = copies[si];
        copies[si] += 1;
        for l in src.landmarks() {
            inputs.push(LandmarkInput {
                osm: l.osm,
                geometry: l.geometry.translated(offset),
                tags: renamed(src.bundle_of(l), copy),
            });
        }
        let placed = RectM::new(PointM::new(x, y), PointM::new(x + w, y + h));
        extent = Some(match extent {
            None => placed,
            Some(u) => RectM::new(
                PointM::new(u.min.x.min(placed.min.x), u.min.y.min(placed.min.y)),
                PointM::new(u.max.x.max(placed.max.x), u.max.y.max(placed.max.y)),
            ),
        });
        tiles.push(Tile {
            source: si,
            copy,
            offset_m: [offset.x, offset.y],
            extent_m: [placed.min.x, placed.min.y, placed.max.x, placed.max.y],
            landmarks: src.landmarks().len(),
        });
    }
    let extent = extent.ok_or_else(|| EvalError::Compose("no tiles".into()))?;
    let frame = *sources[0].frame();
    let sw = frame.to_geo(extent.min);
    let ne = frame.to_geo(extent.max);
    let geo = GeoBox {
        west_deg: sw.lon_deg,
        south_deg: sw.lat_deg,
        east_deg: ne.lon_deg,
        north_deg: ne.lat_deg,
    };
    let names: Vec<&str> = sources.iter().map(|s| s.source()).collect();
    let source = format!("composite of {} tiles ({})", tiles.len(), names.join(", "));
    Ok((LandmarkMap::new(frame, geo, extent, source, inputs), tiles))
}

/// Guillotine packing of rectangles `(w, h)` into a strip of width `strip_w` (unbounded
/// height), in order, each at the free rectangle with the lowest bottom edge (then the
/// leftmost) that holds it plus `gap`; returns the south-west corners.
fn pack(sizes: &[(f64, f64)], strip_w: f64, gap: f64) -> Result<Vec<(f64, f64)>, String> {
    // Free rectangles (x0, y0, x1, y1); y1 may be infinite.
    let mut free: Vec<(f64, f64, f64, f64)> = vec![(0.0, 0.0, strip_w + gap, f64::INFINITY)];
    let mut out = Vec::with_capacity(sizes.len());
    for &(w, h) in sizes {
        let (gw, gh) = (w + gap, h + gap);
        let pick = free
            .iter()
            .enumerate()
            .filter(|(_, r)| r.2 - r.0 >= gw - 1e-9 && r.3 - r.1 >= gh - 1e-9)
            .min_by(|(_, a), (_, b)| a.1.total_cmp(&b.1).then(a.0.total_cmp(&b.0)))
            .map(|(i, _)| i)
            .ok_or_else(|| {
                format!("a {w:.0} m × {h:.0} m tile does not fit a {strip_w:.0} m strip")
            })?;
        let r = free.swap_remove(pick);
        out.push((r.0, r.1));
        // Right of the tile (its height), and below it (the rectangle's width).
        if r.2 - (r.0 + gw) > gap {
            free.push((r.0 + gw, r.1, r.2, r.1 + gh));
        }
        if r.3 - (r.1 + gh) > gap {
            free.push((r.0, r.1 + gh, r.2, r.3));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use loci_core::{Geometry, LatLon, LocalFrame, OsmKind, OsmRef};

    fn source(name: &str, n: usize, side_m: f64) -> LandmarkMap {
        let frame = LocalFrame::new(LatLon::new(47.0, 9.5));
        let inputs = (0..n)
            .map(|i| LandmarkInput {
                osm: OsmRef {
                    kind: OsmKind::Node,
                    id: i as i64,
                },
                geometry: Geometry::Point(PointM::new(
                    -side_m / 2.0 + side_m * (i as f64 + 0.5) / n as f64,
                    -side_m / 2.0 + 10.0,
                )),
                tags: if i % 2 == 0 {
                    TagBundle::pruned([
                        ("amenity", "cafe"),
                        ("name", format!("{name} {i}").as_str()),
                    ])
                } else {
                    TagBundle::pruned([("building", "yes")])
                },
            })
            .collect();
        let e = RectM::new(
            PointM::new(-side_m / 2.0, -side_m / 2.0),
            PointM::new(side_m / 2.0, side_m / 2.0),
        );
        LandmarkMap::new(
            frame,
            GeoBox {
                west_deg: 9.4,
                south_deg: 46.9,
                east_deg: 9.6,
                north_deg: 47.1,
            },
            e,
            name.into(),
            inputs,
        )
    }

    #[test]
    fn reaches_the_targets_without_overlap_keeping_geometry_and_making_names_unique() {
        let srcs = [source("A", 100, 1000.0), source("B", 50, 700.0)];
        let opts = ComposeOptions {
            target_km2: 8.0,
            target_landmarks: 900,
            target_bundles: 0,
            gap_m: 100.0,
            max_landmarks: DEFAULT_MAX_LANDMARKS,
        };
        let (m, tiles) = compose(&srcs, &opts).unwrap();
        let c = m.counts();
        assert!(c.area_km2 >= 8.0 && c.landmarks >= 900, "{c:?}");
        assert_eq!(
            c.landmarks,
            tiles.iter().map(|t| t.landmarks).sum::<usize>()
        );
        // No two tiles overlap.
        for (i, s) in tiles.iter().enumerate() {
            for t in &tiles[i + 1..] {
                let apart = s.extent_m[2] <= t.extent_m[0]
                    || t.extent_m[2] <= s.extent_m[0]
                    || s.extent_m[3] <= t.extent_m[1]
                    || t.extent_m[3] <= s.extent_m[1];
                assert!(apart, "{s:?} {t:?}");
            }
        }
        // Every landmark is its source's, moved by its tile's offset.
        let mut k = 0;
        for t in &tiles {
            let src = &srcs[t.source];
            for l in src.landmarks() {
                let got = &m.landmarks()[k];
                assert_eq!(
                    got.geometry,
                    l.geometry
                        .translated(VectorM::new(t.offset_m[0], t.offset_m[1]))
                );
                let (orig, new) = (src.bundle_of(l), m.bundle_of(got));
                match orig.get("name") {
                    Some(n) if t.copy > 0 => assert_eq!(
                        new.get("name"),
                        Some(format!("{n} #{}", t.copy + 1).as_str())
                    ),
                    _ => assert_eq!(orig, new),
                }
                k += 1;
            }
        }
        // Named bundles are unique per copy; unnamed ones are shared.
        let copies_a = tiles.iter().filter(|t| t.source == 0).count();
        let copies_b = tiles.iter().filter(|t| t.source == 1).count();
        assert_eq!(c.unique_tag_bundles, 1 + 50 * copies_a + 25 * copies_b);
        assert!(compose(&[], &opts).is_err());
        // A plan past the landmark limit is refused before anything is assembled, naming
        // the target that drives it (issue 28 item 14: 628 km² of 1.7 km² tiles).
        let e = compose(
            &srcs,
            &ComposeOptions {
                target_km2: 2000.0,
                target_landmarks: 0,
                max_landmarks: 10_000,
                ..opts.clone()
            },
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.contains("more than the limit of 10000 landmarks")
                && e.contains("the area target 2000 km²"),
            "{e}"
        );
        assert!(
            compose(
                &srcs[..1],
                &ComposeOptions {
                    target_km2: f64::NAN,
                    ..opts
                }
            )
            .is_err()
        );
    }
}
