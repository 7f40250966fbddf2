//! The sandbox every experiment script and fusion rule runs in. Experiment files are shared
//! between researchers like data, so a script may compute a configuration and nothing else:
//!
//! - **Libraries**: `string`, `table`, `math`, `utf8`, `coroutine`, and of `os` only `time`,
//!   `clock`. No `io`, no `package`/`require`, no `debug`; the base library without
//!   `dofile`, `loadfile` and `load` (no code from files or strings). `print` writes to
//!   standard error (standard output carries `print-config`'s JSON). `include` (relative to
//!   the including file) is the only file access.
//! - **Time**: a script must finish loading within [`LOAD_BUDGET`] and a fusion rule each call
//!   within [`CALL_BUDGET`]. Two mechanisms enforce it. Inside the interpreter, an
//!   instruction hook checks the clock every [`HOOK_EVERY_INSTRUCTIONS`] instructions and
//!   raises an error naming the limit; once the limit is past, `pcall`, `xpcall` and
//!   `coroutine.resume` re-raise it instead of catching it, so no loop of protected calls
//!   outlives it. Outside the interpreter, a watchdog thread per state ends the process —
//!   message naming the limit, the output folders it holds left as a failed run leaves them
//!   ([`loci_core::io::exit_abandoning_outputs`]) — when a budget is still running
//!   [`WATCHDOG_GRACE`] after its limit: the backstop for work inside C functions the hook
//!   cannot interrupt.
//! - **C-level work is bounded** so that it fails as a Lua error first: `string.rep` makes at
//!   most [`MAX_REPETITIONS`] copies of an empty string (of any other the memory limit bounds), `table.move` moves at most [`MAX_MOVE`] elements, the
//!   pattern functions (`find`, `match`, `gmatch`, `gsub`) refuse a pattern whose worst-case
//!   backtracking over its subject exceeds [`MAX_PATTERN_STEPS`] steps (estimated as
//!   (n + 1)^(k + 1) for n characters and k ≥ 2 repetition items, (n + 1)^k when anchored), and `setmetatable` refuses
//!   `__gc` (finalizers run with the hook off) and `__tostring` (it runs while an error is
//!   being reported).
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
/// How long past its limit a budget may still run before the watchdog ends the process.
pub const WATCHDOG_GRACE: Duration = Duration::from_secs(2);
/// Most copies `string.rep` makes of an empty string.
pub const MAX_REPETITIONS: i64 = 1 << 24;
/// Most elements one `table.move` moves.
pub const MAX_MOVE: i64 = 1 << 24;
/// Most backtracking steps a pattern call may need in the worst case.
pub const MAX_PATTERN_STEPS: f64 = 1e10;

/// The sandbox's own versions of the library functions that catch errors, loop in C or run
/// with the hook off; run once per state with the Rust helpers as arguments (no globals).
const PRELUDE: &str = r#"
local expired, timeout, pattern_guard, max_rep, max_move = ...
local raw_pcall, raw_xpcall, raw_resume = pcall, xpcall, coroutine.resume
local raw_setmetatable, raw_rep, raw_move = setmetatable, string.rep, table.move
local rawget, error, tonumber, tostring, type = rawget, error, tonumber, tostring, type
local function reraise(...)
  if expired() then error(timeout(), 0) end
  return ...
end
pcall = function(...) return reraise(raw_pcall(...)) end
xpcall = function(f, handler, ...)
  -- Past the limit the handler is not run (a looping handler would outlive it).
  local function guarded(m)
    if expired() then return m end
    return handler(m)
  end
  return reraise(raw_xpcall(f, guarded, ...))
end
coroutine.resume = function(...) return reraise(raw_resume(...)) end
setmetatable = function(t, mt)
  if type(mt) == "table" then
    for _, key in ipairs({"__gc", "__tostring"}) do
      if rawget(mt, key) ~= nil then
        error("setmetatable: `" .. key .. "` is not allowed in a configuration script", 2)
      end
    end
  end
  return raw_setmetatable(t, mt)
