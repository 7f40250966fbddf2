//! Lua experiment files: `loci run EXPERIMENT.lua [--dry-run]` and `loci print-config
//! EXPERIMENT.lua`.
//!
//! A script returns a plain table, in the Cartographer manner: components are chosen by
//! `type = "name"` next to their options, and an experiment is a small delta over a base,
//! `return merge(include "base.lua", { output = "out/coarse", experts = { … } })`.
//! `include` (relative to the including file) returns the included script's table, a cycle
//! is an error naming the chain, and `merge(a, b)` deep-merges `b` into a copy of `a`
//! (tables recursively, lists and values replaced). The table is then parsed **strictly**
//! into [`ExperimentFile`] (every key known, every `type` a known component — an error
//! lists the known ones) and converted into the same [`RunArgs`] the command line fills,
//! starting from the same defaults. Fusion rules: each expert's `weight` (its exponent in
//! the product of experts) and, optionally, `fusion = { rule = function(step) … end }`, called
//! per step with per-expert summaries (`step.experts[i].name`, `.informative`, `.max_ll`,
//! `.mean_ll`, `step.annotations`, `step.step`, `step.path_id`) and returning a table of
//! weights by expert name (experts it does not name keep their `weight`).

use crate::components::{
    AggregationKind, ExtractorKind, MatcherKind, MissingKind, ObservationSource,
};
use crate::registry::Registry;
use crate::run_cmd::{PriorKind, RunArgs};
use anyhow::{Context, Result, bail};
use clap::Parser;
use loci_eval::runner::{FusionRule, StepContext};
use loci_plugin::abi::Kind;
use mlua::{Function, Lua, LuaSerdeExt, RegistryKey, Table, Value};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The top-level table of an experiment.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// A name for logs.
    #[serde(default)]
    pub name: Option<String>,
    /// The landmark map (`.lmap`, from `loci map build`).
    pub map: PathBuf,
    /// The path set (from `loci paths`).
    pub paths: PathBuf,
    /// Output directory.
    pub output: PathBuf,
    /// Patch and cell grids.
    #[serde(default)]
    pub grid: GridTable,
    /// The filter.
    #[serde(default)]
    pub filter: FilterTable,
    /// Where annotations come from (default: the simulator).
    #[serde(default)]
    pub extractor: Option<ExtractorEntry>,
    /// Plugin libraries to register by the name they report, so that `type = "NAME"` can
    /// choose them (paths relative to the working directory, like every other path).
    #[serde(default)]
    pub plugins: Vec<PathBuf>,
    /// The experts of the product (empty: odometry only).
    #[serde(default)]
    pub experts: Vec<ExpertEntry>,
    /// Fusion options besides the per-expert weights (`rule`, a Lua function, is taken out
    /// before parsing).
    #[serde(default)]
    pub fusion: FusionTable,
    /// Spacing of the mass-within curves, metres (default 10).
    #[serde(default)]
    pub curve_step_m: Option<f64>,
}

/// `grid = { … }`.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GridTable {
    /// Patch side, metres.
    pub patch_side_m: Option<f64>,
    /// Patch stride, metres.
    pub patch_stride_m: Option<f64>,
    /// Patch centres file.
    pub patch_centres: Option<PathBuf>,
    /// Cell side, metres.
    pub cell_size_m: Option<f64>,
}

/// `filter = { type = "histogram", … }`.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FilterTable {
    /// Only `"histogram"`.
    #[serde(rename = "type")]
    pub kind: Option<String>,
    /// Motion blur, m/√m.
    pub sigma_n_m_per_sqrt_m: Option<f64>,
    /// `"uniform"` or `"start"`.
    pub prior: Option<String>,
    /// σ of the start prior, metres.
    pub prior_sigma_m: Option<f64>,
}

/// `fusion = { … }`.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FusionTable {
    /// Set when the script gave a `rule` function (for printing only).
    #[serde(default)]
    pub rule: Option<String>,
}

