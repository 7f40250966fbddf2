//! The grids of a configuration (the default grid rule) and map loading, shared by `map
//! stats`, `run`, `demo`, `fit-sigma`, `label` and the benches.

use crate::error::{Context, Result};
use loci_config::GridConfig;
use loci_core::grid::read_patch_centres;
use loci_core::{CellGrid, LandmarkMap, PatchGrid};
use std::path::{Path, PathBuf};

/// The patch grid of `g` for `map`: the lattice over the map's extent, or the centres of
/// `g.patch_centres`.
pub fn patches_of(g: &GridConfig, map: &LandmarkMap) -> Result<PatchGrid> {
    match &g.patch_centres {
        Some(file) => {
            let centres = read_patch_centres(file, map.frame())?;
            Ok(PatchGrid::from_centres(centres, g.patch_side_m)
                .with_context(|| format!("patch centres from {}", file.display()))?)
        }
        None => Ok(PatchGrid::lattice(
            map.extent_m(),
            g.patch_side_m,
            g.patch_stride_m.unwrap_or(0.5 * g.patch_side_m),
        )?),
    }
}

/// The filter's cell grid of `g` for `map`: by default a quarter of the patch side on the
/// patch lattice (every patch exactly 4 × 4 cells); explicit patch centres, an odd stride or
/// an explicit `cell_size_m` cover the map's extent instead.
pub fn cells_of(g: &GridConfig, map: &LandmarkMap) -> Result<CellGrid> {
    match g.cell_size_m {
        None => {
            let patches = patches_of(g, map)?;
            match CellGrid::on_patch_lattice(&patches) {
                Some(c) => Ok(c),
                None => Ok(CellGrid::covering(map.extent_m(), 0.25 * g.patch_side_m)?),
            }
        }
        Some(cs) => Ok(CellGrid::covering(map.extent_m(), cs)?),
    }
}

/// What an explicit, non-aligned cell size costs, for a note before a run: `None` when the
/// cells are on the patch lattice.
pub fn cell_alignment_note(g: &GridConfig, grid: &CellGrid, patches: &PatchGrid) -> Option<String> {
    g.cell_size_m?;
    if let Some(aligned) = CellGrid::on_patch_lattice(patches)
        && aligned == *grid
    {
        return None;
    }
    let uncovered = loci_core::CellPatchMap::build(grid, patches).uncovered_cells();
    Some(format!(
        "note: {} m cells are not on the {} m patch lattice: patches cover cells unevenly (a patch edge splits cells) and {uncovered} of {} cells lie under no patch and get −∞ from every observation; the default (no --cell-size-m: a quarter of the side on the lattice, {} m) has neither",
        grid.cell_size_m,
        patches.side_m(),
        grid.len(),
        0.25 * patches.side_m()
    ))
}

/// Loads a map with the file name in the error; a map in an older format (no checksum) is
/// loaded with a warning that says how to rebuild it.
pub fn load_map(path: &std::path::Path) -> Result<LandmarkMap> {
    let map = LandmarkMap::load(path)?;
    if map.format_version() < loci_core::map::MAP_FORMAT_VERSION {
        eprintln!(
            "warning: {} is map format {} (no checksum, so damage cannot be detected); rebuild it with `loci map build` to get format {}",
            path.display(),
            map.format_version(),
            loci_core::map::MAP_FORMAT_VERSION
        );
    }
    Ok(map)
}

/// Reads a source map: an `.lmap`, or an `.osm.pbf` built in memory with the default options
/// (10 % margin, no bounding box).
pub fn read_source(path: &Path) -> Result<LandmarkMap> {
    if !path.to_string_lossy().ends_with(".pbf") {
        return load_map(path);
    }
    let opts = loci_osm::BuildOptions {
        bbox: None,
        margin_fraction: 0.1,
    };
    let (map, _) = loci_osm::build_map(path, &opts)?;
    Ok(map)
}

/// The composite county of `tiles` (source maps, see [`read_source`]) for `options`, without
/// writing it; targets the machine's memory cannot hold are refused first
/// ([`crate::footprint::check`]).
pub fn compose_map(
    tiles: &[PathBuf],
    options: &loci_eval::compose::ComposeOptions,
) -> Result<(LandmarkMap, Vec<loci_eval::compose::Tile>)> {
    let sources = tiles
        .iter()
        .map(|p| read_source(p).with_context(|| format!("source map {}", p.display())))
        .collect::<Result<Vec<_>>>()?;
    crate::footprint::check(&sources, options)?;
    Ok(loci_eval::compose::compose(&sources, options)?)
}
