//! Lua experiment files: `loci run EXPERIMENT.lua [--dry-run]`, `loci print-config
//! EXPERIMENT.lua [--lua]`.
//!
//! A script returns a plain table, in the Cartographer manner: components are chosen by
//! `type = "name"` next to their options, and an experiment is a small delta over a base,
//! `return merge(include "base.lua", { output = "out/coarse", experts = { … } })`.
//! `include` (relative to the including file) returns the included script's table, a cycle
//! is an error naming the chain, and `merge(a, b)` deep-merges `b` into a copy of `a`
//! (tables recursively, lists and values replaced). The table is then parsed **strictly**
//! into the one typed [`ExperimentConfig`] and resolved against the component registry
//! (every key known, every `type` a registered component — an error lists the known ones and
//! names the line the key is written on). A fusion rule, `fusion = { rule = function(step) …
//! end }`, stays in Lua (`rule`): the configuration records which script holds it.
//!
//! Modules: this one loads scripts (`include`, `merge`) and turns tables into
//! configurations; `locate` finds where a key is written; `rule` runs fusion rules.

mod locate;
mod rule;
mod sandbox;

pub use rule::fusion_rule;

use crate::flags::RerunArgs;
use crate::registry::Registry;
use anyhow::{Context, Result, bail};
use clap::Parser;
use loci_config::{ExperimentConfig, FusionRuleRef};
use mlua::{Lua, Table, Value};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// A script's returned table in its (sandboxed) Lua state, and every script it read.
pub(crate) struct LoadedTable {
    pub lua: Lua,
    /// The sandbox of `lua` (its time budget).
    pub sandbox: sandbox::Sandbox,
    pub table: Table,
    /// Every script read, in order (the top one first).
    pub sources: Vec<PathBuf>,
}

