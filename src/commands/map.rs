//! `loci map build`, `loci map stats` and `loci map compose`.

use crate::flags::GridArgs;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use loci_core::{GeoBox, PatchLandmarks};
use loci_osm::{BuildOptions, build_map};
use loci_registry::setup::load_map;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum MapCommand {
    /// Build a landmark map (.lmap) from an OpenStreetMap .osm.pbf file.
    Build(BuildArgs),
    /// Print the paper's dataset-table figures for a map.
    Stats(StatsArgs),
    /// Build a synthetic county from real maps: copies of the sources ("tiles") packed side
    /// by side, 200 m apart, never overlapping, until the extent reaches `--target-km2` and
    /// the map holds `--target-landmarks`. Geometry stays real (each landmark moved by its tile's offset).
    /// Tiles: copies of the source with the largest extent until the area target can be met,
    /// then of the densest source until the landmark target is. Names are made unique per
    /// copy: in the k-th copy (k ≥ 2) of a source the values of `name`, `short_name`,
    /// `addr:street`, `brand`, `operator`, `ref`, `inscription` and `description` get the
    /// suffix ` #k`; house numbers and landmarks without those keys are unchanged. Writes
    /// the map and `<output>.tiles.json` (every tile's source, copy, offset and extent).
    Compose(ComposeArgs),
}

#[derive(Args)]
pub struct ComposeArgs {
    /// Source maps: `.lmap` files or `.osm.pbf` files (built in memory), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "data/liechtenstein.osm.pbf,data/helsinki.osm.pbf"
    )]
    pub tiles: Vec<PathBuf>,
    #[command(flatten)]
    pub targets: loci_bench::ComposeTargets,
    /// Output map file.
    #[arg(short, long)]
    pub output: PathBuf,
}

fn compose(a: &ComposeArgs) -> Result<()> {
    let sources: Vec<PathBuf> = a
        .tiles
        .iter()
        .map(|t| loci_core::install::data_file(t))
        .collect();
    let tiles: Vec<(&str, &std::path::Path)> =
        sources.iter().map(|t| ("a tile", t.as_path())).collect();
    loci_core::io::refuse_output_over_inputs(&a.output, &tiles)?;
    let t0 = std::time::Instant::now();
    let (map, tiles) = loci_registry::setup::compose_map(&sources, &a.targets.options())?;
    map.save(&a.output)?;
    let side = a.output.with_extension("tiles.json");
    loci_core::io::write_json_atomically(&side, &tiles)
        .with_context(|| format!("cannot write {}", side.display()))?;
    let c = map.counts();
    eprintln!(
        "{}: {} tiles, {:.1} km², {} landmarks, {} unique tag bundles ({:.1} s); tiles in {}",
        a.output.display(),
        tiles.len(),
        c.area_km2,
        c.landmarks,
        c.unique_tag_bundles,
        t0.elapsed().as_secs_f64(),
        side.display()
    );
    Ok(())
}

#[derive(Args)]
pub struct BuildArgs {
    /// Input OpenStreetMap PBF file.
    pub pbf: PathBuf,
    /// Output map file.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Overhead-imagery extent W,S,E,N in degrees [default: the file's bounding box].
    #[arg(long, allow_hyphen_values = true)]
    pub bbox: Option<String>,
    /// Landmarks are kept in the extent grown by this fraction per side (docs/method.md: 0.1).
    #[arg(long, default_value_t = 0.1)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub margin_fraction: f64,
}

#[derive(Args)]
pub struct StatsArgs {
    /// Map file.
    pub map: PathBuf,
    /// Print exactly one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub grid: GridArgs,
}

/// Parses `W,S,E,N`.
pub fn parse_bbox(s: &str) -> Result<GeoBox> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--bbox {s:?}: expected four numbers W,S,E,N"))?;
    let [w, s_, e, n] = v[..] else {
        bail!(
            "--bbox {s:?}: expected four numbers W,S,E,N, got {}",
            v.len()
        );
    };
    let b = GeoBox {
        west_deg: w,
        south_deg: s_,
        east_deg: e,
        north_deg: n,
    };
    if !b.is_valid() {
        bail!("--bbox {s:?}: need W < E and S < N within [-180, 180] × [-90, 90]");
    }
    Ok(b)
}

