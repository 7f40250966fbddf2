//! # loci-plugin-host
//!
//! The host's side of the plugin ABI: open a library with `libloading`, check its ABI version
//! before anything else, read its info, configure instances, and use them through the core
//! traits.
//!
//! Key design decision: **the loader is a crate of its own.** Plugin authors depend on
//! `loci-plugin` (the ABI, the wire types and the export macros) and never link `libloading`
//! or this crate; only the `loci` binary (and the fuzz checks) load plugins.
//!
//! Invariant: every instance holds an `Arc` of its library, so a library is never unloaded
//! while an instance made from it is alive.

#![allow(unsafe_code)] // Calls into the loaded library through its checked function table.

mod elf;
mod instance;
mod library;
mod manifest;

use elf::check_elf;
pub use instance::{PluginExpert, PluginExtractor, PluginFilter, PluginMatcher};
pub use library::PluginLibrary;
pub use manifest::{SchemaError, parse_options_schema};

use loci_plugin::abi::{ABI_MAJOR, ABI_VERSION, Kind};
use std::path::PathBuf;

/// Errors loading or configuring a plugin. Each names the library file.
#[derive(Debug, thiserror::Error)]
pub enum PluginError {
    /// No file at the path.
    #[error("{}: no such plugin file", path.display())]
    NotFound {
        /// The path.
        path: PathBuf,
    },
    /// The file is not a loadable library.
    #[error("{}: not a loadable plugin library: {message}", path.display())]
    NotALibrary {
        /// The path.
        path: PathBuf,
        /// The loader's message.
        message: String,
    },
    /// A required symbol is missing.
    #[error("{}: not a LOCI plugin: symbol `{symbol}` is missing", path.display())]
    MissingSymbol {
        /// The path.
        path: PathBuf,
        /// The symbol.
        symbol: String,
    },
    /// The plugin was built against another ABI major version.
    #[error(
        "{}: plugin ABI version {}.{} is incompatible with this host's {}.{} (rebuild the plugin against loci-plugin {}.x)",
        path.display(), found >> 16, found & 0xffff, ABI_VERSION >> 16, ABI_VERSION & 0xffff, ABI_MAJOR
    )]
    AbiMismatch {
        /// The path.
        path: PathBuf,
        /// The plugin's version word.
        found: u32,
    },
    /// The plugin's info is malformed or of an unknown kind.
    #[error("{}: bad plugin info: {message}", path.display())]
    BadInfo {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The plugin is of another kind than asked for.
    #[error("{}: plugin `{name}` is {} {found}, not {} {}", path.display(), article(found), article(expected.name()), expected.name())]
    WrongKind {
        /// The path.
        path: PathBuf,
        /// Its name.
        name: String,
        /// Asked for.
        expected: Kind,
        /// What it is.
        found: &'static str,
    },
    /// `configure` failed.
    #[error("{}: plugin `{name}` failed to configure: {message}", path.display())]
    Configure {
        /// The path.
        path: PathBuf,
        /// Its name.
        name: String,
        /// The plugin's message.
        message: String,
    },
}

fn article(word: &str) -> &'static str {
    if word.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    }
}

/// What `loci plugin info` prints.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct PluginMeta {
    /// Registry name.
    pub name: String,
    /// The plugin's own version.
    pub version: String,
    /// Kind.
    pub kind: &'static str,
    /// ABI version as `major.minor`.
    pub abi_version: String,
    /// One line.
    pub description: String,
    /// The options it accepts, `{"name": {"default": …, "doc": …}}`, when it declares them
    /// (ABI 1.1 `loci_plugin_options_schema`); `None` when it declares none.
    pub options_schema: Option<serde_json::Map<String, serde_json::Value>>,
    /// Whether its manifest (ABI 1.2 `loci_plugin_manifest`) declares it a simulator; false
    /// without a manifest. Only a simulator is handed the true pose of a panorama.
    pub simulator: bool,
}
