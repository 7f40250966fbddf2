//! `loci-config`: the one typed experiment configuration.
//!
//! Every front end *produces* an [`ExperimentConfig`] — command-line flags (`loci run …`),
//! Lua experiment files (`loci run FILE.lua`), JSON configuration files (`loci run
//! FILE.json`, what `loci print-config` prints), the demo, and sweep manifests — and a run
//! *consumes* it. Nothing downstream knows which front end made it, which is why a run from
//! flags, from the equivalent Lua script and from the demo is byte-identical.
//!
//! Key design decision: components are **open**. An extractor, matcher, expert or filter is a
//! [`ComponentConfig`] — a registered `type` name and a JSON object of options — not a Rust
//! enum of the built-ins, because plugins add components at run time. The component registry
//! (in the `loci` binary, the composition root) owns each component's typed options: it
//! validates them strictly (unknown key → error naming it), fills in their defaults and builds
//! the component. A configuration is *resolved* once every component's options have been
//! validated and completed; `loci print-config` prints resolved configurations, so what it
//! shows is exactly what runs.
//!
//! The defaults that belong to no component (grid, outputs, logging) live here, as the
//! paper's numbers with their sections; each component's defaults live in its crate.
//!
//! Serialisation: JSON, with the field names below, `deny_unknown_fields` everywhere. A
//! component is written `{"type": "msm", "options": {…}}` (experts add `"weight"`);
//! [`ComponentConfig::from_table`] also accepts the Cartographer-style flat form that Lua
//! scripts use, `{type = "msm", threshold = 0.8}`.

pub mod options;

pub use options::{DEFAULT_PRIOR_SIGMA_M, OptionDoc, PriorChoice, option_docs, plugin_schema};

use loci_core::grid::DEFAULT_PATCH_SIDE_M;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::path::PathBuf;

/// Serialises an `f32` as the shortest decimal that reads back as the same `f32` (`0.8`,
/// not `0.800000011920929`), for `#[serde(serialize_with = "loci_config::f32_shortest")]`.
pub fn f32_shortest<S: serde::Serializer>(x: &f32, s: S) -> Result<S::Ok, S::Error> {
    match x.to_string().parse::<f64>() {
        Ok(v) if x.is_finite() => s.serialize_f64(v),
        _ => s.serialize_f32(*x),
    }
}

/// Version of the configuration format (printed in every resolved configuration).
pub const CONFIG_VERSION: u32 = 1;

/// The built-in components' registered names, written once: the registry registers them,
/// front ends that compose configurations in code (the demo, `fit-sigma`) and the component
/// crates' plugin builds (the MSM plugin's matchers) use them.
pub mod names {
    /// The MSM expert.
    pub const MSM: &str = "msm";
    /// The far-field expert (landmarks seen at a bearing).
    pub const BEARING: &str = "bearing";
    /// The oracle expert.
    pub const ORACLE: &str = "oracle";
    /// The WAG image expert.
    pub const WAG: &str = "wag";
    /// The simulated image expert.
    pub const WAG_SIM: &str = "wag-sim";
    /// The simulated extractor.
    pub const SIMULATED: &str = "simulated";
    /// The replay extractor.
    pub const REPLAY: &str = "replay";
    /// The live VLM extractor.
    pub const VLM: &str = "vlm";
    /// The offline OCR extractor.
    pub const OCR: &str = "ocr";
    /// The learned matcher.
    pub const LEARNED: &str = "learned";
    /// The tag-similarity matcher.
    pub const TAG_SIMILARITY: &str = "tag-similarity";
    /// The coarse-class matcher.
    pub const COARSE: &str = "coarse";
    /// The histogram filter.
    pub const HISTOGRAM: &str = "histogram";
    /// The particle filter.
    pub const PARTICLE: &str = "particle";
    /// The reference component of each kind: a plugin given by library path or name.
    pub const PLUGIN: &str = "plugin";
}

