//! `loci wag patches`: the overhead patches of a map in the order the WAG expert expects its
//! patch embeddings — what a user's own encoder must embed, row by row.

use crate::flags::GridArgs;
use crate::setup::load_map;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum WagCommand {
    /// Write the map's patch centres in patch order (`patch,lat_deg,lon_deg,x_m,y_m`): row i
    /// of the patch-embeddings `.npy` must be the embedding of the overhead crop centred at
    /// row i, `--patch-side-m` a side, north up.
    Patches(PatchesArgs),
}

#[derive(Args)]
pub struct PatchesArgs {
    /// Map file.
    #[arg(long)]
    pub map: PathBuf,
    /// Output CSV.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub grid: GridArgs,
}

pub fn run(c: WagCommand) -> Result<()> {
    match c {
        WagCommand::Patches(a) => {
            let map = load_map(&a.map)?;
            let patches = a.grid.patches(&map)?;
            if let Some(dir) = a.output.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            loci_core::io::write_atomically(&a.output, |w| {
                writeln!(w, "patch,lat_deg,lon_deg,x_m,y_m")?;
                for (i, c) in patches.centres().iter().enumerate() {
                    let g = map.frame().to_geo(*c);
                    writeln!(w, "{i},{},{},{},{}", g.lat_deg, g.lon_deg, c.x, c.y)?;
                }
                Ok(())
            })
            .with_context(|| format!("cannot write {}", a.output.display()))?;
            eprintln!(
                "wrote {} patch centres ({} m patches) to {}",
                patches.len(),
                patches.side_m(),
                a.output.display()
            );
            Ok(())
        }
    }
}
