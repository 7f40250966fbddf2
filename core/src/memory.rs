//! The one memory estimator: how much this process may still allocate, and the check every
//! large allocation makes against it before it happens.
//!
//! Key decision: the limit is the smallest of what the kernel will really give this process,
//! not the machine's total RAM — `MemAvailable` of `/proc/meminfo`, the address-space limit
//! (`RLIMIT_AS`, `ulimit -v`; minus what the process has already mapped) and the memory
//! limit of its cgroup (v2 `memory.max`, v1 `memory.limit_in_bytes`, minus current use; what
//! Slurm's `--mem` and container limits set). An allocation is refused when it would take more
//! than [`SAFE_FRACTION`] of that, with a message naming what needs the memory, how much, the
//! limit and where the limit comes from. Where none of these can be read (not Linux) nothing is
//! refused.

use std::path::Path;

/// The share of the limit one allocation (or one estimated job) may take.
pub const SAFE_FRACTION: f64 = 0.8;

/// A memory limit and where it comes from.
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryLimit {
    /// Bytes this process may still allocate.
    pub bytes: f64,
    /// Where the figure comes from (`MemAvailable of /proc/meminfo`, `RLIMIT_AS (ulimit -v)`,
    /// `the cgroup limit (…/memory.max)`).
    pub source: String,
}

/// An allocation refused by [`check`].
#[derive(Debug, thiserror::Error)]
#[error("{what} needs about {} GB, more than {:.0} % of the {} GB this process may still allocate ({}); {hint}", gb(*.needed_bytes), SAFE_FRACTION * 100.0, gb(.limit.bytes), .limit.source)]
pub struct MemoryError {
    /// What needs the memory (`filter.particles = 134217728: 2 paths in flight`).
    pub what: String,
    /// Bytes it needs.
    pub needed_bytes: f64,
    /// The limit it was checked against.
    pub limit: MemoryLimit,
    /// What to change.
    pub hint: String,
}

fn gb(bytes: f64) -> String {
    crate::error::number((bytes / 1e9 * 100.0).round() / 100.0)
}

/// The first number of the line of `text` starting with `key`, times `unit`.
fn field(text: &str, key: &str, unit: f64) -> Option<f64> {
    let line = text.lines().find(|l| l.starts_with(key))?;
    let v: f64 = line[key.len()..].split_whitespace().next()?.parse().ok()?;
    Some(v * unit)
}

/// `MemAvailable` of `/proc/meminfo`, bytes.
fn mem_available() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    field(&text, "MemAvailable:", 1024.0)
}

/// What `RLIMIT_AS` leaves: the soft limit of `/proc/self/limits` minus `VmSize`.
fn address_space_left() -> Option<f64> {
    let limits = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = limits
        .lines()
        .find(|l| l.starts_with("Max address space"))?;
    let soft = line["Max address space".len()..]
        .split_whitespace()
        .next()?;
    let soft: f64 = soft.parse().ok()?; // "unlimited" does not parse: no limit.
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let used = field(&status, "VmSize:", 1024.0).unwrap_or(0.0);
    Some((soft - used).max(0.0))
}

/// The cgroup of this process (v2 unified, else v1 memory controller) and what its limit
/// leaves, with the file it came from.
fn cgroup_left() -> Option<(f64, String)> {
    let own = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let root = Path::new("/sys/fs/cgroup");
    for line in own.lines() {
        let mut parts = line.splitn(3, ':');
        let (_, controllers, path) = (parts.next()?, parts.next()?, parts.next()?);
        let rel = path.trim_start_matches('/');
        let (dir, limit_file, usage_file) = if controllers.is_empty() {
            (root.join(rel), "memory.max", "memory.current")
        } else if controllers.split(',').any(|c| c == "memory") {
            (
                root.join("memory").join(rel),
                "memory.limit_in_bytes",
                "memory.usage_in_bytes",
            )
        } else {
            continue;
        };
        // The tightest limit on the way up to the root applies.
        let mut best: Option<(f64, String)> = None;
        let mut d = Some(dir.as_path());
        while let Some(here) = d {
            if !here.starts_with(root) {
                break;
            }
            let limit = std::fs::read_to_string(here.join(limit_file))
                .ok()
                .and_then(|t| t.trim().parse::<f64>().ok())
                // v1 says "no limit" with a huge number.
                .filter(|v| *v < 1e18);
            if let Some(limit) = limit {
                let used = std::fs::read_to_string(here.join(usage_file))
                    .ok()
                    .and_then(|t| t.trim().parse::<f64>().ok())
                    .unwrap_or(0.0);
                let left = (limit - used).max(0.0);
                if best.as_ref().is_none_or(|(b, _)| left < *b) {
                    best = Some((left, here.join(limit_file).display().to_string()));
                }
            }
            d = here.parent();
        }
        if best.is_some() {
            return best;
        }
    }
    None
}

/// The memory this process may still allocate: the smallest of [`MemoryLimit`]'s sources
/// that can be read; `None` where none can.
pub fn limit() -> Option<MemoryLimit> {
    let mut candidates: Vec<MemoryLimit> = Vec::new();
    if let Some(b) = mem_available() {
        candidates.push(MemoryLimit {
            bytes: b,
            source: "MemAvailable of /proc/meminfo".into(),
        });
    }
    if let Some(b) = address_space_left() {
        candidates.push(MemoryLimit {
            bytes: b,
            source: "the address-space limit RLIMIT_AS (ulimit -v) less what is mapped".into(),
        });
    }
    if let Some((b, file)) = cgroup_left() {
        candidates.push(MemoryLimit {
            bytes: b,
            source: format!("the cgroup limit {file} less current use"),
        });
    }
    candidates
        .into_iter()
        .min_by(|a, b| a.bytes.total_cmp(&b.bytes))
}

/// Refuses an allocation of `needed_bytes` for `what` when it exceeds [`SAFE_FRACTION`] of
/// [`limit`]; `hint` says what to change. Non-finite or negative estimates are refused too
/// (they come from overflowing sizes).
pub fn check(what: &str, needed_bytes: f64, hint: &str) -> Result<(), MemoryError> {
    let refuse = |limit: MemoryLimit| MemoryError {
        what: what.to_owned(),
        needed_bytes,
        limit,
        hint: hint.to_owned(),
    };
    if !(needed_bytes.is_finite() && needed_bytes >= 0.0) {
        return Err(refuse(MemoryLimit {
            bytes: 0.0,
            source: "a size that overflows".into(),
        }));
    }
    match limit() {
        Some(l) if needed_bytes > SAFE_FRACTION * l.bytes => Err(refuse(l)),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limit_is_read_and_a_huge_allocation_is_refused_with_its_source() {
        let l = limit().expect("Linux has /proc/meminfo");
        assert!(l.bytes > 0.0, "{l:?}");
        let e = check("a test array", 1e30, "use a smaller one")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("a test array needs about 1e21 GB")
                && e.contains(&l.source)
                && e.ends_with("use a smaller one"),
            "{e}"
        );
        assert!(check("a small array", 1e3, "").is_ok());
        assert!(check("an overflow", f64::INFINITY, "").is_err());
    }

    #[test]
    fn fields_are_parsed_by_key() {
        let text = "MemTotal:       24000000 kB\nMemAvailable:   12000000 kB\n";
        assert_eq!(
            field(text, "MemAvailable:", 1024.0),
            Some(12_000_000.0 * 1024.0)
        );
        assert_eq!(field(text, "Missing:", 1.0), None);
    }
}