/// The default filter's registered name.
pub const DEFAULT_FILTER: &str = names::HISTOGRAM;
/// The extractor used when an expert needs annotations and none is configured.
pub const DEFAULT_EXTRACTOR: &str = names::SIMULATED;
/// The MSM expert's matcher when none is given (the learned correspondence classifier).
pub const DEFAULT_MATCHER: &str = names::LEARNED;
/// Spacing of the mass-within curves in `summary.json` and the figure, metres.
pub const DEFAULT_CURVE_STEP_M: f64 = 10.0;
/// Paths whose belief heatmap is logged to Rerun at every step (the first N).
pub const DEFAULT_RERUN_BELIEFS: usize = 3;
/// Most paths whose beliefs a recording may log at every step.
pub const MAX_RERUN_BELIEFS: usize = 1000;
/// Default size budget of a Rerun recording, MB (steps past it are not logged, with a
/// warning): a few paths of beliefs on a county grid stay well inside it.
pub const DEFAULT_RERUN_MAX_MB: f64 = 1024.0;

/// Errors in the shape of a configuration (component options are checked by the registry).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A component table without a string `type`.
    #[error("{}{message}", at_prefix(at))]
    BadComponent {
        /// Where, e.g. `experts[2]`.
        at: String,
        /// What is wrong.
        message: String,
    },
    /// A value out of range.
    #[error("`{at}` = {value}: {why}")]
    OutOfRange {
        /// The key.
        at: String,
        /// The value.
        value: String,
        /// The rule.
        why: String,
    },
    /// Not JSON of this format.
    #[error("{source_name}: {message}")]
    Parse {
        /// The file or front end.
        source_name: String,
        /// serde's message with the key path.
        message: String,
    },
}

fn at_prefix(at: &str) -> String {
    if at.is_empty() {
        String::new()
    } else {
        format!("at `{at}`: ")
    }
}

/// One experiment: inputs, components, outputs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// A label for logs, summaries and sweep tables.
    #[serde(default)]
    pub name: Option<String>,
    /// The landmark map (`.lmap`, from `loci map build`).
    pub map: PathBuf,
    /// The path set (from `loci paths`).
    pub paths: PathBuf,
    /// The output directory.
    pub output: PathBuf,
    /// Each pose's picture: a VIGOR-named folder or a CSV `path,lat,lon[,id]`, looked up by
    /// panorama id and handed to every component that reads pictures (the VLM and OCR
    /// extractors, the WAG expert's live encoder); `None`: the run has no pictures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub panoramas: Option<PathBuf>,
    /// Lets simulators (components that observe the ground truth) run on recorded paths
    /// (trajectory windows), where a run refuses them by default: a simulator there would
    /// observe the recorded GPS track.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub allow_simulated_on_recorded: bool,
    /// Patch and cell grids.
    #[serde(default)]
    pub grid: GridConfig,
    /// The filter (default: the histogram filter).
    #[serde(default = "default_filter")]
    pub filter: ComponentConfig,
    /// Where annotations come from; `None` → [`DEFAULT_EXTRACTOR`] when an expert needs
    /// annotations. Not built when no expert needs annotations.
    #[serde(default)]
    pub extractor: Option<ComponentConfig>,
    /// The product of experts, in order (empty: odometry only).
    #[serde(default)]
    pub experts: Vec<ExpertConfig>,
    /// Plugin libraries to register under the names they report before the components are
    /// resolved.
    #[serde(default)]
    pub plugins: Vec<PathBuf>,
    /// How the experts are fused beyond their weights.
    #[serde(default)]
    pub fusion: FusionConfig,
    /// What the run writes besides the fixed files.
    #[serde(default)]
    pub outputs: OutputsConfig,
    /// Live logging.
    #[serde(default)]
    pub logging: LoggingConfig,
}

fn default_filter() -> ComponentConfig {
    ComponentConfig::new(DEFAULT_FILTER)
}

