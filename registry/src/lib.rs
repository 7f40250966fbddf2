//! # loci-registry
//!
//! The component registry: every extractor, matcher, expert and filter a run can use, by
//! name — the built-ins and the plugins — with its options schema and its constructor.
//!
//! Each entry owns: a kind and a name (unique per kind), a one-line summary, its options
//! (a serde type for built-ins, the JSON schema a plugin reports for plugins) with their
//! defaults and one documentation line each, how command-line flags map onto those options,
//! and the code that builds it. Everything else asks the registry: the flags and Lua front
//! ends resolve a [`ComponentConfig`] here (unknown name → the known ones are listed;
//! unknown option → its key path), `loci plugin list` prints the entries, and a run builds
//! its components here. Adding a component is one registration
//! ([`Registry::register`]); no component name is spelled anywhere else.
//!
//! Plugin libraries are registered under the name they report (`loci plugin info`), from
//! `--plugin LIB` (or `plugins = { … }` in an experiment) and from every library in the
//! directories of `LOCI_PLUGIN_PATH` (colon-separated). Rules: names are unique per kind;
//! built-in names are reserved (a plugin on the search path that reuses one is skipped with a
//! warning and stays reachable by its path through the `plugin` component, which is how the
//! MSM expert's own plugin build is tested against the built-in); a library given explicitly
//! that clashes is an error naming both sources.

use crate::error::{Context, Result, bail, invalid};
use loci_config::{ComponentConfig, ExperimentConfig, ExpertConfig};
use loci_core::{CellGrid, Expert, Extractor, LandmarkMap, Matcher, PatchGrid, TagBundle};
use loci_plugin::PluginContext;
use loci_plugin::abi::Kind;
use loci_plugin_host::PluginLibrary;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Map, Value};
use std::any::{Any, TypeId};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

pub mod builtins;
pub mod error;
pub mod footprint;
mod host;
pub mod models;
mod plugins;
pub mod setup;

pub use error::RegistryError;
pub use loci_eval::runner::FilterStart;
pub use plugins::{build_plugin, resolve_plugin_options};
use plugins::{plugin_entry, same_file};

/// Whether a (resolved) filter configuration asks for the start pose: its `prior` option is
/// `"start"` (the built-in filters' and the particle plugin's option; a plugin filter that
/// wants the start declares the same option).
pub fn start_pose_wanted(filter: &ComponentConfig) -> bool {
    let prior = match filter.options.get("options") {
        // The `plugin` reference component nests the plugin's own options.
        Some(Value::Object(inner)) if filter.type_name == crate::builtins::names::PLUGIN => {
            inner.get("prior")
        }
        _ => filter.options.get("prior"),
    };
    prior.and_then(Value::as_str) == Some("start")
}

/// A filter factory (`loci_eval::FilterFactory`: one filter per path), shared.
pub type SharedFilterFactory = Arc<loci_eval::FilterFactory<'static>>;

/// What a constructor returns, by kind.
#[derive(Clone)]
pub enum Built {
    /// An expert.
    Expert(Arc<dyn Expert>),
    /// An extractor.
    Extractor(Arc<dyn Extractor>),
    /// A matcher.
    Matcher(Arc<dyn Matcher>),
    /// A filter factory.
    Filter(SharedFilterFactory),
}

/// Values built once per map and patch grid and shared by the components of one or several
/// runs on them (e.g. the MSM expert's landmark index), keyed by type. One `Shared` must not
/// serve two maps or grids (the demo keeps one for its methods; a run makes its own).
#[derive(Default)]
pub struct Shared {
    values: Mutex<HashMap<TypeId, Arc<dyn Any + Send + Sync>>>,
}

impl Shared {
    /// The shared `T`, made by `make` the first time (`make` must not use this `Shared`).
    pub fn get_or_insert<T: Any + Send + Sync>(&self, make: impl FnOnce() -> T) -> Arc<T> {
        // A poisoned lock means another constructor panicked; the map itself is intact.
        let mut m = self
            .values
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(v) = m.get(&TypeId::of::<T>())
            && let Ok(t) = v.clone().downcast::<T>()
        {
            return t;
        }
        let t = Arc::new(make());
        m.insert(TypeId::of::<T>(), t.clone());
        t
    }
}