end
string.rep = function(s, n, sep)
  -- Copies of a non-empty text are bounded by the memory limit; of an empty one only here
  -- (the C loop runs n times with nothing to allocate).
  local k = tonumber(n)
  if k and k > max_rep and #tostring(s) == 0 and (sep == nil or #tostring(sep) == 0) then
    error("string.rep: " .. string.format("%.0f", k) .. " copies of an empty string, more than the " .. max_rep .. " a configuration script may make", 2)
  end
  return raw_rep(s, n, sep)
end
table.move = function(a1, f, e, t, a2)
  local first, last = tonumber(f), tonumber(e)
  if first and last and last - first >= max_move then
    error("table.move: " .. string.format("%.0f", last - first + 1) .. " elements, more than the " .. max_move .. " a configuration script may move", 2)
  end
  return raw_move(a1, f, e, t, a2)
end
for _, name in ipairs({"find", "match", "gmatch", "gsub"}) do
  local raw = string[name]
  string[name] = function(s, p, a, plain)
    if not (name == "find" and plain) then pattern_guard(name, s, p) end
    return raw(s, p, a, plain)
  end
end
"#;

/// Refuses a pattern call whose worst case exceeds [`MAX_PATTERN_STEPS`]: with k ≥ 2
/// repetition items (`*`, `+`, `-`, `?` outside `%` escapes and sets) over n characters,
/// backtracking may take about (n + 1)^k steps per start position, and an unanchored pattern
/// is tried at n + 1 of them.
fn pattern_guard(name: &str, subject: &[u8], pattern: &[u8]) -> Result<(), String> {
    let mut k = 0i32;
    let mut i = 0;
    let mut in_set = false;
    while i < pattern.len() {
        match pattern[i] {
            b'%' => i += 1,
            b'[' if !in_set => in_set = true,
            b']' if in_set => in_set = false,
            b'*' | b'+' | b'-' | b'?' if !in_set && i > 0 => k += 1,
            _ => {}
        }
        i += 1;
    }
    // An anchored pattern is tried at one position, any other at every one.
    let tries = i32::from(pattern.first() != Some(&b'^'));
    let steps = (subject.len() as f64 + 1.0).powi(k.saturating_add(tries));
    if k >= 2 && steps > MAX_PATTERN_STEPS {
        return Err(format!(
            "string.{name}: a pattern with {k} repetition items over {} characters could backtrack for about {steps:.1e} steps (at most {MAX_PATTERN_STEPS:.0e} in a configuration script); simplify the pattern or shorten the text",
            subject.len()
        ));
    }
    Ok(())
}

/// A sandboxed Lua state, its deadline and its watchdog.
pub struct Sandbox {
    /// The state.
    pub lua: Lua,
    clock: Arc<Clock>,
}

/// The deadline of the running budget, shared by the hook, the re-raising wrappers and the
/// watchdog thread.
struct Clock {
    epoch: Instant,
    /// Nanoseconds after `epoch` at which the running budget ends; `u64::MAX`: none running.
    deadline_ns: AtomicU64,
    /// The running budget, milliseconds (for the message).
    budget_ms: AtomicU64,
    /// What runs (the script's path), for the watchdog's message.
    label: std::sync::Mutex<String>,
    /// Set when the state is dropped: the watchdog thread ends.
    closed: std::sync::atomic::AtomicBool,
}

impl Clock {
    fn now_ns(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    fn expired(&self) -> bool {
        self.now_ns() > self.deadline_ns.load(Ordering::Relaxed)
    }

    fn budget_s(&self) -> f64 {
        self.budget_ms.load(Ordering::Relaxed) as f64 / 1000.0
    }

    /// The error a script past its limit gets (from the hook and the wrappers).
    fn message(&self) -> String {
        format!(
            "the script ran past its time limit of {} s (an experiment must load, with what it includes, within {} s; a fusion-rule call must return within {} s): an endless loop?",
            self.budget_s(),
            LOAD_BUDGET.as_secs(),
            CALL_BUDGET.as_secs()
        )
    }

    /// The watchdog: every 50 ms, ends the process when a budget runs past its limit plus
    /// [`WATCHDOG_GRACE`]; ends itself when the state is dropped.
    fn watch(self: Arc<Clock>) {
        let grace_ns = WATCHDOG_GRACE.as_nanos() as u64;
        while !self.closed.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(50));
            let d = self.deadline_ns.load(Ordering::Relaxed);
            if d != u64::MAX && self.now_ns() > d.saturating_add(grace_ns) {
                let label = self.label.lock().map(|l| l.clone()).unwrap_or_default();
                loci_core::io::exit_abandoning_outputs(
                    1,
                    &format!(
                        "{label}: the Lua script is still running {} s after its time limit of {} s, inside a library function the time check cannot interrupt; loci stops here (the limits: an experiment must load within {} s, a fusion-rule call must return within {} s)",
                        WATCHDOG_GRACE.as_secs(),
                        self.budget_s(),
                        LOAD_BUDGET.as_secs(),
                        CALL_BUDGET.as_secs()
                    ),
                );
            }
        }
    }
}