/// `grid = { … }`: the overhead patches the experts score and the filter's cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridConfig {
    /// Side of the square patches, metres (paper §Dataset: 640 px at zoom 20 ≈ 73 m).
    #[serde(default = "default_patch_side_m")]
    pub patch_side_m: f64,
    /// Distance between patch centres, metres (`None`: half the side, 50 % overlap, paper
    /// §Dataset).
    #[serde(default)]
    pub patch_stride_m: Option<f64>,
    /// Patch centres from a file (VIGOR `satellite_<lat>_<lon>.png` names or `lat,lon`
    /// lines) instead of the lattice.
    #[serde(default)]
    pub patch_centres: Option<PathBuf>,
    /// Side of the filter's cells, metres. `None` (the default): a quarter of the patch side
    /// on the patch lattice, so that every patch covers exactly 4 × 4 cells (the reference:
    /// 160 px cells for 640 px patches, 18.25 m for 73 m; the paper says "~20 m",
    /// §Path Experiment Setup). A value covers the map's extent with cells of that side.
    #[serde(default)]
    pub cell_size_m: Option<f64>,
}

fn default_patch_side_m() -> f64 {
    DEFAULT_PATCH_SIDE_M
}

impl Default for GridConfig {
    fn default() -> Self {
        GridConfig {
            patch_side_m: DEFAULT_PATCH_SIDE_M,
            patch_stride_m: None,
            patch_centres: None,
            cell_size_m: None,
        }
    }
}

/// A component chosen by its registered name, with its options. It reads the nested form
/// `{"type": …, "options": {…}}` and the flat form `{"type": …, <option> = …}`; it is
/// written in the nested form.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Map<String, Value>")]
pub struct ComponentConfig {
    /// The registered name (`loci plugin list` shows them).
    #[serde(rename = "type")]
    pub type_name: String,
    /// Its options; the registry validates them against the component's schema.
    pub options: Map<String, Value>,
}

impl schemars::JsonSchema for ComponentConfig {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "ComponentConfig".into()
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "A component table: its registered `type` and its options.",
            "type": "object",
            "properties": {"type": {"type": "string"}},
            "required": ["type"]
        })
    }
}

impl ComponentConfig {
    /// `type_name` with no options (every option at its default).
    pub fn new(type_name: &str) -> ComponentConfig {
        ComponentConfig {
            type_name: type_name.to_owned(),
            options: Map::new(),
        }
    }

    /// With option `key` set to `value`.
    pub fn with(mut self, key: &str, value: impl Into<Value>) -> ComponentConfig {
        self.options.insert(key.to_owned(), value.into());
        self
    }

    /// A component from a table: `type` (required) and its options, either nested —
    /// `{type, options = {…}}`, the form this crate writes — or flat — `{type, <option> = …}`,
    /// the form Lua scripts use. A table is nested when `options` is its only key besides
    /// `type` and the `reserved` keys; otherwise every other key, `options` included, is an
    /// option (so `{ type = "plugin", library = …, options = {…} }` gives the `plugin`
    /// component its own `options` option). `reserved` keys (e.g. `weight`) are taken out and
    /// returned.
    pub fn from_table(
        table: &Map<String, Value>,
        reserved: &[&str],
        at: &str,
    ) -> Result<(ComponentConfig, Map<String, Value>), ConfigError> {
        let bad = |message: String| ConfigError::BadComponent {
            at: at.to_owned(),
            message,
        };
        let type_name = match table.get("type") {
            Some(Value::String(t)) => t.clone(),
            Some(other) => return Err(bad(format!("`type` must be a string, got {other}"))),
            None => {
                return Err(bad(
                    "missing `type` (the component's registered name)".into()
                ));
            }
        };
        let mut taken = Map::new();
        let mut flat = Map::new();
        for (k, v) in table {
            if k == "type" {
                continue;
            }
            if reserved.contains(&k.as_str()) {
                taken.insert(k.clone(), v.clone());
            } else {
                flat.insert(k.clone(), v.clone());
            }
        }
        let options = if flat.len() == 1 && flat.contains_key("options") {
            match flat.get("options") {
                Some(Value::Object(o)) => o.clone(),
                // An empty Lua table may arrive as an empty list.
                Some(Value::Array(a)) if a.is_empty() => Map::new(),
                Some(other) => {
                    return Err(bad(format!("`options` must be a table, got {other}")));
                }
                None => Map::new(),
            }
        } else {
            flat
        };
        Ok((ComponentConfig { type_name, options }, taken))
    }
}