/// Everything a constructor may use.
pub struct BuildContext<'a> {
    /// The registry (to build nested components, e.g. the MSM expert's matcher).
    pub registry: &'a Registry,
    /// The map.
    pub map: &'a Arc<LandmarkMap>,
    /// Its file, when it came from one (caches live beside it; plugins receive it).
    pub map_file: Option<&'a Path>,
    /// The patch grid every expert scores.
    pub patches: &'a PatchGrid,
    /// The filter's cell grid.
    pub grid: &'a CellGrid,
    /// The map's unique tag bundles, one allocation shared by every matcher and expert (a
    /// learned matcher prepares its map side for exactly this slice).
    pub bundles: Arc<Vec<TagBundle>>,
    /// What every plugin receives.
    pub plugin_context: PluginContext,
    /// Values shared between components and runs.
    pub shared: &'a Shared,
}

impl<'a> BuildContext<'a> {
    /// The context for `map` with these grids.
    pub fn new(
        registry: &'a Registry,
        map: &'a Arc<LandmarkMap>,
        map_file: Option<&'a Path>,
        patches: &'a PatchGrid,
        grid: &'a CellGrid,
        shared: &'a Shared,
    ) -> BuildContext<'a> {
        let bundles = shared.get_or_insert(|| BundlesOf(Arc::new(map.bundles().to_vec())));
        BuildContext {
            registry,
            map,
            map_file,
            patches,
            grid,
            bundles: bundles.0.clone(),
            plugin_context: PluginContext {
                map_path: map_file.map(Path::to_path_buf),
                patch_side_m: Some(patches.side_m()),
                patch_centres_m: patches.centres().iter().map(|c| [c.x, c.y]).collect(),
                cell_origin_m: Some([grid.origin_m.x, grid.origin_m.y]),
                cell_size_m: Some(grid.cell_size_m),
                cell_cols_rows: Some([grid.cols, grid.rows]),
                path_id: None,
                path_start_m: None,
            },
            shared,
        }
    }
}

struct BundlesOf(Arc<Vec<TagBundle>>);

/// The typed options of a built-in component: the one options type of its crate (serde
/// with defaults and `deny_unknown_fields`, a doc comment per field, `JsonSchema`), from
/// which the entry's defaults and documentation lines are derived
/// ([`loci_config::option_docs`]).
pub trait ComponentOptions:
    Serialize + DeserializeOwned + Default + schemars::JsonSchema + 'static
{
    /// Checks that need several options together, and resolves nested components; `at` is
    /// the key path of these options for messages.
    fn resolve(&mut self, registry: &Registry, at: &str) -> Result<()> {
        let _ = (registry, at);
        Ok(())
    }
}

type ResolveFn =
    dyn Fn(Map<String, Value>, &Registry, &str) -> Result<Map<String, Value>> + Send + Sync;
