//! Grid and patch options shared by `map stats`, `run` and `demo`.

use anyhow::{Context, Result};
use clap::Args;
use loci_core::grid::{DEFAULT_CELL_SIZE_M, DEFAULT_PATCH_SIDE_M, read_patch_centres};
use loci_core::{CellGrid, LandmarkMap, PatchGrid};
use std::path::PathBuf;

/// Patch and cell geometry.
#[derive(Args, Clone, Debug)]
pub struct GridArgs {
    /// Side of the square overhead patches, metres (paper: 640 px at zoom 20 ≈ 73 m).
    #[arg(long, default_value_t = DEFAULT_PATCH_SIDE_M)]
    pub patch_side_m: f64,
    /// Distance between patch centres, metres [default: half the side, 50 % overlap].
    #[arg(long)]
    pub patch_stride_m: Option<f64>,
    /// Patch centres from a file (VIGOR `satellite_<lat>_<lon>.png` names or `lat,lon`
    /// lines) instead of the lattice.
    #[arg(long)]
    pub patch_centres: Option<PathBuf>,
    /// Side of the histogram filter's cells, metres (paper: ~20 m).
    #[arg(long, default_value_t = DEFAULT_CELL_SIZE_M)]
    pub cell_size_m: f64,
}

impl GridArgs {
    /// The patch grid for `map`.
    pub fn patches(&self, map: &LandmarkMap) -> Result<PatchGrid> {
        match &self.patch_centres {
            Some(file) => {
                let centres = read_patch_centres(file, map.frame())?;
                Ok(PatchGrid::from_centres(centres, self.patch_side_m)
                    .with_context(|| format!("patch centres from {}", file.display()))?)
            }
            None => Ok(PatchGrid::lattice(
                map.extent_m(),
                self.patch_side_m,
                self.patch_stride_m.unwrap_or(0.5 * self.patch_side_m),
            )?),
        }
    }

    /// The filter's cell grid for `map`.
    pub fn cells(&self, map: &LandmarkMap) -> Result<CellGrid> {
        Ok(CellGrid::covering(map.extent_m(), self.cell_size_m)?)
    }
}

/// Loads a map with the file name in the error.
pub fn load_map(path: &std::path::Path) -> Result<LandmarkMap> {
    Ok(LandmarkMap::load(path)?)
}
