//! `loci plugin info LIB`: what a plugin library is, checked the way a run would load it.

use anyhow::Result;
use clap::{Args, Subcommand};
use loci_plugin_host::PluginLibrary;
use loci_registry::{Origin, Registry};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum PluginCommand {
    /// Print a plugin's name, version, kind and ABI version (exit 1 with the reason when the
    /// file is not a compatible LOCI plugin).
    Info(InfoArgs),
    /// List every component a run can choose by name: the built-ins, the plugins in the
    /// directories of `LOCI_PLUGIN_PATH`, and those given with `--plugin`.
    List(ListArgs),
}

#[derive(Args)]
pub struct ListArgs {
    /// Plugin libraries to register (repeatable).
    #[arg(long = "plugin")]
    pub plugins: Vec<PathBuf>,
    /// Print one JSON array.
    #[arg(long)]
    pub json: bool,
    /// Print the options reference as Markdown (docs/options.md is this, for the built-ins).
    #[arg(long, conflicts_with = "json")]
    pub markdown: bool,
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
        PluginCommand::List(a) => {
            let r = Registry::new(&a.plugins)?;
            if a.markdown {
                print!("{}", crate::flag_config::options_markdown(&r));
            } else if a.json {
                let v: Vec<serde_json::Value> = r.entries().iter().map(|e| e.to_json()).collect();
                println!("{}", serde_json::to_string(&v)?);
            } else {
                for e in r.entries() {
                    let (origin, library) = match &e.origin {
                        Origin::BuiltIn => ("built in".to_owned(), String::new()),
                        Origin::Plugin(l) => (
                            format!("plugin {}", l.meta().version),
                            format!("  [{}]", l.path().display()),
                        ),
                        Origin::Host(by) => (by.clone(), String::new()),
                    };
                    println!(
                        "{:<10} {:<16} {:<14} {}{library}",
                        e.kind.name(),
                        e.name,
                        origin,
                        e.summary
                    );
                    for (k, doc) in &e.docs {
                        let default = e
                            .defaults
                            .as_ref()
                            .and_then(|d| d.get(k))
                            .map_or(String::new(), |v| format!(" = {v}"));
                        println!("{:<10}   {k}{default} — {doc}", "");
                    }
                }
            }
            Ok(())
        }
    }
}
