//! # loci-lua
//!
//! Lua experiment scripts, from the file to an (unresolved) [`ExperimentConfig`].
//!
//! A script returns a plain table, in the Cartographer manner: components are chosen by
//! `type = "name"` next to their options, and an experiment is a small delta over a base,
//! `return merge(include "base.lua", { output = "out/coarse", experts = { … } })`.
//! `include` (relative to the including file) returns the included script's table, a cycle
//! is an error naming the chain, and `merge(a, b)` deep-merges `b` into a copy of `a`
//! (tables recursively, lists and values replaced). [`parse_experiment`] parses the table
//! **strictly** into the one typed [`ExperimentConfig`] (every key known; an unknown key's
//! error names the line it is written on). A fusion rule, `fusion = { rule = function(step)
//! … end }`, stays in Lua: the configuration records which script holds it, and the caller
//! reloads the script to call it ([`load_table`]).
//!
//! Key design decision: **a script is untrusted input, so it only ever runs in the
//! [`sandbox`]** — safe libraries only, a time budget per load and per call, a memory limit.
//! This crate never resolves component names (the binary's registry does, after parsing),
//! never touches a file other than the scripts it is given and their includes, and never
//! runs a rule.
//!
//! Modules: this one loads scripts (`include`, `merge`) and turns tables into
//! configurations; [`locate`] finds where a key is written; [`sandbox`] is the state every
//! script runs in.

pub mod locate;
pub mod sandbox;

use loci_config::{ExperimentConfig, FusionRuleRef};
use mlua::{Lua, Table, Value};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Errors loading a script.
#[derive(Debug, thiserror::Error)]
pub enum LuaConfigError {
    /// Lua raised an error (syntax, runtime, time or memory limit); the message names the
    /// script and line.
    #[error("{message}")]
    Lua {
        /// Lua's message.
        message: String,
    },
    /// The script ran but its value is not an experiment.
    #[error("{}: {message}", path.display())]
    Script {
        /// The script.
        path: PathBuf,
        /// What is wrong, with the key path (`experts[1].weight`) and the line it is
        /// written on when known.
        message: String,
    },
}

fn lua_err(e: mlua::Error) -> LuaConfigError {
    LuaConfigError::Lua {
        message: e.to_string(),
    }
}

/// A script's returned table in its (sandboxed) Lua state, and every script it read.
pub struct LoadedTable {
    /// The state; it must outlive every use of `table`.
    pub lua: Lua,
    /// The sandbox of `lua` (its time budget, for later calls into it).
    pub sandbox: sandbox::Sandbox,
    /// The table the script returned.
    pub table: Table,
    /// Every script read, in order (the top one first).
    pub sources: Vec<PathBuf>,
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

/// The bounds a script loads within.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Longest the script, with what it includes, may run.
    pub load_budget: Duration,
    /// Most memory its state may hold, bytes.
    pub memory_limit_bytes: usize,
}

impl Default for Limits {
    /// [`sandbox::LOAD_BUDGET`] and [`sandbox::MEMORY_LIMIT_BYTES`].
    fn default() -> Self {
        Limits {
            load_budget: sandbox::LOAD_BUDGET,
            memory_limit_bytes: sandbox::MEMORY_LIMIT_BYTES,
        }
    }
}

/// Folders beside the experiment tree that includes may also read, colon-separated.
pub const INCLUDE_DIRS_VAR: &str = "LOCI_LUA_INCLUDE_DIRS";

/// Where the includes of the experiment `top` may read: the experiment's tree — its folder
/// and the folder above it, where shared bases live (`scripts/helsinki/loci.lua` includes
/// `../base/helsinki.lua`) — and the folders of `$LOCI_LUA_INCLUDE_DIRS`.
fn include_roots(top: &Path) -> Vec<PathBuf> {
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    let dir = top
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut roots: Vec<PathBuf> = canon(dir)
        .map(|d| d.parent().map_or_else(|| d.clone(), Path::to_path_buf))
        .into_iter()
        .collect();
    if let Some(extra) = std::env::var_os(INCLUDE_DIRS_VAR) {
        roots.extend(std::env::split_paths(&extra).filter_map(|d| canon(&d)));
    }
    roots
}

