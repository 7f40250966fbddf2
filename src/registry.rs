//! One name → factory registry for every component a run can use: the built-ins and the
//! plugins.
//!
//! Built-in components are registered by name with the code that builds them
//! ([`Factory::BuiltIn`]); plugin libraries are registered under the name they report
//! (`loci plugin info`), from `--plugin LIB` (or `plugins = { … }` in a Lua experiment) and
//! from every library in the directories of `LOCI_PLUGIN_PATH` (colon-separated). Wherever a
//! component is chosen by name — `--expert-plugin NAME`, `--extractor-plugin NAME`,
//! `--matcher-plugin NAME`, `type = "NAME"` in Lua — the name is looked up here, and an
//! unknown name lists every known component of that kind with where it comes from.
//!
//! Rules: names are unique per kind; built-in names are reserved (a plugin on the search path
//! that reuses one is skipped with a warning and stays reachable by its path, which is how
//! the MSM expert's own plugin build is tested against the built-in); a library given
//! explicitly that clashes is an error naming both sources.

use anyhow::{Result, bail};
use loci_plugin::PluginLibrary;
use loci_plugin::abi::Kind;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How a registered component is made.
pub enum Factory {
    /// Built into this binary; its options are the typed options of `run` / Lua.
    BuiltIn,
    /// A plugin library; its options are a JSON object it parses itself.
    Plugin(Arc<PluginLibrary>),
}

/// One registered component.
pub struct Entry {
    /// Its kind.
    pub kind: Kind,
    /// The name it is chosen by.
    pub name: String,
    /// One line.
    pub summary: String,
    /// How it is made.
    pub factory: Factory,
}

impl Entry {
    /// `built in` or `plugin 0.1.0, target/release/libx.so`.
    pub fn origin(&self) -> String {
        match &self.factory {
            Factory::BuiltIn => "built in".into(),
            Factory::Plugin(l) => format!("plugin {}, {}", l.meta().version, l.path().display()),
        }
    }
}

/// The registry.
pub struct Registry {
    entries: Vec<Entry>,
}

/// The built-in components: (kind, name, summary).
const BUILT_IN: &[(Kind, &str, &str)] = &[
    (
        Kind::Expert,
        "msm",
        "MSM expert: extractor → matcher → Hungarian patch scores → Gaussian likelihood (eq. 5)",
    ),
    (
        Kind::Expert,
        "oracle",
        "simulated position fix around the truth (a bound, not a method)",
    ),
    (
        Kind::Extractor,
        "simulated",
        "the VLM simulator (paper human-evaluation rates; needs true positions)",
    ),
    (
        Kind::Extractor,
        "replay",
        "stored annotations from an annotation JSONL file, by panorama id",
    ),
    (
        Kind::Extractor,
        "vlm",
        "a VLM over an OpenAI-compatible or Gemini HTTP API, asked live (loci extract + replay for evaluations)",
    ),
    (
        Kind::Matcher,
        "learned",
        "the learned correspondence classifier (default: the shipped Helsinki model)",
    ),
    (
        Kind::Matcher,
        "tag-similarity",
        "names, categories and house numbers (instance-level semantics)",
    ),
    (
        Kind::Matcher,
        "coarse",
        "category keys only (what a rasterized OSM map keeps)",
    ),
    (
        Kind::Filter,
        "histogram",
        "histogram Bayes filter over the cell grid",
    ),
];

/// The environment variable naming plugin directories.
pub const PLUGIN_PATH_VAR: &str = "LOCI_PLUGIN_PATH";

fn kind_plural(kind: Kind) -> String {
    format!("{}s", kind.name())
}

/// Whether `spec` names a file rather than a registered name: it has a directory part or a
/// library suffix, or a file of that name exists.
pub fn is_path(spec: &Path) -> bool {
    spec.components().count() > 1
        || spec
            .extension()
            .is_some_and(|e| e == std::env::consts::DLL_EXTENSION)
        || spec.is_file()
}

impl Registry {
    /// The built-ins alone.
    pub fn built_in() -> Registry {
        Registry {
            entries: BUILT_IN
                .iter()
                .map(|&(kind, name, summary)| Entry {
                    kind,
                    name: name.into(),
                    summary: summary.into(),
                    factory: Factory::BuiltIn,
                })
                .collect(),
        }
    }

    /// The built-ins, the libraries of `LOCI_PLUGIN_PATH` and then `libraries` (an error in
    /// one of those stops here, naming it).
    pub fn new(libraries: &[PathBuf]) -> Result<Registry> {
        let mut r = Registry::built_in();
        if let Some(dirs) = std::env::var_os(PLUGIN_PATH_VAR) {
            for dir in std::env::split_paths(&dirs) {
                r.scan_dir(&dir);
            }
        }
        for lib in libraries {
            r.add_library(lib)?;
        }
        Ok(r)
    }