/// Builds and saves a map; returns it for callers that continue with it.
pub fn build(args: &BuildArgs) -> Result<loci_core::LandmarkMap> {
    loci_core::io::refuse_output_over_inputs(&args.output, &[("the PBF argument", &args.pbf)])?;
    if args.pbf.is_dir() {
        bail!(
            "{} is a directory; give an .osm.pbf file",
            args.pbf.display()
        );
    }
    let bbox = args.bbox.as_deref().map(parse_bbox).transpose()?;
    if !(args.margin_fraction >= 0.0 && args.margin_fraction.is_finite()) {
        bail!(
            "--margin-fraction must be >= 0, got {}",
            args.margin_fraction
        );
    }
    let opts = BuildOptions {
        bbox,
        margin_fraction: args.margin_fraction,
    };
    let sp = loci_run::progress::spinner(&format!("reading {}", args.pbf.display()));
    let built = build_map(&args.pbf, &opts);
    sp.finish_and_clear();
    let (map, report) = built?;
    map.save(&args.output)?;
    let c = map.counts();
    let a = &report.assembly;
    eprintln!(
        "{}: {} nodes, {} ways, {} relations read",
        args.pbf.display(),
        report.nodes_read,
        report.ways_read,
        report.relations_read
    );
    eprintln!(
        "kept {} landmarks ({} points, {} polylines, {} polygons), {} unique tag bundles",
        c.landmarks, c.points, c.polylines, c.polygons, c.unique_tag_bundles
    );
    eprintln!(
        "dropped: {} outside the region, {} with no vocabulary tag, {} degenerate ways, {} multipolygons without a closed ring ({} unclosed rings, {} rings missing nodes, {} orphan holes); {} ways miss nodes",
        a.outside_region,
        a.empty_bundle,
        a.degenerate_ways,
        a.relations_without_polygon,
        a.unclosed_rings,
        a.rings_missing_nodes,
        a.orphan_inner_rings,
        a.ways_missing_nodes
    );
    for line in extent_warnings(&args.pbf, &args.output, &report, c.landmarks) {
        eprintln!("{line}");
    }
    eprintln!("wrote {}", args.output.display());
    Ok(map)
}

/// Area of a geographic box in km², in a frame at its centre.
fn area_km2(b: &GeoBox) -> f64 {
    let r = loci_osm::metric_extent(b, &loci_core::LocalFrame::new(b.centre()));
    r.width_m() * r.height_m() / 1e6
}

/// `b` as a `--bbox` argument, rounded outward to 1e-5° so it contains all of `b`.
fn bbox_arg(b: &GeoBox) -> String {
    // The tolerance keeps 1e-7-degree PBF coordinates such as 25.000400000000003 at 25.00040.
    let down = |v: f64| (v * 1e5 + 1e-6).floor() / 1e5;
    let up = |v: f64| (v * 1e5 - 1e-6).ceil() / 1e5;
    format!(
        "{:.5},{:.5},{:.5},{:.5}",
        down(b.west_deg),
        down(b.south_deg),
        up(b.east_deg),
        up(b.north_deg)
    )
}

/// A header box that leaves out this share of the landmark candidates is worth a warning.
const HEADER_LOSS_WARN_FRACTION: f64 = 0.05;
/// A `--bbox` whose share without any data is above this gets a note.
const EMPTY_BBOX_NOTE_FRACTION: f64 = 0.1;

