//! The plugin's own declarations: its manifest (ABI 1.2) and options schema (ABI 1.1).

/// Parses a plugin manifest (ABI 1.2): a JSON object with an optional boolean `simulator`
/// (empty text: no declarations); returns whether the plugin is a simulator.
pub fn parse_manifest(text: &str) -> Result<bool, String> {
    if text.trim().is_empty() {
        return Ok(false);
    }
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
    let Some(m) = v.as_object() else {
        return Err(format!("expected a JSON object, got {v}"));
    };
    if let Some(k) = m.keys().find(|k| k.as_str() != "simulator") {
        return Err(format!("unknown key `{k}` (known: simulator)"));
    }
    match m.get("simulator") {
        None => Ok(false),
        Some(serde_json::Value::Bool(b)) => Ok(*b),
        Some(other) => Err(format!("`simulator` must be true or false, got {other}")),
    }
}

/// Parses an options schema: a JSON object whose every value is an object with a
/// `default` (any JSON) and an optional string `doc`.
pub fn parse_options_schema(
    text: &str,
) -> Result<serde_json::Map<String, serde_json::Value>, String> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| {
        // The SDK reports a schema it could not derive as text that is not JSON; show it.
        let head: String = text.chars().take(300).collect();
        format!("not JSON ({e}): {head}")
    })?;
    let serde_json::Value::Object(m) = v else {
        return Err(format!("expected a JSON object of options, got {v}"));
    };
    for (k, spec) in &m {
        let ok = spec.as_object().is_some_and(|o| {
            o.contains_key("default")
                && o.get("doc").is_none_or(serde_json::Value::is_string)
                && o.keys().all(|k| k == "default" || k == "doc")
        });
        if !ok {
            return Err(format!(
                "option `{k}`: expected {{\"default\": …, \"doc\": \"…\"}}, got {spec}"
            ));
        }
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::parse_manifest;

    #[test]
    fn a_manifest_declares_a_simulator_strictly() {
        assert_eq!(parse_manifest(""), Ok(false));
        assert_eq!(parse_manifest("{}"), Ok(false));
        assert_eq!(parse_manifest(r#"{"simulator": false}"#), Ok(false));
        assert_eq!(parse_manifest(r#"{"simulator": true}"#), Ok(true));
        for bad in [
            r#"{"simulator": "yes"}"#,
            r#"{"simulatr": true}"#,
            "[true]",
            "{",
        ] {
            assert!(parse_manifest(bad).is_err(), "{bad}");
        }
    }
}
