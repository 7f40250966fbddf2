//! The `provenance` block of every run's `summary.json` (`loci run`, Lua experiments, the
//! demo's methods and `loci sweep merge` alike): what built the numbers and from which
//! bytes.
//!
//! - `loci_version`, `git_commit` (the checkout the binary was built from; `-dirty` with
//!   uncommitted changes; `null` outside git);
//! - `map`: its path, format version and the payload CRC-32 from its header (the map is not
//!   re-hashed: the header's checksum covers every payload byte);
//! - `files`: every other file the configuration names — the path file, models, embeddings,
//!   plugins, the script holding a fusion rule — found by walking the configuration, and
//!   the experiment file the run came from (`script`), with the
//!   learned matcher's default model resolved (`"model": null` means the shipped one) and a
//!   saved model's JSON header beside its weights, each
//!   with its size and 64-bit FNV-1a (files above [`MAX_HASHED_BYTES`] get their size only).
//!
//! Wall time stays in `timing.json`: `summary.json` is a function of the configuration and
//! its input bytes, so a sweep's merge reproduces a single run's byte for byte.

use loci_config::ExperimentConfig;
use serde_json::{Value, json};
use std::path::Path;

/// Files larger than this are recorded by size only (hashing a multi-GB embedding store at
/// every run would cost seconds).
pub const MAX_HASHED_BYTES: u64 = 256 << 20;

fn file_entry(role: &str, path: &Path) -> Value {
    let bytes = std::fs::metadata(path).map(|m| m.len()).ok();
    let hash = bytes
        .filter(|b| *b <= MAX_HASHED_BYTES)
        .and_then(|_| std::fs::read(path).ok())
        .map(|data| format!("{:016x}", loci_core::hash::stable_hash(&data)));
    json!({ "role": role, "path": normalised(path).display().to_string(), "bytes": bytes, "fnv1a64": hash })
}

/// `path` with `.` components dropped and each `..` taking away the name before it
/// (`models/x/../m.json` → `models/m.json`), lexically: what a reader compares. A `..` with
/// no name before it (`../m.json`) is kept.
pub fn normalised(path: &Path) -> std::path::PathBuf {
    use std::path::Component;
    let mut out: Vec<Component<'_>> = Vec::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.last(), Some(Component::Normal(_))) => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    if out.is_empty() {
        return std::path::PathBuf::from(".");
    }
    out.iter().collect()
}

/// Every string in `v` that names an existing file, with its JSON path (`experts[1].…`).
fn walk(v: &Value, at: &str, out: &mut Vec<(String, String)>) {
    match v {
        Value::String(s) if !s.is_empty() && Path::new(s).is_file() => {
            out.push((at.to_owned(), s.clone()));
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                walk(x, &format!("{at}[{}]", i + 1), out);
            }
        }
        Value::Object(m) => {
            // The learned matcher's default model is a file too.
            if m.get("type").and_then(Value::as_str) == Some(loci_config::DEFAULT_MATCHER)
                && m["options"].get("model").is_some_and(Value::is_null)
                && let Some(p) = loci_registry::models::default_model()
            {
                out.push((
                    format!("{at}.options.model (default)"),
                    p.display().to_string(),
                ));
            }
            for (k, x) in m {
                let next = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                walk(x, &next, out);
            }
        }
        _ => {}
    }
}

/// The block for `config`, run from the experiment file `script` when there is one (listed
/// first, role `script`, by its absolute path so a sweep's merge names it as a direct run
/// does; the scripts it includes are part of the resolved configuration).
pub fn of(config: &ExperimentConfig, script: Option<&Path>) -> Value {
    let commit = option_env!("LOCI_GIT_COMMIT").filter(|c| !c.is_empty());
    let map = match loci_core::map::read_header_checksum(&config.map) {
        Ok(Some((version, crc))) => json!({
            "path": config.map.display().to_string(),
            "format_version": version,
            "payload_crc32": crc.map(|c| format!("{c:08x}")),
        }),
        _ => json!({ "path": config.map.display().to_string() }),
    };
    let mut found = Vec::new();
    if let Some(s) = script {
        let abs = std::fs::canonicalize(s).unwrap_or_else(|_| s.to_owned());
        found.push(("script".to_owned(), abs.display().to_string()));
    }
    let v = serde_json::to_value(config).unwrap_or(Value::Null);
    walk(&v, "", &mut found);
    // A saved model's JSON header (beside its weights) is part of the model.
    let headers: Vec<(String, String)> = found
        .iter()
        .filter(|(_, p)| p.ends_with(".safetensors"))
        .filter_map(|(role, p)| {
            let h = Path::new(p).with_extension("json");
            h.is_file()
                .then(|| (format!("{role} header"), h.display().to_string()))
        })
        .collect();
    found.extend(headers);
    let files: Vec<Value> = found
        .iter()
        .filter(|(role, _)| role != "map")
        .map(|(role, p)| file_entry(role, Path::new(p)))
        .collect();
    json!({
        "loci_version": env!("CARGO_PKG_VERSION"),
        "git_commit": commit,
        "map": map,
        "files": files,
    })
}

#[cfg(test)]
mod tests {
    use super::normalised;
    use std::path::Path;

    #[test]
    fn paths_are_recorded_without_dot_components() {
        let n = |p: &str| normalised(Path::new(p)).display().to_string();
        assert_eq!(
            n("/repo/matchers/learned/../../models/m.safetensors"),
            "/repo/models/m.safetensors"
        );
        assert_eq!(n("./out/./paths.json"), "out/paths.json");
        assert_eq!(n("../data/x.pbf"), "../data/x.pbf");
        assert_eq!(n("a/.."), ".");
    }
}
