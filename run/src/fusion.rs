//! Fusion rules written in Lua: a function of per-expert summaries that returns the
//! experts' weights for one step.

use crate::RunError;
use crate::error::invalid;
use loci_config::FusionRuleRef;
use loci_eval::runner::{FusionRule, StepContext};
use mlua::{Function, Lua, LuaSerdeExt, RegistryKey, Value};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// The rule `r` names (the `fusion.rule` function of the experiment its script returns),
/// with `defaults` as the weights of experts the rule does not name.
pub fn fusion_rule(r: &FusionRuleRef, defaults: &[f32]) -> Result<Arc<dyn FusionRule>, RunError> {
    let t = loci_lua::load_table(&r.script)?;
    // Loading is done; each call of the rule gets its own budget.
    t.sandbox.end_budget();
    let func = match t.table.raw_get::<Value>("fusion") {
        Ok(Value::Table(f)) => match f.raw_get::<Value>("rule") {
            Ok(Value::Function(func)) => func,
            _ => {
                return Err(invalid(format!(
                    "{}: the configuration names its fusion.rule, but the script has no function there",
                    r.script.display()
                )));
            }
        },
        _ => {
            return Err(invalid(format!(
                "{}: the configuration names its fusion.rule, but the script has no `fusion` table",
                r.script.display()
            )));
        }
    };
    let key = t
        .lua
        .create_registry_value(func)
        .map_err(|e| invalid(e.to_string()))?;
    Ok(Arc::new(LuaRule {
        state: Mutex::new((t.lua, t.sandbox, key)),
        defaults: defaults.to_vec(),
        source: r.script.clone(),
    }))
}

/// A Lua function as a [`FusionRule`]; calls are serialised (one Lua state).
struct LuaRule {
    state: Mutex<(Lua, loci_lua::sandbox::Sandbox, RegistryKey)>,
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
        let (lua, sandbox, key) = &*g;
        // Each call gets its own time budget (the sandbox's hook stops an endless rule, its
        // watchdog one stuck where the hook cannot reach), ended when the call returns.
        sandbox.start_budget(loci_lua::sandbox::CALL_BUDGET);
        let func: Function = lua.registry_value(key).map_err(|e| e.to_string())?;
        let arg = lua.to_value(ctx).map_err(|e| e.to_string())?;
        let out = func.call::<Value>(arg);
        sandbox.end_budget();
        let out = out.map_err(|e| format!("{}: {e}", self.source.display()))?;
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
