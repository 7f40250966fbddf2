//! The grids of a configuration and map loading, shared by `map stats`, `run`, `demo`,
//! `fit-sigma` and `label`.

use crate::flags::GridArgs;
use anyhow::{Context, Result};
use loci_config::GridConfig;
use loci_core::grid::read_patch_centres;
use loci_core::{CellGrid, LandmarkMap, PatchGrid};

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

/// The filter's cell grid of `g` for `map`.
pub fn cells_of(g: &GridConfig, map: &LandmarkMap) -> Result<CellGrid> {
    Ok(CellGrid::covering(map.extent_m(), g.cell_size_m)?)
}

impl GridArgs {
    /// The patch grid for `map`.
    pub fn patches(&self, map: &LandmarkMap) -> Result<PatchGrid> {
        patches_of(&self.to_config(), map)
    }

    /// The filter's cell grid for `map`.
    pub fn cells(&self, map: &LandmarkMap) -> Result<CellGrid> {
        cells_of(&self.to_config(), map)
    }
}

/// Loads a map with the file name in the error.
pub fn load_map(path: &std::path::Path) -> Result<LandmarkMap> {
    Ok(LandmarkMap::load(path)?)
}