impl TryFrom<Map<String, Value>> for ComponentConfig {
    type Error = ConfigError;
    fn try_from(m: Map<String, Value>) -> Result<Self, ConfigError> {
        Ok(ComponentConfig::from_table(&m, &[], "")?.0)
    }
}

impl TryFrom<Map<String, Value>> for ExpertConfig {
    type Error = ConfigError;
    fn try_from(m: Map<String, Value>) -> Result<Self, ConfigError> {
        ExpertConfig::from_table(&m, "")
    }
}

/// One expert of the product: a component and its exponent (read in the flat or the nested
/// form like [`ComponentConfig`], plus `weight`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Map<String, Value>")]
pub struct ExpertConfig {
    /// The registered name.
    #[serde(rename = "type")]
    pub type_name: String,
    /// Exponent in the product of experts (tempering); the fused patch log-likelihood is
    /// `Σ_e weight_e · ll_e`. Finite and ≥ 0.
    #[serde(serialize_with = "f32_shortest")]
    pub weight: f32,
    /// Its options.
    pub options: Map<String, Value>,
}

impl ExpertConfig {
    /// An expert at weight 1.
    pub fn new(component: ComponentConfig) -> ExpertConfig {
        ExpertConfig {
            type_name: component.type_name,
            weight: 1.0,
            options: component.options,
        }
    }

    /// The expert as a component (name and options).
    pub fn component(&self) -> ComponentConfig {
        ComponentConfig {
            type_name: self.type_name.clone(),
            options: self.options.clone(),
        }
    }

    /// From a table in the flat or nested form; `weight` must be a number.
    pub fn from_table(table: &Map<String, Value>, at: &str) -> Result<ExpertConfig, ConfigError> {
        let (c, taken) = ComponentConfig::from_table(table, &["weight"], at)?;
        let weight = match taken.get("weight") {
            None => 1.0,
            Some(Value::Number(n)) => n.as_f64().unwrap_or(f64::NAN) as f32,
            Some(other) => {
                return Err(ConfigError::BadComponent {
                    at: at.to_owned(),
                    message: format!("`weight` must be a number, got {other}"),
                });
            }
        };
        let e = ExpertConfig {
            weight,
            ..ExpertConfig::new(c)
        };
        e.check(at)?;
        Ok(e)
    }

    /// The weight rule.
    pub fn check(&self, at: &str) -> Result<(), ConfigError> {
        if !(self.weight.is_finite() && self.weight >= 0.0) {
            return Err(ConfigError::OutOfRange {
                at: if at.is_empty() {
                    "weight".into()
                } else {
                    format!("{at}.weight")
                },
                value: self.weight.to_string(),
                why: "must be finite and >= 0".into(),
            });
        }
        Ok(())
    }
}

/// `fusion = { … }`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusionConfig {
    /// A per-step rule that decides the experts' weights, written in Lua.
    #[serde(default)]
    pub rule: Option<FusionRuleRef>,
}

/// Where a Lua fusion rule lives: the `fusion.rule` function of the experiment that the
/// script `script` returns. A configuration names the script rather than carrying the
/// function, so that it stays plain data that can be printed, hashed and run again.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusionRuleRef {
    /// The experiment script whose resolved table holds the rule.
    pub script: PathBuf,
    /// Where the function is written (`file:first-last`), for people.
    #[serde(default)]
    pub defined_at: Option<String>,
}

