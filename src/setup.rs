//! The grids the `--patch-*` / `--cell-size-m` flags give (the rules are
//! `loci_registry::setup`'s).

use crate::flags::GridArgs;
use anyhow::Result;
use loci_core::{CellGrid, LandmarkMap, PatchGrid};
use loci_registry::setup::{cells_of, patches_of};

impl GridArgs {
    /// The patch grid for `map`.
    pub fn patches(&self, map: &LandmarkMap) -> Result<PatchGrid> {
        Ok(patches_of(&self.to_config(), map)?)
    }

    /// The filter's cell grid for `map`.
    pub fn cells(&self, map: &LandmarkMap) -> Result<CellGrid> {
        Ok(cells_of(&self.to_config(), map)?)
    }
}