/// `extractor = { type = …, … }`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ExtractorTable {
    /// The VLM simulator.
    Simulated {
        /// Seed.
        seed: Option<u64>,
        /// Mean annotations per panorama.
        mean_annotations: Option<f64>,
        /// Share of valid annotations.
        p_valid: Option<f64>,
        /// Probability of noise in a read name.
        p_name_noise: Option<f64>,
    },
    /// Stored annotations.
    Replay {
        /// The annotation JSONL file.
        annotations: PathBuf,
        /// `"error"` or `"empty"`.
        missing: Option<String>,
    },
    /// An extractor plugin.
    Plugin {
        /// The library.
        library: PathBuf,
        /// Its options.
        #[serde(default)]
        options: Option<serde_json::Value>,
    },
    /// A VLM asked live.
    Vlm {
        /// The backend config (JSON).
        config: PathBuf,
        /// The panorama images (directory or CSV).
        panoramas: Option<PathBuf>,
    },
}

/// `matcher = { type = …, … }` of an MSM expert.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MatcherTable {
    /// The learned classifier (default model: the shipped one).
    Learned {
        /// Model weights.
        model: Option<PathBuf>,
        /// Embeddings for file-encoder models.
        embeddings: Option<PathBuf>,
    },
    /// Names, categories, house numbers.
    TagSimilarity {},
    /// Category keys only.
    Coarse {},
    /// A matcher plugin.
    Plugin {
        /// A registered plugin name or a library path.
        library: PathBuf,
        /// Its options.
        #[serde(default)]
        options: Option<serde_json::Value>,
    },
}

/// One entry of `experts = { … }`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ExpertTable {
    /// The MSM expert.
    Msm {
        /// Its matcher (default: learned).
        matcher: Option<MatcherTable>,
        /// Matching threshold.
        threshold: Option<f32>,
        /// σ_l of eq. 5.
        sigma_l: Option<f64>,
        /// `"sum"`, `"max"` or `"log-odds"`.
        aggregation: Option<String>,
        /// Exponent in the product of experts (default 1).
        weight: Option<f32>,
    },
    /// The simulated position fix.
    Oracle {
        /// σ, metres.
        sigma_m: Option<f64>,
        /// Exponent in the product of experts.
        weight: Option<f32>,
    },
    /// An expert plugin.
    Plugin {
        /// A registered plugin name or a library path.
        library: PathBuf,
        /// Its options.
        #[serde(default)]
        options: Option<serde_json::Value>,
        /// Exponent in the product of experts.
        weight: Option<f32>,
    },
}

/// A plugin chosen by its registered name: `{ type = "road-prior", options = { … }, weight
/// = 0.5 }` (`weight` only for experts).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct NamedTable {
    /// The registered name.
    #[serde(rename = "type")]
    pub name: String,
    /// Its options, a table the plugin parses itself.
    #[serde(default)]
    pub options: Option<serde_json::Value>,
    /// Exponent in the product of experts (experts only).
    #[serde(default)]
    pub weight: Option<f32>,
}

/// Reads a table whose `type` is one of `built_in` into `B`, any other into a [`NamedTable`]
/// (resolved later against the registry).
fn built_in_or_named<'de, D, B>(d: D, built_in: &[&str]) -> Result<Result<B, NamedTable>, D::Error>
where
    D: serde::Deserializer<'de>,
    B: serde::de::DeserializeOwned,
{
    use serde::de::Error;
    let v = serde_json::Value::deserialize(d)?;
    let ty = match v.get("type") {
        Some(serde_json::Value::String(t)) => t.clone(),
        Some(_) => return Err(D::Error::custom("`type` must be a string")),
        None => return Err(D::Error::custom("missing `type`")),
    };
    if built_in.contains(&ty.as_str()) {
        serde_json::from_value::<B>(v)
            .map(Ok)
            .map_err(|e| D::Error::custom(format!("type = {ty:?}: {e}")))
    } else {
        serde_json::from_value::<NamedTable>(v)
            .map(Err)
            .map_err(|e| D::Error::custom(format!("type = {ty:?} (a plugin): {e}")))
    }
}

/// One entry of `experts`: a built-in expert table or a plugin chosen by name.
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum ExpertEntry {
    /// `msm`, `oracle` or `plugin`.
    BuiltIn(ExpertTable),
    /// A registered plugin.
    Named(NamedTable),
}

impl<'de> Deserialize<'de> for ExpertEntry {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(
            match built_in_or_named::<D, ExpertTable>(d, &["msm", "oracle", "plugin"])? {
                Ok(b) => ExpertEntry::BuiltIn(b),
                Err(n) => ExpertEntry::Named(n),
            },
        )
    }
}