/// The include rule: a `.lua` file inside one of `roots` (so `include "/etc/passwd"` is
/// refused before anything is read, and its text never reaches an error message).
fn check_include(name: &str, target: &Path, roots: &[PathBuf]) -> Result<(), String> {
    if target.extension().is_none_or(|e| e != "lua") {
        return Err(format!("include {name:?}: only .lua files can be included"));
    }
    let Ok(real) = std::fs::canonicalize(target) else {
        return Ok(()); // Missing: the caller names the file it looked for.
    };
    if roots.iter().any(|r| real.starts_with(r)) {
        return Ok(());
    }
    Err(format!(
        "include {name:?}: {} lies outside the experiment's folders ({}); allow more with {INCLUDE_DIRS_VAR}",
        real.display(),
        roots
            .iter()
            .map(|r| r.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    ))
}

/// Runs `path` in the sandbox with `include` and `merge` defined, within the default
/// [`Limits`], and checks that it returns a table.
pub fn load_table(path: &Path) -> Result<LoadedTable, LuaConfigError> {
    load_table_with(path, &Limits::default())
}

/// [`load_table`] within other limits (the fuzzer's are milliseconds and MiB).
pub fn load_table_with(path: &Path, limits: &Limits) -> Result<LoadedTable, LuaConfigError> {
    let budget = limits.load_budget;
    let sandbox =
        sandbox::Sandbox::with_memory_limit(limits.memory_limit_bytes).map_err(lua_err)?;
    let lua = sandbox.lua.clone();
    let stack: Arc<Mutex<Vec<PathBuf>>> = Arc::new(Mutex::new(vec![path.to_owned()]));
    let roots = include_roots(path);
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
                check_include(&name, &target, &roots).map_err(mlua::Error::runtime)?;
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
    sandbox.set_label(path.display().to_string());
    sandbox.start_budget(budget);
    let value = eval_file(&lua, path).map_err(lua_err)?;
    let Value::Table(table) = value else {
        return Err(LuaConfigError::Script {
            path: path.to_owned(),
            message: format!(
                "must return a table (the experiment), it returned {}",
                value.type_name()
            ),
        });
    };
    let sources = sources.lock().map(|s| s.clone()).unwrap_or_default();
    Ok(LoadedTable {
        lua,
        sandbox,
        table,
        sources,
    })
}

/// A parsed experiment script: its configuration, not yet resolved against a registry.
#[derive(Debug)]
pub struct ParsedExperiment {
    /// The configuration as written (component names unresolved, defaults not filled in).
    pub config: ExperimentConfig,
    /// Every script read, in order (the top one first).
    pub sources: Vec<PathBuf>,
}

/// Loads `path` ([`load_table`]), takes out the fusion rule (recording where it is defined)
/// and parses the rest strictly into an [`ExperimentConfig`].
pub fn parse_experiment(path: &Path) -> Result<ParsedExperiment, LuaConfigError> {
    parse_experiment_with(path, &Limits::default())
}

/// [`parse_experiment`] within other limits.
pub fn parse_experiment_with(
    path: &Path,
    limits: &Limits,
) -> Result<ParsedExperiment, LuaConfigError> {
    // `_lua` keeps the state alive while the table is read.
    let LoadedTable {
        lua: _lua,
        sandbox: _sandbox,
        table,
        sources,
    } = load_table_with(path, limits)?;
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
        LuaConfigError::Script {
            path: path.to_owned(),
            message: format!(
                "{}{inner}{}",
                if at == "." {
                    String::new()
                } else {
                    format!("at `{at}`: ")
                },
                locate::unknown_key(&inner, &sources)
            ),
        }
    })?;
    if rule.is_some() {
        config.fusion.rule = rule;
    }
    Ok(ParsedExperiment { config, sources })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn script(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap_or_else(|e| panic!("{e}"));
        p
    }

    #[test]
    fn include_merge_and_strict_parse() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        script(
            dir.path(),
            "base.lua",
            r#"return { map = "m.lmap", paths = "p.json", output = "out/base" }"#,
        );
        let top = script(
            dir.path(),
            "top.lua",
            "return merge(include \"base.lua\", {\n  output = \"out/top\",\n})",
        );
        let parsed = parse_experiment(&top).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(parsed.config.output, Path::new("out/top"));
        assert_eq!(parsed.sources.len(), 2);
        let bad = script(
            dir.path(),
            "bad.lua",
            "return merge(include \"base.lua\", {\n  outptu = \"x\",\n})",
        );
        let e = parse_experiment(&bad)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("unknown field `outptu`") && e.contains("bad.lua:2"),
            "{e}"
        );
    }

    /// Issue 28: includes read only `.lua` files of the experiment's tree (its folder and the
    /// one above); `/etc/passwd` is refused without being read.
    #[test]
    fn includes_stay_inside_the_experiments_folders() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let inner = dir.path().join("a/b");
        std::fs::create_dir_all(&inner).unwrap_or_else(|e| panic!("{e}"));
        script(
            &dir.path().join("a"),
            "shared.lua",
            r#"return { map = "m.lmap", paths = "p.json", output = "o" }"#,
        );
        script(dir.path(), "outside.lua", "return {}");
        let ok = script(&inner, "ok.lua", r#"return include "../shared.lua""#);
        assert!(parse_experiment(&ok).is_ok());
        for (name, text, want) in [
            (
                "passwd.lua",
                r#"return include "/etc/passwd""#,
                "only .lua files",
            ),
            (
                "out.lua",
                r#"return include "../../outside.lua""#,
                "outside the experiment's folders",
            ),
        ] {
            let p = script(&inner, name, text);
            let e = parse_experiment(&p)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(e.contains(want) && !e.contains("root:"), "{e}");
        }
    }

    #[test]
    fn an_endless_script_stops_at_its_budget_naming_the_line() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let p = script(
            dir.path(),
            "loop.lua",
            "local x = 0\nwhile true do x = x + 1 end",
        );
        let t0 = std::time::Instant::now();
        let limits = Limits {
            load_budget: Duration::from_millis(50),
            ..Limits::default()
        };
        let e = parse_experiment_with(&p, &limits)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("loop.lua:2") && e.contains("time limit of 0.05 s"),
            "{e}"
        );
        assert!(t0.elapsed() < Duration::from_secs(5));
    }
}