impl Sandbox {
    /// A fresh state with the safe libraries, the memory limit, the time hook and the
    /// watchdog.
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
        trim_globals(&lua)?;
        let clock = Arc::new(Clock {
            epoch: Instant::now(),
            deadline_ns: AtomicU64::new(u64::MAX),
            budget_ms: AtomicU64::new(0),
            label: std::sync::Mutex::new("a Lua script".to_owned()),
            closed: std::sync::atomic::AtomicBool::new(false),
        });
        {
            let clock = clock.clone();
            // Global: coroutines a script creates inherit it (a per-thread hook does not
            // reach them).
            lua.set_global_hook(
                HookTriggers::new().every_nth_instruction(HOOK_EVERY_INSTRUCTIONS),
                move |_, debug| {
                    if clock.expired() {
                        let src = debug.source();
                        let at = src
                            .short_src
                            .map(|s| format!("{s}:{}: ", debug.current_line().unwrap_or(0)))
                            .unwrap_or_default();
                        return Err(mlua::Error::runtime(format!("{at}{}", clock.message())));
                    }
                    Ok(VmState::Continue)
                },
            )?;
        }
        let (c1, c2) = (clock.clone(), clock.clone());
        let expired = lua.create_function(move |_, ()| Ok(c1.expired()))?;
        let timeout = lua.create_function(move |_, ()| Ok(c2.message()))?;
        let guard =
            lua.create_function(|_, (name, s, p): (String, Value, Value)| match (&s, &p) {
                (Value::String(s), Value::String(p)) => {
                    pattern_guard(&name, &s.as_bytes(), &p.as_bytes()).map_err(mlua::Error::runtime)
                }
                _ => Ok(()),
            })?;
        lua.load(PRELUDE).set_name("=loci sandbox").call::<()>((
            expired,
            timeout,
            guard,
            MAX_REPETITIONS,
            MAX_MOVE,
        ))?;
        {
            let clock = clock.clone();
            std::thread::Builder::new()
                .name("loci-lua-watchdog".into())
                .spawn(move || clock.watch())
                .map_err(|e| mlua::Error::runtime(format!("cannot start the Lua watchdog: {e}")))?;
        }
        Ok(Sandbox { lua, clock })
    }

    /// Names what runs in this state (the script's path) in the watchdog's message.
    pub fn set_label(&self, label: impl Into<String>) {
        if let Ok(mut l) = self.clock.label.lock() {
            *l = label.into();
        }
    }

    /// Starts a budget of `d` from now (for the next load or call); the watchdog watches it
    /// until [`Sandbox::end_budget`].
    pub fn start_budget(&self, d: Duration) {
        let at = self.clock.now_ns().saturating_add(d.as_nanos() as u64);
        self.clock
            .budget_ms
            .store(d.as_millis() as u64, Ordering::Relaxed);
        self.clock.deadline_ns.store(at, Ordering::Relaxed);
    }

    /// Ends the running budget: the script is done (the watchdog stops watching).
    pub fn end_budget(&self) {
        self.clock.deadline_ns.store(u64::MAX, Ordering::Relaxed);
    }
}

impl Drop for Sandbox {
    fn drop(&mut self) {
        self.end_budget();
        self.clock.closed.store(true, Ordering::Relaxed);
    }
}

/// Removes what a script must not reach and installs the trimmed `os` and `print`.
fn trim_globals(lua: &Lua) -> mlua::Result<()> {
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
    Ok(())
}