/// `extractor`: a built-in extractor table or a plugin chosen by name.
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum ExtractorEntry {
    /// `simulated`, `replay` or `plugin`.
    BuiltIn(ExtractorTable),
    /// A registered plugin.
    Named(NamedTable),
}

impl<'de> Deserialize<'de> for ExtractorEntry {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(
            match built_in_or_named::<D, ExtractorTable>(
                d,
                &["simulated", "replay", "plugin", "vlm"],
            )? {
                Ok(b) => ExtractorEntry::BuiltIn(b),
                Err(n) => ExtractorEntry::Named(n),
            },
        )
    }
}

/// A loaded script: its parsed table, the files it read, and the Lua state holding its
/// fusion rule.
pub struct LoadedExperiment {
    /// The parsed table.
    pub file: ExperimentFile,
    /// Every script read, in order (the top one first).
    pub sources: Vec<PathBuf>,
    rule: Option<(Lua, RegistryKey)>,
}

fn lua_err(e: mlua::Error) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// Runs one script file and returns its value.
fn eval_file(lua: &Lua, path: &Path) -> mlua::Result<Value> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| mlua::Error::runtime(format!("cannot read {}: {e}", path.display())))?;
    lua.load(&text)
        .set_name(format!("@{}", path.display()))
        .eval()
}

fn deep_copy(lua: &Lua, v: &Value) -> mlua::Result<Value> {
    match v {
        Value::Table(t) => {
            let out = lua.create_table()?;
            for pair in t.pairs::<Value, Value>() {
                let (k, v) = pair?;
                out.raw_set(k, deep_copy(lua, &v)?)?;
            }
            Ok(Value::Table(out))
        }
        other => Ok(other.clone()),
    }
}

fn is_list(t: &Table) -> bool {
    t.raw_len() > 0
}

fn merge_into(lua: &Lua, base: &Table, delta: &Table) -> mlua::Result<()> {
    for pair in delta.pairs::<Value, Value>() {
        let (k, v) = pair?;
        match (&v, base.raw_get::<Value>(k.clone())?) {
            // An empty table clears a list (`experts = {}`) and leaves an option table as is.
            (Value::Table(dt), Value::Table(bt)) if !is_list(dt) && !is_list(&bt) => {
                merge_into(lua, &bt, dt)?;
            }
            _ => base.raw_set(k, deep_copy(lua, &v)?)?,
        }
    }
    Ok(())
}

/// `experts[0].threshold` → `experts[1].threshold` (Lua lists count from 1).
fn lua_indices(path: &str) -> String {
    let mut out = String::new();
    let mut rest = path;
    while let Some(i) = rest.find('[') {
        out.push_str(&rest[..=i]);
        rest = &rest[i + 1..];
        let j = rest.find(']').unwrap_or(rest.len());
        match rest[..j].parse::<usize>() {
            Ok(n) => out.push_str(&(n + 1).to_string()),
            Err(_) => out.push_str(&rest[..j]),
        }
        rest = &rest[j..];
    }
    out.push_str(rest);
    out
}

/// For an "unknown field `k`" error, where `k = …` is written: ` (written at a.lua:7)`.
/// The parsed table no longer knows its lines, so this looks for the key in the sources.
fn locate_unknown_key(message: &str, sources: &[PathBuf]) -> String {
    let Some(rest) = message.strip_prefix("unknown field `").or_else(|| {
        message
            .find("unknown field `")
            .map(|i| &message[i + "unknown field `".len()..])
    }) else {
        return String::new();
    };
    let Some(key) = rest.split('`').next() else {
        return String::new();
    };
    let mut at = Vec::new();
    for src in sources {
        let Ok(text) = std::fs::read_to_string(src) else {
            continue;
        };
        for (n, line) in text.lines().enumerate() {
            let code = line.split("--").next().unwrap_or("");
            let mut from = 0;
            while let Some(i) = code[from..].find(key) {
                let start = from + i;
                let end = start + key.len();
                let before_ok = code[..start]
                    .chars()
                    .next_back()
                    .is_none_or(|c| !(c.is_alphanumeric() || c == '_'));
                let after = code[end..].trim_start();
                if before_ok && after.starts_with('=') && !after.starts_with("==") {
                    at.push(format!("{}:{}", src.display(), n + 1));
                    break;
                }
                from = end;
            }
        }
    }
    if at.is_empty() {
        String::new()
    } else {
        format!(" (written at {})", at.join(", "))
    }
}