/// `outputs = { … }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputsConfig {
    /// Spacing of the mass-within curves in `summary.json` and the figure, metres.
    #[serde(default = "default_curve_step_m")]
    pub curve_step_m: f64,
}

fn default_curve_step_m() -> f64 {
    DEFAULT_CURVE_STEP_M
}

impl Default for OutputsConfig {
    fn default() -> Self {
        OutputsConfig {
            curve_step_m: DEFAULT_CURVE_STEP_M,
        }
    }
}

/// `logging = { … }`: Rerun.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoggingConfig {
    /// Save a Rerun recording (`.rrd`) here.
    #[serde(default)]
    pub rerun: Option<PathBuf>,
    /// Stream to a running Rerun viewer at this URL.
    #[serde(default)]
    pub rerun_connect: Option<String>,
    /// Paths whose belief heatmap is logged at every step (the first N).
    #[serde(default = "default_rerun_beliefs")]
    pub rerun_beliefs: usize,
    /// Size budget of the recording, MB (estimated from what is logged); later steps are
    /// dropped with a warning.
    #[serde(default = "default_rerun_max_mb")]
    pub rerun_max_mb: f64,
}

fn default_rerun_beliefs() -> usize {
    DEFAULT_RERUN_BELIEFS
}

fn default_rerun_max_mb() -> f64 {
    DEFAULT_RERUN_MAX_MB
}

impl Default for LoggingConfig {
    fn default() -> Self {
        LoggingConfig {
            rerun: None,
            rerun_connect: None,
            rerun_beliefs: DEFAULT_RERUN_BELIEFS,
            rerun_max_mb: DEFAULT_RERUN_MAX_MB,
        }
    }
}

impl ExperimentConfig {
    /// A configuration with every default: odometry only, histogram filter, paper grid.
    pub fn new(map: PathBuf, paths: PathBuf, output: PathBuf) -> ExperimentConfig {
        ExperimentConfig {
            name: None,
            map,
            paths,
            output,
            panoramas: None,
            allow_simulated_on_recorded: false,
            grid: GridConfig::default(),
            filter: default_filter(),
            extractor: None,
            experts: Vec::new(),
            plugins: Vec::new(),
            fusion: FusionConfig::default(),
            outputs: OutputsConfig::default(),
            logging: LoggingConfig::default(),
        }
    }

    /// Parses JSON (a file written by `loci print-config`), strictly; `source_name` names
    /// it in errors.
    pub fn from_json(text: &str, source_name: &str) -> Result<ExperimentConfig, ConfigError> {
        let mut de = serde_json::Deserializer::from_str(text);
        let c: ExperimentConfig =
            serde::Deserialize::deserialize(&mut de).map_err(|e| ConfigError::Parse {
                source_name: source_name.to_owned(),
                message: e.to_string(),
            })?;
        de.end().map_err(|e| ConfigError::Parse {
            source_name: source_name.to_owned(),
            message: e.to_string(),
        })?;
        c.check()?;
        Ok(c)
    }

