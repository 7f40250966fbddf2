//! The sandbox every experiment script and fusion rule runs in. Experiment files are shared
//! between researchers like data, so a script may compute a configuration and nothing else:
//!
//! - **Libraries**: `string`, `table`, `math`, `utf8`, `coroutine`, and of `os` only `time`,
//!   `clock`. No `io`, no `package`/`require`, no `debug`; the base library without
//!   `dofile`, `loadfile` and `load` (no code from files or strings). `print` writes to
//!   standard error (standard output carries `print-config`'s JSON). `include` (relative to
//!   the including file) is the only file access.
//! - **Time**: a script must finish loading within [`LOAD_BUDGET`] and a fusion rule each call
//!   within [`CALL_BUDGET`]; an instruction hook checks the clock every
//!   [`HOOK_EVERY_INSTRUCTIONS`] instructions and stops the script with an error naming the
//!   limit (`while true do end` fails in seconds instead of hanging the run).
//! - **Memory**: the state may hold at most [`MEMORY_LIMIT_BYTES`]; an allocation beyond it is
//!   a Lua error ("not enough memory"), not an abort.

use mlua::{HookTriggers, Lua, LuaOptions, StdLib, Value, VmState};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Longest a script (with everything it includes) may run while loading.
pub const LOAD_BUDGET: Duration = Duration::from_secs(10);
/// Longest one call of a fusion rule may run.
pub const CALL_BUDGET: Duration = Duration::from_secs(2);
/// Instructions between two clock checks.
pub const HOOK_EVERY_INSTRUCTIONS: u32 = 10_000;
/// Most memory a script's state may hold, bytes.
pub const MEMORY_LIMIT_BYTES: usize = 256 << 20;

/// A sandboxed Lua state and its deadline.
pub struct Sandbox {
    /// The state.
    pub lua: Lua,
    /// Nanoseconds after `epoch` at which the running script is stopped; `u64::MAX`: none.
    deadline_ns: Arc<AtomicU64>,
    /// The budget last started, milliseconds (for the message).
    budget_ms: Arc<AtomicU64>,
    epoch: Instant,
}

impl Sandbox {
    /// A fresh state with the safe libraries, the memory limit and the time hook.
    pub fn new() -> mlua::Result<Sandbox> {
        Sandbox::with_memory_limit(MEMORY_LIMIT_BYTES)
    }

    /// A fresh state whose memory is capped at `memory_limit_bytes` instead (the fuzzer's
    /// is a few MiB, so a script that builds huge strings fails fast).
    pub fn with_memory_limit(memory_limit_bytes: usize) -> mlua::Result<Sandbox> {
        let lua = Lua::new_with(
            StdLib::STRING | StdLib::TABLE | StdLib::MATH | StdLib::UTF8 | StdLib::COROUTINE,
            LuaOptions::default(),
        )?;
        lua.set_memory_limit(memory_limit_bytes)?;
        let g = lua.globals();
        for name in [
            "dofile", "loadfile", "load", "require", "package", "io", "debug", "os",
        ] {
            g.raw_set(name, Value::Nil)?;
        }
        // The base library is always open in Lua 5.4; `os` is opened here and trimmed.
        let os = lua.create_table()?;
        os.set(
            "time",
            lua.create_function(|_, ()| {
                Ok(std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_secs() as i64))
            })?,
        )?;
        let started = Instant::now();
        os.set(
            "clock",
            lua.create_function(move |_, ()| Ok(started.elapsed().as_secs_f64()))?,
        )?;
        g.raw_set("os", os)?;
        g.raw_set(
            "print",
            lua.create_function(|_, args: mlua::Variadic<Value>| {
                let parts: Vec<String> = args
                    .iter()
                    .map(|v| v.to_string().unwrap_or_else(|_| v.type_name().to_owned()))
                    .collect();
                eprintln!("{}", parts.join("\t"));
                Ok(())
            })?,
        )?;
        let deadline_ns = Arc::new(AtomicU64::new(u64::MAX));
        let budget_ms = Arc::new(AtomicU64::new(0));
        let epoch = Instant::now();
        {
            let deadline_ns = deadline_ns.clone();
            let budget_ms = budget_ms.clone();
            lua.set_hook(
                HookTriggers::new().every_nth_instruction(HOOK_EVERY_INSTRUCTIONS),
                move |_, debug| {
                    let now = epoch.elapsed().as_nanos() as u64;
                    let d = deadline_ns.load(Ordering::Relaxed);
                    if now > d {
                        let src = debug.source();
                        let at = src
                            .short_src
                            .map(|s| format!("{s}:{}: ", debug.current_line().unwrap_or(0)))
                            .unwrap_or_default();
                        let budget_s = budget_ms.load(Ordering::Relaxed) as f64 / 1000.0;
                        return Err(mlua::Error::runtime(format!(
                            "{at}the script ran past its time limit of {budget_s} s (an experiment must load, with what it includes, within {} s; a fusion-rule call must return within {} s): an endless loop?",
                            LOAD_BUDGET.as_secs(),
                            CALL_BUDGET.as_secs()
                        )));
                    }
                    Ok(VmState::Continue)
                },
            )?;
        }
        Ok(Sandbox {
            lua,
            deadline_ns,
            budget_ms,
            epoch,
        })
    }

    /// Starts a budget of `d` from now (for the next load or call).
    pub fn start_budget(&self, d: Duration) {
        let at = self.epoch.elapsed().saturating_add(d).as_nanos() as u64;
        self.budget_ms
            .store(d.as_millis() as u64, Ordering::Relaxed);
        self.deadline_ns.store(at, Ordering::Relaxed);
    }
}