/// Loads `path`: runs it with `include` and `merge` defined, checks that it returns a
/// table, takes out the fusion rule, and parses the rest strictly.
pub fn load(path: &Path) -> Result<LoadedExperiment> {
    let lua = Lua::new();
    let stack: Arc<Mutex<Vec<PathBuf>>> = Arc::new(Mutex::new(vec![path.to_owned()]));
    let sources: Arc<Mutex<Vec<PathBuf>>> = Arc::new(Mutex::new(vec![path.to_owned()]));
    {
        let (stack, sources) = (stack.clone(), sources.clone());
        let include = lua
            .create_function(move |lua, name: String| {
                let current = stack
                    .lock()
                    .map_err(|_| mlua::Error::runtime("include stack poisoned"))?
                    .last()
                    .cloned()
                    .unwrap_or_default();
                let dir = current.parent().map(Path::to_path_buf).unwrap_or_default();
                let target = dir.join(&name);
                {
                    let st = stack
                        .lock()
                        .map_err(|_| mlua::Error::runtime("include stack poisoned"))?;
                    let canon =
                        |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_owned());
                    if st.iter().any(|p| canon(p) == canon(&target)) {
                        let chain: Vec<String> = st
                            .iter()
                            .chain(std::iter::once(&target))
                            .map(|p| p.display().to_string())
                            .collect();
                        return Err(mlua::Error::runtime(format!(
                            "cyclic include: {}",
                            chain.join(" → ")
                        )));
                    }
                }
                if !target.is_file() {
                    return Err(mlua::Error::runtime(format!(
                        "include {name:?}: no file {}",
                        target.display()
                    )));
                }
                if let Ok(mut s) = stack.lock() {
                    s.push(target.clone());
                }
                if let Ok(mut s) = sources.lock() {
                    s.push(target.clone());
                }
                let v = eval_file(lua, &target);
                if let Ok(mut s) = stack.lock() {
                    s.pop();
                }
                let v = v?;
                if !v.is_table() {
                    return Err(mlua::Error::runtime(format!(
                        "{} must return a table, it returned {}",
                        target.display(),
                        v.type_name()
                    )));
                }
                Ok(v)
            })
            .map_err(lua_err)?;
        lua.globals().set("include", include).map_err(lua_err)?;
        let merge = lua
            .create_function(|lua, (a, b): (Table, Table)| {
                let out = deep_copy(lua, &Value::Table(a))?;
                if let Value::Table(t) = &out {
                    merge_into(lua, t, &b)?;
                }
                Ok(out)
            })
            .map_err(lua_err)?;
        lua.globals().set("merge", merge).map_err(lua_err)?;
    }
    let value = eval_file(&lua, path).map_err(lua_err)?;
    let Value::Table(table) = value else {
        bail!(
            "{} must return a table (the experiment), it returned {}",
            path.display(),
            value.type_name()
        );
    };
    // The rule is a function: keep it in the registry, mark it for printing.
    let mut rule = None;
    if let Ok(Value::Table(f)) = table.raw_get::<Value>("fusion")
        && let Ok(Value::Function(func)) = f.raw_get::<Value>("rule")
    {
        let key = lua.create_registry_value(func).map_err(lua_err)?;
        f.raw_set("rule", "<lua function>").map_err(lua_err)?;
        rule = Some(key);
    }
    let sources = sources.lock().map(|s| s.clone()).unwrap_or_default();
    let de = mlua::serde::Deserializer::new(Value::Table(table));
    let file: ExperimentFile = serde_path_to_error::deserialize(de).map_err(|e| {
        let at = lua_indices(&e.path().to_string());
        let inner = e.inner().to_string();
        anyhow::anyhow!(
            "{}: {}{inner}{}",
            path.display(),
            if at == "." {
                String::new()
            } else {
                format!("at `{at}`: ")
            },
            locate_unknown_key(&inner, &sources)
        )
    })?;
    Ok(LoadedExperiment {
        file,
        sources,
        rule: rule.map(|k| (lua, k)),
    })
}