    /// Registers every plugin library in `dir`; anything that is not one, or whose name is
    /// taken, is skipped with a warning.
    pub fn scan_dir(&mut self, dir: &Path) {
        let Ok(read) = std::fs::read_dir(dir) else {
            eprintln!(
                "warning: {PLUGIN_PATH_VAR}: cannot read directory {}",
                dir.display()
            );
            return;
        };
        let mut files: Vec<PathBuf> = read
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.is_file()
                    && p.extension()
                        .is_some_and(|e| e == std::env::consts::DLL_EXTENSION)
            })
            .collect();
        files.sort();
        for f in files {
            if let Err(e) = self.add_library(&f) {
                eprintln!("warning: {PLUGIN_PATH_VAR}: skipped: {e:#}");
            }
        }
    }

    /// Opens `path` (ABI checked) and registers it under its name.
    pub fn add_library(&mut self, path: &Path) -> Result<&Entry> {
        let lib = PluginLibrary::open(path)?;
        let (kind, name) = (lib.kind(), lib.meta().name.clone());
        if let Some(e) = self
            .entries
            .iter()
            .find(|e| e.kind == kind && e.name == name)
        {
            if let Factory::Plugin(l) = &e.factory
                && same_file(l.path(), path)
            {
                let i = self.position(kind, &name).unwrap_or(0);
                return Ok(&self.entries[i]);
            }
            bail!(
                "{}: {} `{name}` is already registered ({}); load this library by its path instead",
                path.display(),
                kind.name(),
                e.origin()
            );
        }
        self.entries.push(Entry {
            kind,
            name,
            summary: lib.meta().description.clone(),
            factory: Factory::Plugin(Arc::new(lib)),
        });
        let i = self.entries.len() - 1;
        Ok(&self.entries[i])
    }

    fn position(&self, kind: Kind, name: &str) -> Option<usize> {
        self.entries
            .iter()
            .position(|e| e.kind == kind && e.name == name)
    }

    /// Every entry, built-ins first, then plugins in the order registered.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// The entry `name` of `kind`; an unknown name lists the known ones.
    pub fn get(&self, kind: Kind, name: &str) -> Result<&Entry> {
        match self.position(kind, name) {
            Some(i) => Ok(&self.entries[i]),
            None => bail!(
                "unknown {} `{name}`; known {}: {}",
                kind.name(),
                kind_plural(kind),
                self.known(kind)
            ),
        }
    }

    /// `msm (built in), oracle (built in), road-prior (plugin 0.1.0, …)`, or a hint when
    /// there are none.
    pub fn known(&self, kind: Kind) -> String {
        let v: Vec<String> = self
            .entries
            .iter()
            .filter(|e| e.kind == kind)
            .map(|e| format!("{} ({})", e.name, e.origin()))
            .collect();
        let mut s = v.join(", ");
        if !self
            .entries
            .iter()
            .any(|e| e.kind == kind && matches!(e.factory, Factory::Plugin(_)))
        {
            s.push_str(&format!(
                "; no {} plugins registered (load one with --plugin LIB, `plugins = {{ … }}` in Lua, or {PLUGIN_PATH_VAR})",
                kind.name()
            ));
        }
        s
    }

    /// The plugin library that `spec` names: a path (opened, any name) or a registered
    /// plugin name. A built-in name is an error that says how to choose the built-in.
    pub fn plugin(&self, kind: Kind, spec: &Path) -> Result<Arc<PluginLibrary>> {
        if is_path(spec) {
            return Ok(Arc::new(PluginLibrary::open(spec)?));
        }
        let name = spec.to_string_lossy();
        let e = self.get(kind, &name)?;
        match &e.factory {
            Factory::Plugin(l) => Ok(l.clone()),
            Factory::BuiltIn => bail!(
                "{} `{name}` is built in, not a plugin; choose it directly (e.g. `type = \"{name}\"` in Lua)",
                kind.name()
            ),
        }
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_names_list_the_known_ones_with_their_origin() {
        let r = Registry::built_in();
        let e = r.get(Kind::Expert, "msn").err().map(|e| e.to_string());
        let e = e.unwrap_or_default();
        assert!(e.contains("unknown expert `msn`"), "{e}");
        assert!(e.contains("msm (built in), oracle (built in)"), "{e}");
        assert!(e.contains("no expert plugins registered"), "{e}");
        assert!(r.get(Kind::Matcher, "coarse").is_ok());
        assert!(r.get(Kind::Expert, "coarse").is_err());
    }

    #[test]
    fn a_built_in_name_is_not_a_plugin() {
        let r = Registry::built_in();
        let e = r.plugin(Kind::Expert, Path::new("oracle")).err();
        let e = e.map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("expert `oracle` is built in"), "{e}");
    }

    #[test]
    fn paths_and_names_are_told_apart() {
        assert!(is_path(Path::new("target/release/libx.so")));
        assert!(is_path(Path::new(&format!(
            "libx.{}",
            std::env::consts::DLL_EXTENSION
        ))));
        assert!(!is_path(Path::new("road-prior")));
    }

    #[test]
    fn a_missing_library_is_named() {
        let mut r = Registry::built_in();
        let e = r.add_library(Path::new("/nonexistent/libnope.so")).err();
        let e = e.map(|e| e.to_string()).unwrap_or_default();
        assert!(
            e.contains("/nonexistent/libnope.so: no such plugin file"),
            "{e}"
        );
    }
}
