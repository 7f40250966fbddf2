//! Where a key is written: the parsed table has no line numbers, so an "unknown field"
//! error looks the key up in the script and its includes.

use std::path::PathBuf;

/// `experts[0].threshold` → `experts[1].threshold` (Lua lists count from 1).
pub fn lua_indices(path: &str) -> String {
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
pub fn unknown_key(message: &str, sources: &[PathBuf]) -> String {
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
