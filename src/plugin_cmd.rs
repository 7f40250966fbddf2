//! `loci plugin info LIB`: what a plugin library is, checked the way a run would load it.

use anyhow::Result;
use clap::{Args, Subcommand};
use loci_plugin::PluginLibrary;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum PluginCommand {
    /// Print a plugin's name, version, kind and ABI version (exit 1 with the reason when the
    /// file is not a compatible LOCI plugin).
    Info(InfoArgs),
}

#[derive(Args)]
pub struct InfoArgs {
    /// The plugin library (`.so`).
    pub library: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

pub fn run(c: PluginCommand) -> Result<()> {
    match c {
        PluginCommand::Info(a) => {
            let lib = PluginLibrary::open(&a.library)?;
            let m = lib.meta();
            if a.json {
                println!("{}", serde_json::to_string(m)?);
            } else {
                println!("name         {}", m.name);
                println!("version      {}", m.version);
                println!("kind         {}", m.kind);
                println!("abi version  {}", m.abi_version);
                println!("description  {}", m.description);
                println!("library      {}", a.library.display());
            }
            Ok(())
        }
    }
}