    /// The checks that need no registry: positive grid sizes and curve step, valid weights.
    pub fn check(&self) -> Result<(), ConfigError> {
        let positive = |at: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::OutOfRange {
                    at: at.to_owned(),
                    value: v.to_string(),
                    why: "must be a positive finite number".into(),
                })
            }
        };
        positive("grid.patch_side_m", self.grid.patch_side_m)?;
        if let Some(s) = self.grid.patch_stride_m {
            positive("grid.patch_stride_m", s)?;
        }
        if let Some(c) = self.grid.cell_size_m {
            positive("grid.cell_size_m", c)?;
        }
        positive("outputs.curve_step_m", self.outputs.curve_step_m)?;
        positive("logging.rerun_max_mb", self.logging.rerun_max_mb)?;
        if self.logging.rerun_beliefs > MAX_RERUN_BELIEFS {
            return Err(ConfigError::OutOfRange {
                at: "logging.rerun_beliefs".into(),
                value: self.logging.rerun_beliefs.to_string(),
                why: format!("must be 0–{MAX_RERUN_BELIEFS} paths"),
            });
        }
        for (i, e) in self.experts.iter().enumerate() {
            e.check(&format!("experts[{}]", i + 1))?;
        }
        Ok(())
    }

    /// The configuration as pretty JSON (what `loci print-config` prints).
    pub fn to_json_pretty(&self) -> String {
        // Serialising plain data with string keys cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// The configuration as a Lua experiment script that returns it (`loci print-config
    /// --lua`): the way to turn a command line into a script.
    pub fn to_lua(&self) -> String {
        let v = serde_json::to_value(self).unwrap_or(Value::Null);
        let mut out = String::from(
            "-- Written by `loci print-config --lua`: a resolved LOCI-rs experiment.\nreturn ",
        );
        lua_value(&v, 0, &mut out);
        out.push('\n');
        out
    }

    /// A stable hash of the configuration's JSON (sweep manifests use it to refuse a
    /// changed experiment).
    pub fn content_hash(&self) -> u64 {
        loci_core::hash::stable_hash(self.to_json_pretty().as_bytes())
    }
}

fn lua_string(s: &str, out: &mut String) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\{}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
}

fn is_lua_name(k: &str) -> bool {
    const KEYWORDS: [&str; 22] = [
        "and", "break", "do", "else", "elseif", "end", "false", "for", "function", "goto", "if",
        "in", "local", "nil", "not", "or", "repeat", "return", "then", "true", "until", "while",
    ];
    let mut chars = k.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !KEYWORDS.contains(&k)
}

