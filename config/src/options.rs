//! One options type per component, and everything derived from it.
//!
//! A component's options are one Rust type in the component's crate: serde with
//! `#[serde(default, deny_unknown_fields)]`, a `Default` holding the defaults (the paper's
//! numbers, each with a comment naming its section), and one doc comment per field. That
//! type is the only place an option is written. From it this module derives:
//!
//! - [`option_docs`]: each key with its default and its documentation line (the doc
//!   comment), which `loci plugin list`, the registry's entries and the CLI's help print;
//! - [`plugin_schema`]: the JSON a plugin exports as its options schema (ABI 1.1's
//!   `{"key": {"default": value, "doc": "line"}, …}`), so a plugin's schema cannot drift
//!   from the type its `configure` parses.
//!
//! The documentation comes from the type's JSON Schema (`schemars`), the defaults from
//! serialising `Default::default()` (so a field written with [`crate::f32_shortest`] shows
//! `0.8`, not `0.800000011920929`).

use schemars::JsonSchema;
use serde::Serialize;
use serde_json::{Map, Value};

/// One option of a component: its key, default and documentation line.
#[derive(Clone, Debug, PartialEq)]
pub struct OptionDoc {
    /// The key, as a configuration writes it.
    pub key: String,
    /// The default (`null`: none — the option is optional or required, see the doc).
    pub default: Value,
    /// One line: meaning, units, the paper's value.
    pub doc: String,
}

/// An options type that is not a JSON object with named fields (a bug in the component,
/// caught by its crate's tests).
#[derive(Debug, thiserror::Error)]
#[error("options type `{type_name}`: {why}")]
pub struct OptionsTypeError {
    /// The Rust type.
    pub type_name: String,
    /// What is wrong.
    pub why: String,
}

/// The options of `T` in key order, each with its default and the doc comment of its field
/// (whitespace collapsed to single spaces).
///
/// # Errors
/// `T`'s schema has no `properties` (it is not a struct of named fields) or its default does
/// not serialise to a JSON object.
pub fn option_docs<T: JsonSchema + Default + Serialize>() -> Result<Vec<OptionDoc>, OptionsTypeError>
{
    let type_error = |why: &str| OptionsTypeError {
        type_name: std::any::type_name::<T>().to_owned(),
        why: why.to_owned(),
    };
    let schema = schemars::schema_for!(T);
    let empty = Map::new();
    let properties = match schema.as_value().get("properties") {
        Some(Value::Object(p)) => p,
        // A struct without fields has no `properties`.
        None if schema.as_value().get("type") == Some(&Value::from("object")) => &empty,
        _ => return Err(type_error("its JSON schema has no `properties`")),
    };
    let defaults = match serde_json::to_value(T::default()) {
        Ok(Value::Object(m)) => m,
        Ok(_) => return Err(type_error("its default is not a JSON object")),
        Err(e) => return Err(type_error(&format!("its default does not serialise: {e}"))),
    };
    Ok(properties
        .iter()
        .map(|(key, p)| OptionDoc {
            key: key.clone(),
            default: defaults.get(key).cloned().unwrap_or(Value::Null),
            doc: description(p),
        })
        .collect())
}

/// The doc comment of one property: its title and description, whitespace collapsed.
fn description(property: &Value) -> String {
    let part = |k: &str| property.get(k).and_then(Value::as_str).unwrap_or("");
    let text = format!("{} {}", part("title"), part("description"));
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The options schema a plugin exports for options type `T` (ABI 1.1): a JSON object
/// `{"key": {"default": value, "doc": "line"}, …}` built from [`option_docs`].
///
/// # Errors
/// As [`option_docs`].
pub fn plugin_schema<T: JsonSchema + Default + Serialize>() -> Result<String, OptionsTypeError> {
    let mut out = Map::new();
    for o in option_docs::<T>()? {
        let mut entry = Map::new();
        entry.insert("default".into(), o.default);
        entry.insert("doc".into(), Value::String(o.doc));
        out.insert(o.key, Value::Object(entry));
    }
    Ok(Value::Object(out).to_string())
}

/// A filter's initial belief, by name (the histogram and particle filters and the particle
/// plugin share it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum PriorChoice {
    /// Uniform over the whole grid (the paper's setting, §Evaluation: no initial estimate).
    #[default]
    Uniform,
    /// Gaussian around each path's true start (tracking studies).
    Start,
}

/// Default σ of a filter's start prior, metres.
pub const DEFAULT_PRIOR_SIGMA_M: f64 = 50.0;

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    /// Options of a test component.
    #[derive(Debug, Serialize, Deserialize, JsonSchema)]
    #[serde(default, deny_unknown_fields)]
    struct Example {
        /// Matching threshold in (0, 1] (paper: 0.8; the
        /// reference code 0.3).
        #[serde(serialize_with = "crate::f32_shortest")]
        threshold: f32,
        /// A model file (none: the shipped one).
        model: Option<std::path::PathBuf>,
        /// Initial belief.
        prior: PriorChoice,
    }

    impl Default for Example {
        fn default() -> Self {
            Example {
                threshold: 0.8,
                model: None,
                prior: PriorChoice::Uniform,
            }
        }
    }

    #[test]
    fn docs_come_from_doc_comments_and_defaults_from_default() {
        let docs = option_docs::<Example>().unwrap();
        let keys: Vec<&str> = docs.iter().map(|d| d.key.as_str()).collect();
        assert_eq!(keys, ["model", "prior", "threshold"]);
        assert_eq!(docs[2].default, serde_json::json!(0.8));
        assert_eq!(
            docs[2].doc,
            "Matching threshold in (0, 1] (paper: 0.8; the reference code 0.3)."
        );
        assert_eq!(docs[0].default, Value::Null);
        assert_eq!(docs[1].default, Value::from("uniform"));
    }

    #[test]
    fn plugin_schema_has_the_abi_shape() {
        let s: Value = serde_json::from_str(&plugin_schema::<Example>().unwrap()).unwrap();
        assert_eq!(s["threshold"]["default"], serde_json::json!(0.8));
        assert_eq!(s["prior"]["doc"], "Initial belief.");
        assert_eq!(s.as_object().unwrap().len(), 3);
    }

    #[test]
    fn a_type_without_named_fields_is_refused() {
        let e = option_docs::<u32>().unwrap_err();
        assert!(e.to_string().contains("u32"), "{e}");
    }
}