/// The library of the registered plugin `name` of `kind`.
fn named_library(registry: &Registry, kind: Kind, name: &str) -> Result<PathBuf> {
    let e = registry
        .get(kind, name)
        .map_err(|err| anyhow::anyhow!("type = {name:?}: {err}"))?;
    match &e.factory {
        crate::registry::Factory::Plugin(l) => Ok(l.path().to_owned()),
        crate::registry::Factory::BuiltIn => bail!("{} `{name}` is built in", kind.name()),
    }
}

/// Parses a CLI-style choice with the list of known values.
fn choice<T: clap::ValueEnum>(what: &str, v: &str) -> Result<T> {
    T::from_str(v, false).map_err(|_| {
        let known: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|x| x.to_possible_value().map(|p| p.get_name().to_owned()))
            .collect();
        anyhow::anyhow!("{what} = {v:?} is not known; known: {}", known.join(", "))
    })
}

#[derive(Parser)]
struct Defaults {
    #[command(flatten)]
    run: RunArgs,
}

impl LoadedExperiment {
    /// The run options, starting from the command line's defaults.
    pub fn run_args(&self) -> Result<RunArgs> {
        let f = &self.file;
        let mut a = Defaults::try_parse_from([
            "run".as_ref(),
            "--map".as_ref(),
            f.map.as_os_str(),
            "--paths".as_ref(),
            f.paths.as_os_str(),
            "-o".as_ref(),
            f.output.as_os_str(),
        ])
        .context("building the run options")?
        .run;
        let g = &f.grid;
        if let Some(v) = g.patch_side_m {
            a.grid.patch_side_m = v;
        }
        a.grid.patch_stride_m = g.patch_stride_m.or(a.grid.patch_stride_m);
        a.grid.patch_centres = g.patch_centres.clone().or(a.grid.patch_centres.clone());
        if let Some(v) = g.cell_size_m {
            a.grid.cell_size_m = v;
        }
        if let Some(k) = &f.filter.kind
            && k != "histogram"
        {
            bail!("filter.type = {k:?} is not known; known: histogram");
        }
        if let Some(v) = f.filter.sigma_n_m_per_sqrt_m {
            a.sigma_n_m_per_sqrt_m = v;
        }
        if let Some(p) = &f.filter.prior {
            a.prior = choice::<PriorKind>("filter.prior", p)?;
        }
        if let Some(v) = f.filter.prior_sigma_m {
            a.prior_sigma_m = v;
        }
        if let Some(v) = f.curve_step_m {
            a.curve_step_m = v;
        }
        let registry = Registry::new(&f.plugins)?;
        a.observations.plugins = f.plugins.clone();
        let x = &mut a.observations.extractor;
        let extractor = match &f.extractor {
            Some(ExtractorEntry::Named(n)) => {
                if n.weight.is_some() {
                    bail!("extractor: `weight` is an expert option");
                }
                Some(ExtractorTable::Plugin {
                    library: named_library(&registry, Kind::Extractor, &n.name)?,
                    options: n.options.clone(),
                })
            }
            Some(ExtractorEntry::BuiltIn(t)) => Some(t.clone()),
            None => None,
        };
        match &extractor {
            None => {}
            Some(ExtractorTable::Simulated {
                seed,
                mean_annotations,
                p_valid,
                p_name_noise,
            }) => {
                x.extractor = ExtractorKind::Simulated;
                x.sim_seed = seed.unwrap_or(x.sim_seed);
                x.sim_mean_annotations = mean_annotations.unwrap_or(x.sim_mean_annotations);
                x.sim_p_valid = p_valid.unwrap_or(x.sim_p_valid);
                x.sim_p_name_noise = p_name_noise.unwrap_or(x.sim_p_name_noise);
            }
            Some(ExtractorTable::Replay {
                annotations,
                missing,
            }) => {
                x.extractor = ExtractorKind::Replay;
                x.annotations = Some(annotations.clone());
                if let Some(m) = missing {
                    x.missing_annotations = choice::<MissingKind>("extractor.missing", m)?;
                }
            }
            Some(ExtractorTable::Vlm { config, panoramas }) => {
                x.extractor = ExtractorKind::Vlm;
                x.vlm_config = Some(config.clone());
                x.panorama_dir = panoramas.clone();
            }
            Some(ExtractorTable::Plugin { library, options }) => {
                x.extractor = ExtractorKind::Plugin;
                x.extractor_plugin = Some(library.clone());
                x.extractor_plugin_options = options
                    .clone()
                    .unwrap_or_else(|| serde_json::json!({}))
                    .to_string();
            }
        }
        // Experts: at most one built-in (msm or oracle), then plugins, in that order — the
        // order of the weights.
        let o = &mut a.observations;
        o.observations = ObservationSource::None;
        let (mut builtin_weight, mut plugin_weights) = (None, Vec::new());
        for (i, e) in f.experts.iter().enumerate() {
            let e = match e {
                ExpertEntry::BuiltIn(t) => t.clone(),
                ExpertEntry::Named(n) => ExpertTable::Plugin {
                    library: named_library(&registry, Kind::Expert, &n.name)
                        .with_context(|| format!("experts[{}]", i + 1))?,
                    options: n.options.clone(),
                    weight: n.weight,
                },
            };
            match &e {
                ExpertTable::Msm {
                    matcher,
                    threshold,
                    sigma_l,
                    aggregation,
                    weight,
                } => {
                    if builtin_weight.is_some() {
                        bail!(
                            "experts[{}]: only one built-in expert (msm or oracle) per experiment",
                            i + 1
                        );
                    }
                    o.observations = ObservationSource::Msm;
                    match matcher {
                        None | Some(MatcherTable::Learned { .. }) => {
                            o.msm.matcher = MatcherKind::Learned;
                            if let Some(MatcherTable::Learned { model, embeddings }) = matcher {
                                o.msm.model = model.clone();
                                o.msm.embeddings = embeddings.clone();
                            }
                        }
                        Some(MatcherTable::TagSimilarity {}) => {
                            o.msm.matcher = MatcherKind::TagSimilarity
                        }
                        Some(MatcherTable::Coarse {}) => o.msm.matcher = MatcherKind::Coarse,
                        Some(MatcherTable::Plugin { library, options }) => {
                            o.msm.matcher = MatcherKind::Plugin;
                            // A name is checked now, so a dry run catches it.
                            if !crate::registry::is_path(library) {
                                registry
                                    .plugin(Kind::Matcher, library)
                                    .with_context(|| format!("experts[{}].matcher", i + 1))?;
                            }
                            o.msm.matcher_plugin = Some(library.clone());
                            o.msm.matcher_plugin_options = options
                                .clone()
                                .unwrap_or_else(|| serde_json::json!({}))
                                .to_string();
                        }
                    }
                    o.msm.threshold = threshold.unwrap_or(o.msm.threshold);
                    o.msm.sigma_l = sigma_l.unwrap_or(o.msm.sigma_l);
                    if let Some(ag) = aggregation {
                        o.msm.aggregation = choice::<AggregationKind>("aggregation", ag)?;
                    }
                    builtin_weight = Some(weight.unwrap_or(1.0));
                }
                ExpertTable::Oracle { sigma_m, weight } => {
                    if builtin_weight.is_some() {
                        bail!(
                            "experts[{}]: only one built-in expert (msm or oracle) per experiment",
                            i + 1
                        );
                    }
                    o.observations = ObservationSource::Oracle;
                    o.oracle_sigma_m = sigma_m.unwrap_or(o.oracle_sigma_m);
                    builtin_weight = Some(weight.unwrap_or(1.0));
                }
                ExpertTable::Plugin {
                    library,
                    options,
                    weight,
                } => {
                    o.expert_plugin.push(library.clone());
                    o.expert_plugin_options.push(
                        options
                            .clone()
                            .unwrap_or_else(|| serde_json::json!({}))
                            .to_string(),
                    );
                    plugin_weights.push(weight.unwrap_or(1.0));
                }
            }
        }
        if o.observations == ObservationSource::None && !o.expert_plugin.is_empty() {
            o.observations = ObservationSource::Plugins;
        }
        o.weights = builtin_weight.into_iter().chain(plugin_weights).collect();
        for (i, w) in o.weights.iter().enumerate() {
            if !(w.is_finite() && *w >= 0.0) {
                bail!("expert {}: weight must be finite and >= 0, got {w}", i + 1);
            }
        }
        if let Some((lua, key)) = &self.rule {
            let func: Function = lua.registry_value(key).map_err(lua_err)?;
            let holder = lua.create_registry_value(func).map_err(lua_err)?;
            o.rule = Some(Arc::new(LuaRule {
                state: Mutex::new((lua.clone(), holder)),
                defaults: o.weights.clone(),
                source: self.sources.first().cloned().unwrap_or_default(),
            }));
        }
        Ok(a)
    }
}