type BuildFn = dyn Fn(&Map<String, Value>, &BuildContext<'_>) -> Result<Built> + Send + Sync;

/// Where an entry comes from.
pub enum Origin {
    /// Built into this binary.
    BuiltIn,
    /// A plugin library.
    Plugin(Arc<PluginLibrary>),
    /// Registered while the process runs by the program that hosts the registry (a language
    /// binding: a Python function registered as an expert), named by that host.
    Host(String),
}

/// What [`Registry::register`] needs besides the options type and the constructor.
pub struct Spec {
    /// Its kind.
    pub kind: Kind,
    /// The name it is chosen by.
    pub name: &'static str,
    /// One line.
    pub summary: &'static str,
    /// Experts only: whether it reads the panorama's annotations (an extractor runs only
    /// when some expert does).
    pub needs_annotations: bool,
    /// Whether it is a simulator: it makes its observations from the ground truth (the
    /// true pose), so it is the only kind of component handed `true_position_m`, a run on
    /// recorded paths refuses it without `--allow-simulated-on-recorded`, and
    /// `summary.json` names it under `evaluation.truth_seen_by`.
    pub simulator: bool,
}

/// One registered component.
pub struct Entry {
    /// Its kind.
    pub kind: Kind,
    /// The name it is chosen by.
    pub name: String,
    /// One line.
    pub summary: String,
    /// Where it comes from.
    pub origin: Origin,
    /// Experts: whether it reads annotations.
    pub needs_annotations: bool,
    /// Whether it is a simulator (see [`Spec::simulator`]; a plugin by its manifest). For
    /// the `plugin` reference component it is decided per configuration by the library it
    /// names ([`Registry::is_simulator`]).
    pub simulator: bool,
    /// Its options at their defaults (`None` for a plugin that declares no schema).
    pub defaults: Option<Map<String, Value>>,
    /// One documentation line per option.
    pub docs: Vec<(String, String)>,
    resolve: Box<ResolveFn>,
    build: Box<BuildFn>,
}

impl Entry {
    /// `built in` or `plugin 0.1.0, target/release/libx.so`.
    pub fn origin(&self) -> String {
        match &self.origin {
            Origin::BuiltIn => "built in".into(),
            Origin::Plugin(l) => format!("plugin {}, {}", l.meta().version, l.path().display()),
            Origin::Host(by) => by.clone(),
        }
    }

    /// The entry as `loci plugin list --json` prints it.
    pub fn to_json(&self) -> Value {
        let (origin, library, version) = match &self.origin {
            Origin::BuiltIn => ("built-in", None, None),
            Origin::Plugin(l) => (
                "plugin",
                Some(l.path().display().to_string()),
                Some(l.meta().version.clone()),
            ),
            Origin::Host(by) => ("host", Some(by.clone()), None),
        };
        let mut v = serde_json::json!({
            "kind": self.kind.name(),
            "name": self.name,
            "origin": origin,
            "library": library,
            "version": version,
            "summary": self.summary,
            "options": self.defaults,
            "option_docs": self.docs.iter().map(|(k, d)| serde_json::json!({"name": k, "doc": d})).collect::<Vec<_>>(),
        });
        if let Some(o) = v.as_object_mut() {
            if self.kind == Kind::Expert {
                o.insert("needs_annotations".into(), self.needs_annotations.into());
            }
            o.insert("simulator".into(), self.simulator.into());
        }
        v
    }
}

/// The registry.
pub struct Registry {
    entries: Vec<Entry>,
}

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

/// `at.path` from a serde path (`.` is the root).
fn join_at(at: &str, path: &str) -> String {
    if path == "." || path.is_empty() {
        at.to_owned()
    } else if path.starts_with('[') {
        format!("{at}{path}")
    } else {
        format!("{at}.{path}")
    }
}

/// File-name prefix of the workspace's test-fixture plugins (`plugin/test-plugins/`).
const TEST_PLUGIN_PREFIX: &str = "libloci_test_plugin_";
/// The Python package's extension module (python/, `lib_loci.so`), which every workspace
/// build puts beside the plugins: a library, never a plugin.
const PYTHON_MODULE_PREFIX: &str = "lib_loci.";

/// Deserialises `options` into `O` strictly, with the key path in the error.
pub fn typed<O: DeserializeOwned>(options: &Map<String, Value>, at: &str) -> Result<O> {
    serde_path_to_error::deserialize(Value::Object(options.clone())).map_err(|e| {
        let path = e.path().to_string();
        crate::error::invalid!("at `{}`: {}", join_at(at, &path), e.inner())
    })
}

fn to_map<T: Serialize>(t: &T) -> Result<Map<String, Value>> {
    match serde_json::to_value(t)? {
        Value::Object(mut m) => {
            m.values_mut().for_each(shortest_f32);
            Ok(m)
        }
        other => bail!("options must serialise to an object, got {other}"),
    }
}

/// Rewrites every number that is an `f32` widened to `f64` (`0.8999999761581421`) as the
/// shortest decimal that reads back to the same `f32` (`0.9`), recursively, so printed
/// configurations and option lists show what was written. A number that is not exactly an
/// `f32` is left alone; the rewritten one deserialises to the same `f32`.
pub fn shortest_f32(v: &mut Value) {
    match v {
        Value::Number(n) if !(n.is_i64() || n.is_u64()) => {
            let Some(x) = n.as_f64() else { return };
            let f = x as f32;
            if !f.is_finite() || f64::from(f) != x {
                return;
            }
            if let Some(short) = format!("{f}")
                .parse::<f64>()
                .ok()
                .filter(|s| *s != x)
                .and_then(serde_json::Number::from_f64)
            {
                *n = short;
            }
        }
        Value::Array(a) => a.iter_mut().for_each(shortest_f32),
        Value::Object(m) => m.values_mut().for_each(shortest_f32),
        _ => {}
    }
}

impl Registry {
    /// An empty registry (tests; [`Registry::built_in`] is what runs use).
    pub fn empty() -> Registry {
        Registry {
            entries: Vec::new(),
        }
    }

    /// The built-ins alone.
    pub fn built_in() -> Registry {
        let mut r = Registry::empty();
        builtins::register_all(&mut r);
        r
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

    /// Registers a built-in component with options `O` and constructor `build`. A second
    /// entry of the same kind and name is refused.
    pub fn register<O, B>(&mut self, spec: Spec, build: B)
    where
        O: ComponentOptions,
        B: Fn(O, &BuildContext<'_>) -> Result<Built> + Send + Sync + 'static,
    {
        if self.position(spec.kind, spec.name).is_some() {
            // Built-in registrations are code in this binary; a clash is a bug caught by the
            // registry's tests, never input.
            eprintln!(
                "warning: {} `{}` registered twice; keeping the first",
                spec.kind.name(),
                spec.name
            );
            return;
        }
        let defaults = to_map(&O::default()).ok();
        let docs = match loci_config::option_docs::<O>() {
            Ok(d) => d.into_iter().map(|d| (d.key, d.doc)).collect(),
            // A bug in the built-in's options type, caught by the registry's tests.
            Err(e) => {
                eprintln!("warning: {} `{}`: {e}", spec.kind.name(), spec.name);
                Vec::new()
            }
        };
        let resolve = |options: Map<String, Value>, r: &Registry, at: &str| {
            let mut o: O = typed(&options, at)?;
            o.resolve(r, at)?;
            to_map(&o)
        };
        let build = move |options: &Map<String, Value>, ctx: &BuildContext<'_>| {
            let o: O = typed(options, "options")?;
            build(o, ctx)
        };
        self.entries.push(Entry {
            kind: spec.kind,
            name: spec.name.to_owned(),
            summary: spec.summary.to_owned(),
            origin: Origin::BuiltIn,
            needs_annotations: spec.needs_annotations,
            simulator: spec.simulator,
            defaults,
            docs,
            resolve: Box::new(resolve),
            build: Box::new(build),
        });
    }

    /// Registers every plugin library in `dir`; anything that is not one, or whose name is
    /// taken, is skipped with a warning. The workspace's deliberately broken test plugins
    /// (`libloci_test_plugin_*`, which a `cargo build` puts in `target/release`) are skipped
    /// silently: a search path is for components, and those are test fixtures (load one by
    /// path with `--plugin` to try it), and so is the Python package's extension module.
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
                    && !p.file_name().is_some_and(|n| {
                        let n = n.to_string_lossy();
                        n.starts_with(TEST_PLUGIN_PREFIX) || n.starts_with(PYTHON_MODULE_PREFIX)
                    })
            })
            .collect();
        files.sort();
        for f in files {
            if let Err(e) = self.add_library(&f) {
                eprintln!("warning: {PLUGIN_PATH_VAR}: skipped: {}", e.chain());
            }
        }
    }

    /// Opens `path` (ABI and options schema checked) and registers it under its name.
    pub fn add_library(&mut self, path: &Path) -> Result<&Entry> {
        let lib = Arc::new(PluginLibrary::open(path)?);
        let (kind, name) = (lib.kind(), lib.meta().name.clone());
        if let Some(e) = self
            .entries
            .iter()
            .find(|e| e.kind == kind && e.name == name)
        {
            if let Origin::Plugin(l) = &e.origin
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
        self.entries.push(plugin_entry(lib));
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
            .any(|e| e.kind == kind && matches!(e.origin, Origin::Plugin(_)))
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
            // Any library; its kind is checked when the component is built.
            return Ok(Arc::new(PluginLibrary::open(spec)?));
        }
        let name = spec.to_string_lossy();
        let e = self.get(kind, &name)?;
        match &e.origin {
            Origin::Plugin(l) => Ok(l.clone()),
            Origin::BuiltIn => bail!(
                "{} `{name}` is built in, not a plugin; choose it directly (e.g. `type = \"{name}\"` in Lua)",
                kind.name()
            ),
            Origin::Host(by) => bail!(
                "{} `{name}` is {by}, not a plugin; choose it directly (`{{\"type\": \"{name}\"}}`)",
                kind.name()
            ),
        }
    }

    /// `c` with its options validated strictly and completed with their defaults; `at` is
    /// its key path (`experts[2]`) for messages.
    pub fn resolve(&self, kind: Kind, c: &ComponentConfig, at: &str) -> Result<ComponentConfig> {
        let e = self
            .get(kind, &c.type_name)
            .map_err(|err| invalid!("at `{at}`: {}", err.chain()))?;
        let options = (e.resolve)(c.options.clone(), self, &join_at(at, "options"))?;
        Ok(ComponentConfig {
            type_name: c.type_name.clone(),
            options,
        })
    }

    /// Resolves every component of `config` in place (filter, extractor, experts), adds the
    /// default extractor when an expert needs annotations and none is given, and checks the
    /// configuration's numbers. What `loci print-config` prints and a run consumes.
    pub fn resolve_config(&self, config: &mut ExperimentConfig) -> Result<()> {
        config.check()?;
        config.filter = self.resolve(Kind::Filter, &config.filter, "filter")?;
        let mut needs_annotations = false;
        for (i, e) in config.experts.iter_mut().enumerate() {
            let at = format!("experts[{}]", i + 1);
            let r = self.resolve(Kind::Expert, &e.component(), &at)?;
            needs_annotations |= self.get(Kind::Expert, &r.type_name)?.needs_annotations;
            *e = ExpertConfig {
                type_name: r.type_name,
                weight: e.weight,
                options: r.options,
            };
        }
        if config.extractor.is_none() && needs_annotations {
            config.extractor = Some(ComponentConfig::new(loci_config::DEFAULT_EXTRACTOR));
        }
        if let Some(x) = &config.extractor {
            config.extractor = Some(self.resolve(Kind::Extractor, x, "extractor")?);
        }
        Ok(())
    }

    /// Whether component `c` of `kind` is a simulator (see [`Spec::simulator`]): its
    /// registration says so, or — for the `plugin` reference component — the manifest of the
    /// library it names.
    pub fn is_simulator(&self, kind: Kind, c: &ComponentConfig) -> Result<bool> {
        let e = self.get(kind, &c.type_name)?;
        if c.type_name == crate::builtins::names::PLUGIN
            && matches!(e.origin, Origin::BuiltIn)
            && let Some(Value::String(lib)) = c.options.get("library")
        {
            return Ok(self.plugin(kind, Path::new(lib))?.meta().simulator);
        }
        Ok(e.simulator)
    }

    /// Whether any expert of a (resolved) configuration reads annotations.
    pub fn needs_annotations(&self, config: &ExperimentConfig) -> bool {
        config.experts.iter().any(|e| {
            self.get(Kind::Expert, &e.type_name)
                .is_ok_and(|x| x.needs_annotations)
        })
    }

    fn build(&self, kind: Kind, c: &ComponentConfig, ctx: &BuildContext<'_>) -> Result<Built> {
        let e = self.get(kind, &c.type_name)?;
        (e.build)(&c.options, ctx)
            .with_context(|| format!("building {} `{}`", kind.name(), c.type_name))
    }

    /// Builds expert `c` (one instance per configuration and grids in `ctx.shared`).
    pub fn build_expert(
        &self,
        c: &ComponentConfig,
        ctx: &BuildContext<'_>,
    ) -> Result<Arc<dyn Expert>> {
        match self.build_shared(Kind::Expert, c, ctx)? {
            Built::Expert(e) => Ok(e),
            _ => bail!(
                "expert `{}`: its constructor built another kind",
                c.type_name
            ),
        }
    }

    /// Builds extractor `c` (one instance per configuration and grids in `ctx.shared`).
    pub fn build_extractor(
        &self,
        c: &ComponentConfig,
        ctx: &BuildContext<'_>,
    ) -> Result<Arc<dyn Extractor>> {
        match self.build_shared(Kind::Extractor, c, ctx)? {
            Built::Extractor(e) => Ok(e),
            _ => bail!(
                "extractor `{}`: its constructor built another kind",
                c.type_name
            ),
        }
    }

    /// Builds matcher `c`.
    pub fn build_matcher(
        &self,
        c: &ComponentConfig,
        ctx: &BuildContext<'_>,
    ) -> Result<Arc<dyn Matcher>> {
        match self.build(Kind::Matcher, c, ctx)? {
            Built::Matcher(m) => Ok(m),
            _ => bail!(
                "matcher `{}`: its constructor built another kind",
                c.type_name
            ),
        }
    }

    /// Builds filter `c` (a factory of one filter per path).
    pub fn build_filter(
        &self,
        c: &ComponentConfig,
        ctx: &BuildContext<'_>,
    ) -> Result<SharedFilterFactory> {
        match self.build(Kind::Filter, c, ctx)? {
            Built::Filter(f) => Ok(f),
            _ => bail!(
                "filter `{}`: its constructor built another kind",
                c.type_name
            ),
        }
    }
}

#[cfg(test)]
mod tests;