pub(crate) fn lua_err(e: mlua::Error) -> anyhow::Error {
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

/// Runs `path` in the sandbox ([`sandbox`]) with `include` and `merge` defined and checks
/// that it returns a table.
pub(crate) fn load_table(path: &Path) -> Result<LoadedTable> {
    let sandbox = sandbox::Sandbox::new().map_err(lua_err)?;
    let lua = sandbox.lua.clone();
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
    sandbox.start_budget(sandbox::LOAD_BUDGET);
    let value = eval_file(&lua, path).map_err(lua_err)?;
    let Value::Table(table) = value else {
        bail!(
            "{} must return a table (the experiment), it returned {}",
            path.display(),
            value.type_name()
        );
    };
    let sources = sources.lock().map(|s| s.clone()).unwrap_or_default();
    Ok(LoadedTable {
        lua,
        sandbox,
        table,
        sources,
    })
}

/// A loaded experiment: its resolved configuration and the scripts it read.
pub struct LoadedExperiment {
    /// The resolved configuration.
    pub config: ExperimentConfig,
    /// Every script read, in order (the top one first).
    pub sources: Vec<PathBuf>,
    /// The registry it was resolved against (built-ins, `LOCI_PLUGIN_PATH`, its `plugins`).
    pub registry: Registry,
}

/// Loads `path`: runs it, takes out the fusion rule, parses the rest strictly into an
/// [`ExperimentConfig`] and resolves it against the registry.
pub fn load(path: &Path) -> Result<LoadedExperiment> {
    // `_lua` keeps the state alive while the table is read.
    let LoadedTable {
        lua: _lua,
        sandbox: _sandbox,
        table,
        sources,
    } = load_table(path)?;
    // The rule is a function: it stays in Lua; the configuration names its script.
    let mut rule = None;
    if let Ok(Value::Table(f)) = table.raw_get::<Value>("fusion")
        && let Ok(Value::Function(func)) = f.raw_get::<Value>("rule")
    {
        let info = func.info();
        let defined_at = info.source.as_deref().map(|s| {
            format!(
                "{}:{}-{}",
                s.trim_start_matches('@'),
                info.line_defined.unwrap_or(0),
                info.last_line_defined.unwrap_or(0)
            )
        });
        rule = Some(FusionRuleRef {
            script: path.to_owned(),
            defined_at,
        });
        f.raw_set("rule", Value::Nil).map_err(lua_err)?;
    }
    let de = mlua::serde::Deserializer::new(Value::Table(table));
    let mut config: ExperimentConfig = serde_path_to_error::deserialize(de).map_err(|e| {
        let at = locate::lua_indices(&e.path().to_string());
        let inner = e.inner().to_string();
        anyhow::anyhow!(
            "{}: {}{inner}{}",
            path.display(),
            if at == "." {
                String::new()
            } else {
                format!("at `{at}`: ")
            },
            locate::unknown_key(&inner, &sources)
        )
    })?;
    if rule.is_some() {
        config.fusion.rule = rule;
    }
    let registry = Registry::new(&config.plugins)?;
    registry.resolve_config(&mut config).map_err(|e| {
        let inner = format!("{e:#}");
        anyhow::anyhow!(
            "{}: {inner}{}",
            path.display(),
            locate::unknown_key(&inner, &sources)
        )
    })?;
    Ok(LoadedExperiment {
        config,
        sources,
        registry,
    })
}

/// Loads an experiment file: a Lua script (`.lua`) or a resolved configuration (`.json`,
/// what `loci print-config` prints), resolved again against the registry.
pub fn load_any(path: &Path) -> Result<LoadedExperiment> {
    if path.extension().is_some_and(|e| e == "json") {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut config = ExperimentConfig::from_json(&text, &path.display().to_string())?;
        let registry = Registry::new(&config.plugins)?;
        registry
            .resolve_config(&mut config)
            .with_context(|| path.display().to_string())?;
        return Ok(LoadedExperiment {
            config,
            sources: vec![path.to_owned()],
            registry,
        });
    }
    load(path)
}

/// Whether `arg` names an experiment file (`.lua` or `.json`) rather than a flag.
pub fn is_experiment_file(arg: &std::ffi::OsStr) -> bool {
    Path::new(arg)
        .extension()
        .is_some_and(|e| e == "lua" || e == "json")
}

/// `loci run FILE.lua|FILE.json [--dry-run]`.
#[derive(Parser)]
#[command(
    name = "loci run",
    about = "Run an experiment file (Lua script or JSON configuration)"
)]
pub struct LuaRunArgs {
    /// The experiment: a Lua script or a JSON configuration from `loci print-config`.
    pub experiment: PathBuf,
    /// Load, include, parse and resolve the experiment without reading the map or running
    /// anything.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the resolved configuration (JSON, or `lua`) instead of running.
    #[arg(long, num_args = 0..=1, default_missing_value = "json", value_parser = ["json", "lua"])]
    pub print_config: Option<String>,
    #[command(flatten)]
    pub rerun: RerunArgs,
}

/// Runs (or dry-runs) an experiment file.
pub fn run(a: LuaRunArgs) -> Result<()> {
    let mut e = load_any(&a.experiment)?;
    a.rerun.apply_to(&mut e.config.logging);
    if let Some(format) = &a.print_config {
        crate::run_cmd::print_config(&e.config, format);
        return Ok(());
    }
    if a.dry_run {
        if let Some(r) = &e.config.fusion.rule {
            // The rule must load; it is called per step during the run.
            fusion_rule(
                r,
                &e.config
                    .experts
                    .iter()
                    .map(|x| x.weight)
                    .collect::<Vec<_>>(),
            )?;
        }
        eprintln!(
            "{}: ok ({} scripts; {} experts; output {})",
            a.experiment.display(),
            e.sources.len(),
            e.config.experts.len(),
            e.config.output.display()
        );
        return Ok(());
    }
    crate::run_cmd::run_config(&e.config, &e.registry)
}

/// `loci print-config FILE [--lua]`: the resolved configuration as JSON (or as a Lua
/// script).
pub fn print_config(path: &Path, lua: bool) -> Result<()> {
    let e = load_any(path)?;
    crate::run_cmd::print_config(&e.config, if lua { "lua" } else { "json" });
    Ok(())
}