/// A Lua function as a [`FusionRule`]; calls are serialised (one Lua state).
struct LuaRule {
    state: Mutex<(Lua, RegistryKey)>,
    defaults: Vec<f32>,
    source: PathBuf,
}

impl std::fmt::Debug for LuaRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LuaRule({})", self.source.display())
    }
}

impl FusionRule for LuaRule {
    fn weights(&self, ctx: &StepContext) -> Result<Vec<f32>, String> {
        let g = self
            .state
            .lock()
            .map_err(|_| "Lua state poisoned".to_string())?;
        let (lua, key) = &*g;
        let func: Function = lua.registry_value(key).map_err(|e| e.to_string())?;
        let arg = lua.to_value(ctx).map_err(|e| e.to_string())?;
        let out: Value = func
            .call(arg)
            .map_err(|e| format!("{}: {e}", self.source.display()))?;
        let Value::Table(t) = out else {
            return Err(format!(
                "{}: fusion.rule must return a table of weights by expert name, it returned {}",
                self.source.display(),
                out.type_name()
            ));
        };
        let mut w = Vec::with_capacity(ctx.experts.len());
        for (i, e) in ctx.experts.iter().enumerate() {
            let v: Option<f64> = t.get(e.name.as_str()).map_err(|err| {
                format!("{}: weight of `{}`: {err}", self.source.display(), e.name)
            })?;
            w.push(v.map_or(self.defaults.get(i).copied().unwrap_or(1.0), |x| x as f32));
        }
        for pair in t.pairs::<String, Value>() {
            let (k, _) = pair.map_err(|e| e.to_string())?;
            if !ctx.experts.iter().any(|e| e.name == k) {
                let known: Vec<&str> = ctx.experts.iter().map(|e| e.name.as_str()).collect();
                return Err(format!(
                    "{}: fusion.rule returned a weight for `{k}`, which is not an expert of this experiment (experts: {})",
                    self.source.display(),
                    known.join(", ")
                ));
            }
        }
        Ok(w)
    }
}