/// Warnings about the extent a build used: a PBF header box that clips away much of the
/// data (issue 17, defect 11), or a `--bbox` that is mostly empty.
fn extent_warnings(
    pbf: &std::path::Path,
    output: &std::path::Path,
    report: &loci_osm::BuildReport,
    kept: usize,
) -> Vec<String> {
    let Some(data) = report.data_extent else {
        return Vec::new();
    };
    let e = &report.extent;
    let outside = report.assembly.outside_region;
    let candidates = outside + kept;
    let mut out = Vec::new();
    if report.extent_from == loci_osm::ExtentFrom::Header
        && candidates > 0
        && outside as f64 >= HEADER_LOSS_WARN_FRACTION * candidates as f64
    {
        out.push(format!(
            "WARNING: the PBF header's bounding box ({}, {:.3} km²) leaves out {outside} of {candidates} landmark candidates ({:.0} %): the data spans {} ({:.3} km²).\n         To keep them: loci map build {} -o {} --bbox {}",
            bbox_arg(e),
            area_km2(e),
            100.0 * outside as f64 / candidates as f64,
            bbox_arg(&data),
            area_km2(&data),
            pbf.display(),
            output.display(),
            bbox_arg(&data)
        ));
    }
    if report.extent_from == loci_osm::ExtentFrom::Bbox {
        let inter = GeoBox {
            west_deg: e.west_deg.max(data.west_deg),
            south_deg: e.south_deg.max(data.south_deg),
            east_deg: e.east_deg.min(data.east_deg),
            north_deg: e.north_deg.min(data.north_deg),
        };
        let covered = if inter.is_valid() {
            area_km2(&inter)
        } else {
            0.0
        };
        let total = area_km2(e);
        if total > 0.0 && covered < (1.0 - EMPTY_BBOX_NOTE_FRACTION) * total {
            out.push(format!(
                "note: {:.0} % of --bbox ({:.3} km²) lies outside the file's data ({}, {:.3} km²): cells and patches there will have no landmarks",
                100.0 * (1.0 - covered / total),
                total,
                bbox_arg(&data),
                area_km2(&data)
            ));
        }
    }
    out
}

#[derive(Serialize)]
struct Stats {
    source: String,
    landmarks: usize,
    unique_tag_bundles: usize,
    points: usize,
    polylines: usize,
    polygons: usize,
    area_km2: f64,
    patches: usize,
    patches_with_landmarks: usize,
    mean_landmarks_per_patch: f64,
    cells: usize,
    cell_grid: [usize; 2],
    patch_side_m: f64,
    cell_size_m: f64,
    origin_lat_deg: f64,
    origin_lon_deg: f64,
    extent_deg: [f64; 4],
}

fn stats(args: &StatsArgs) -> Result<()> {
    let map = load_map(&args.map)?;
    let patches = args.grid.patches(&map)?;
    let cells = args.grid.cells(&map)?;
    let members = PatchLandmarks::build(&map, &patches);
    let with = (0..patches.len())
        .filter(|&p| !members.by_patch.get(p).is_empty())
        .count();
    let c = map.counts();
    let e = map.extent_geo();
    let o = map.frame().origin();
    let s = Stats {
        source: map.source().to_owned(),
        landmarks: c.landmarks,
        unique_tag_bundles: c.unique_tag_bundles,
        points: c.points,
        polylines: c.polylines,
        polygons: c.polygons,
        area_km2: c.area_km2,
        patches: patches.len(),
        patches_with_landmarks: with,
        mean_landmarks_per_patch: members.by_patch.total() as f64 / patches.len() as f64,
        cells: cells.len(),
        cell_grid: [cells.cols, cells.rows],
        patch_side_m: patches.side_m(),
        cell_size_m: cells.cell_size_m,
        origin_lat_deg: o.lat_deg,
        origin_lon_deg: o.lon_deg,
        extent_deg: [e.west_deg, e.south_deg, e.east_deg, e.north_deg],
    };
    if args.json {
        println!("{}", serde_json::to_string(&s)?);
        return Ok(());
    }
    println!(
        "map                      {} ({})",
        args.map.display(),
        s.source
    );
    println!("landmarks                {}", s.landmarks);
    println!("unique tag bundles       {}", s.unique_tag_bundles);
    println!("  points                 {}", s.points);
    println!("  polylines              {}", s.polylines);
    println!("  polygons               {}", s.polygons);
    println!("area                     {:.2} km²", s.area_km2);
    println!(
        "patches                  {} of {} m ({} with landmarks, {:.1} landmarks per patch)",
        s.patches, s.patch_side_m, s.patches_with_landmarks, s.mean_landmarks_per_patch
    );
    println!(
        "cells                    {} ({} × {} of {} m)",
        s.cells, s.cell_grid[0], s.cell_grid[1], s.cell_size_m
    );
    println!(
        "extent                   W {:.5} S {:.5} E {:.5} N {:.5}; frame origin ({:.6}, {:.6})",
        e.west_deg, e.south_deg, e.east_deg, e.north_deg, o.lat_deg, o.lon_deg
    );
    Ok(())
}

pub fn run(cmd: MapCommand) -> Result<()> {
    match cmd {
        MapCommand::Build(a) => build(&a).map(|_| ()),
        MapCommand::Stats(a) => stats(&a),
        MapCommand::Compose(a) => compose(&a),
    }
}
