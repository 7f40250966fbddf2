//! Plugin libraries in the registry: their options checked against the schema they report,
//! their entries, and building their components.

use super::{BuildContext, Built, Entry, FilterStart, Origin};
use crate::error::{Result, bail};
use loci_core::{Filter, FilterError};
use loci_plugin::abi::Kind;
use loci_plugin_host::PluginLibrary;
use serde_json::{Map, Value};
use std::path::Path;
use std::sync::Arc;

/// Validates plugin options against a reported schema: unknown keys are errors, missing
/// ones take their defaults — except options whose default is `null` (required ones), which
/// are left for the plugin to name when they are missing. Without a schema the options pass
/// through.
pub fn resolve_plugin_options(
    lib: &PluginLibrary,
    options: Map<String, Value>,
    at: &str,
) -> Result<Map<String, Value>> {
    let Some(schema) = &lib.meta().options_schema else {
        return Ok(options);
    };
    for k in options.keys() {
        if !schema.contains_key(k) {
            let known: Vec<&str> = schema.keys().map(String::as_str).collect();
            bail!(
                "at `{at}`: unknown field `{k}` for plugin `{}` ({}), expected one of {}",
                lib.meta().name,
                lib.path().display(),
                known.join(", ")
            );
        }
    }
    let mut out = Map::new();
    for (k, spec) in schema {
        match options.get(k) {
            Some(v) => {
                out.insert(k.clone(), v.clone());
            }
            None => {
                if let Some(d) = spec.get("default").filter(|d| !d.is_null()) {
                    out.insert(k.clone(), d.clone());
                }
            }
        }
    }
    Ok(out)
}

/// Builds the component of `kind` that `lib` holds, with `options` (a library of another
/// kind is an error naming both).
pub fn build_plugin(
    kind: Kind,
    lib: &Arc<PluginLibrary>,
    options: &Map<String, Value>,
    ctx: &BuildContext<'_>,
) -> Result<Built> {
    let config = loci_plugin::PluginConfig {
        context: ctx.plugin_context.clone(),
        options: Value::Object(options.clone()),
    };
    let m = lib.meta();
    eprintln!(
        "{} plugin: {} {} from {}",
        m.kind,
        m.name,
        m.version,
        lib.path().display()
    );
    Ok(match kind {
        Kind::Expert => Built::Expert(Arc::new(lib.expert(&config)?)),
        Kind::Extractor => Built::Extractor(Arc::new(lib.extractor(&config)?)),
        Kind::Matcher => Built::Matcher(Arc::new(lib.matcher(&config)?)),
        Kind::Filter => {
            // One instance per path; configured once now so that bad options fail before
            // the run starts. A filter sees cells, not patches: the patch list (megabytes of
            // JSON at county scale) is not sent to every path's instance.
            let mut config = config;
            config.context.patch_centres_m.clear();
            lib.filter(&config)?;
            let lib = lib.clone();
            Built::Filter(Arc::new(move |start: &FilterStart| {
                let mut config = config.clone();
                config.context.path_id = Some(start.path_id);
                config.context.path_start_m = start.start_m.map(|p| [p.x, p.y]);
                lib.filter(&config)
                    .map(|f| Box::new(f) as Box<dyn Filter>)
                    .map_err(|e| {
                        FilterError::Component(loci_core::ComponentError::new(
                            &lib.meta().name,
                            e.to_string(),
                        ))
                    })
            }))
        }
    })
}

pub(super) fn plugin_entry(lib: Arc<PluginLibrary>) -> Entry {
    let meta = lib.meta();
    let defaults = meta.options_schema.as_ref().map(|s| {
        s.iter()
            .map(|(k, spec)| {
                (
                    k.clone(),
                    spec.get("default").cloned().unwrap_or(Value::Null),
                )
            })
            .collect()
    });
    let docs = meta
        .options_schema
        .as_ref()
        .map(|s| {
            s.iter()
                .map(|(k, spec)| {
                    (
                        k.clone(),
                        spec.get("doc")
                            .and_then(Value::as_str)
                            .unwrap_or("")
                            .to_owned(),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let (l1, l2) = (lib.clone(), lib.clone());
    Entry {
        kind: lib.kind(),
        name: meta.name.clone(),
        summary: meta.description.clone(),
        // A plugin is assumed to read annotations (the ABI does not say).
        needs_annotations: true,
        simulator: meta.simulator,
        defaults,
        docs,
        resolve: Box::new(move |options, _r, at| resolve_plugin_options(&l1, options, at)),
        build: Box::new(move |options, ctx| build_plugin(l2.kind(), &l2, options, ctx)),
        origin: Origin::Plugin(lib),
    }
}

pub(super) fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}
