//! The plugin's own declarations: its manifest (ABI 1.2) and options schema (ABI 1.1).

/// Parses a plugin manifest (ABI 1.2): a JSON object with an optional boolean `simulator`
/// (empty text: no declarations); returns whether the plugin is a simulator.
pub(crate) fn parse_manifest(text: &str) -> Result<bool, String> {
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

/// An options schema that is not of the ABI's form.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SchemaError {
    /// Not JSON (the SDK reports a schema it could not derive as such text: shown).
    #[error("not JSON ({message}): {head}")]
    NotJson {
        /// The parser's message.
        message: String,
        /// The text's first 300 characters.
        head: String,
    },
    /// JSON, but not an object of options.
    #[error("expected a JSON object of options, got {got}")]
    NotAnObject {
        /// The value given.
        got: String,
    },
    /// An option not of the form `{"default": …, "doc": "…"}`.
    #[error("option `{key}`: expected {{\"default\": …, \"doc\": \"…\"}}, got {got}")]
    BadOption {
        /// The option.
        key: String,
        /// Its value.
        got: String,
    },
}

/// Parses an options schema: a JSON object whose every value is an object with a
/// `default` (any JSON) and an optional string `doc`.
///
/// # Errors
/// [`SchemaError`], naming the option at fault.
pub fn parse_options_schema(
    text: &str,
) -> Result<serde_json::Map<String, serde_json::Value>, SchemaError> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| SchemaError::NotJson {
        message: e.to_string(),
        head: text.chars().take(300).collect(),
    })?;
    let serde_json::Value::Object(m) = v else {
        return Err(SchemaError::NotAnObject { got: v.to_string() });
    };
    for (k, spec) in &m {
        let ok = spec.as_object().is_some_and(|o| {
            o.contains_key("default")
                && o.get("doc").is_none_or(serde_json::Value::is_string)
                && o.keys().all(|k| k == "default" || k == "doc")
        });
        if !ok {
            return Err(SchemaError::BadOption {
                key: k.clone(),
                got: spec.to_string(),
            });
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