/// `loci run FILE.lua [--dry-run]`.
#[derive(Parser)]
#[command(name = "loci run", about = "Run a Lua experiment file")]
pub struct LuaRunArgs {
    /// The experiment script.
    pub experiment: PathBuf,
    /// Load, include and parse the script and build its options, without reading the map or
    /// running anything.
    #[arg(long)]
    pub dry_run: bool,
    #[command(flatten)]
    pub rerun: crate::rerun_log::RerunArgs,
}

/// Runs (or dry-runs) an experiment file.
pub fn run(a: LuaRunArgs) -> Result<()> {
    let e = load(&a.experiment)?;
    let mut args = e.run_args()?;
    args.rerun = a.rerun.clone();
    if a.dry_run {
        eprintln!(
            "{}: ok ({} scripts; {} experts; output {})",
            a.experiment.display(),
            e.sources.len(),
            e.file.experts.len(),
            args.output.display()
        );
        return Ok(());
    }
    crate::run_cmd::run(args)
}

/// `loci print-config FILE.lua`: the resolved configuration as JSON.
pub fn print_config(path: &Path) -> Result<()> {
    let e = load(path)?;
    let args = e.run_args()?;
    let out = serde_json::json!({
        "experiment": e.file,
        "sources": e.sources,
        "run": {
            "map": args.map,
            "paths": args.paths,
            "output": args.output,
            "observations": args.observations,
            "prior": args.prior,
            "prior_sigma_m": args.prior_sigma_m,
            "sigma_n_m_per_sqrt_m": args.sigma_n_m_per_sqrt_m,
            "curve_step_m": args.curve_step_m,
            "grid": {
                "patch_side_m": args.grid.patch_side_m,
                "patch_stride_m": args.grid.patch_stride_m,
                "patch_centres": args.grid.patch_centres,
                "cell_size_m": args.grid.cell_size_m,
            },
        },
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