fn lua_value(v: &Value, depth: usize, out: &mut String) {
    let pad = "  ".repeat(depth + 1);
    match v {
        // A missing key is nil in Lua: the default applies, as in the JSON.
        Value::Null => out.push_str("nil"),
        Value::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
        Value::Number(n) => {
            // Floats keep a decimal point so that Lua reads them back as floats.
            let s = n.to_string();
            out.push_str(&s);
            if n.is_f64() && !s.contains(['.', 'e', 'E']) {
                out.push_str(".0");
            }
        }
        Value::String(s) => lua_string(s, out),
        Value::Array(a) => {
            if a.is_empty() {
                out.push_str("{}");
                return;
            }
            out.push_str("{\n");
            for x in a {
                out.push_str(&pad);
                lua_value(x, depth + 1, out);
                out.push_str(",\n");
            }
            out.push_str(&"  ".repeat(depth));
            out.push('}');
        }
        Value::Object(m) => {
            let entries: Vec<(&String, &Value)> = m.iter().filter(|(_, x)| !x.is_null()).collect();
            if entries.is_empty() {
                out.push_str("{}");
                return;
            }
            out.push_str("{\n");
            for (k, x) in entries {
                out.push_str(&pad);
                if is_lua_name(k) {
                    out.push_str(k);
                } else {
                    out.push('[');
                    lua_string(k, out);
                    out.push(']');
                }
                out.push_str(" = ");
                lua_value(x, depth + 1, out);
                out.push_str(",\n");
            }
            out.push_str(&"  ".repeat(depth));
            out.push('}');
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn sample() -> ExperimentConfig {
        let mut c = ExperimentConfig::new("m.lmap".into(), "p.json".into(), "out/x".into());
        c.name = Some("sample".into());
        c.experts.push(ExpertConfig {
            weight: 0.5,
            ..ExpertConfig::new(
                ComponentConfig::new("msm")
                    .with("threshold", 0.8)
                    .with("matcher", json!({"type": "coarse", "options": {}})),
            )
        });
        c
    }

    #[test]
    fn json_round_trips_and_is_strict() {
        let c = sample();
        let text = c.to_json_pretty();
        assert_eq!(ExperimentConfig::from_json(&text, "x.json").unwrap(), c);
        let bad = text.replace("\"grid\"", "\"gird\"");
        let e = ExperimentConfig::from_json(&bad, "x.json").unwrap_err();
        assert!(e.to_string().contains("unknown field `gird`"), "{e}");
        assert!(e.to_string().starts_with("x.json:"), "{e}");
    }

    #[test]
    fn defaults_are_the_papers() {
        let c: ExperimentConfig =
            serde_json::from_value(json!({"map": "m", "paths": "p", "output": "o"})).unwrap();
        assert_eq!(c.grid.patch_side_m, 73.0);
        assert_eq!(c.grid.cell_size_m, None);
        assert_eq!(c.filter.type_name, "histogram");
        assert_eq!(c.outputs.curve_step_m, 10.0);
        assert!(c.experts.is_empty() && c.extractor.is_none());
    }

    #[test]
    fn flat_and_nested_component_tables() {
        let t = json!({"type": "msm", "threshold": 0.5, "weight": 2});
        let e = ExpertConfig::from_table(t.as_object().unwrap(), "experts[1]").unwrap();
        assert_eq!(e.type_name, "msm");
        assert_eq!(e.weight, 2.0);
        assert_eq!(e.options["threshold"], json!(0.5));
        let nested = json!({"type": "msm", "weight": 2, "options": {"sigma_l": 0.3}});
        let e = ExpertConfig::from_table(nested.as_object().unwrap(), "experts[1]").unwrap();
        assert_eq!(e.options, *json!({"sigma_l": 0.3}).as_object().unwrap());
        // With other keys beside it, `options` is an option of its own (the `plugin`
        // component's).
        let plugin = json!({"type": "plugin", "library": "x.so", "options": {"sigma_m": 1}});
        let e = ExpertConfig::from_table(plugin.as_object().unwrap(), "experts[1]").unwrap();
        assert_eq!(e.options["library"], json!("x.so"));
        assert_eq!(e.options["options"], json!({"sigma_m": 1}));
        let untyped = json!({"threshold": 0.5});
        let err = ComponentConfig::from_table(untyped.as_object().unwrap(), &[], "extractor")
            .unwrap_err();
        assert!(
            err.to_string().contains("at `extractor`: missing `type`"),
            "{err}"
        );
        let bad_weight = json!({"type": "msm", "weight": -1});
        let err =
            ExpertConfig::from_table(bad_weight.as_object().unwrap(), "experts[2]").unwrap_err();
        assert!(err.to_string().contains("experts[2].weight"), "{err}");
    }

    #[test]
    fn lua_output_quotes_what_it_must() {
        let mut c = sample();
        c.experts[0]
            .options
            .insert("odd key".into(), json!("a \"quoted\"\nline"));
        let lua = c.to_lua();
        assert!(
            lua.contains("[\"odd key\"] = \"a \\\"quoted\\\"\\nline\""),
            "{lua}"
        );
        assert!(lua.contains("patch_side_m = 73.0"), "{lua}");
        assert!(lua.contains("weight = 0.5"), "{lua}");
        assert!(!lua.contains("nil"), "{lua}");
    }

    #[test]
    fn f32_options_print_as_typed() {
        let mut c = sample();
        c.experts[0].weight = 0.3;
        let v = serde_json::to_value(&c).unwrap();
        assert_eq!(v["experts"][0]["weight"].to_string(), "0.3");
        let back: ExperimentConfig = serde_json::from_value(v).unwrap();
        assert_eq!(back.experts[0].weight, 0.3f32);
    }

    #[test]
    fn bad_numbers_are_named() {
        let mut c = sample();
        c.grid.cell_size_m = Some(0.0);
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains("grid.cell_size_m"), "{e}");
    }
}
