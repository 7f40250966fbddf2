//! The `plugin` component of each kind: a plugin given by library path or registered name.

use crate::builtins::names::PLUGIN;
use crate::error::{Context, Result, bail};
use crate::{ComponentOptions, Registry, Spec, build_plugin, is_path, resolve_plugin_options};
use loci_plugin::abi::Kind;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::marker::PhantomData;
use std::path::PathBuf;

/// The kind a [`PluginRef`] registration is for.
pub trait PluginKind: 'static {
    /// The kind.
    const KIND: Kind;
}
/// Experts.
pub struct ExpertKind;
/// Extractors.
pub struct ExtractorKind;
/// Matchers.
pub struct MatcherKind;
/// Filters.
pub struct FilterKind;
impl PluginKind for ExpertKind {
    const KIND: Kind = Kind::Expert;
}
impl PluginKind for ExtractorKind {
    const KIND: Kind = Kind::Extractor;
}
impl PluginKind for MatcherKind {
    const KIND: Kind = Kind::Matcher;
}
impl PluginKind for FilterKind {
    const KIND: Kind = Kind::Filter;
}

/// `{ type = "plugin", library = PATH|NAME, options = { … } }`: a plugin given by its
/// library path (not opened until the run, so a script can be checked before its plugin is
/// built) or by its registered name (then its options are checked against its schema).
#[derive(Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields, bound = "")]
#[schemars(bound = "")]
pub struct PluginRef<K: PluginKind> {
    /// The plugin: a library path (.so) or the name it is registered under (required).
    pub library: Option<PathBuf>,
    /// The plugin's own options, a table.
    pub options: Map<String, Value>,
    #[serde(skip)]
    kind: PhantomData<K>,
}

impl<K: PluginKind> Default for PluginRef<K> {
    fn default() -> Self {
        PluginRef {
            library: None,
            options: Map::new(),
            kind: PhantomData,
        }
    }
}

impl<K: PluginKind> ComponentOptions for PluginRef<K> {
    fn resolve(&mut self, registry: &Registry, at: &str) -> Result<()> {
        let Some(lib) = &self.library else {
            bail!("at `{at}`: a plugin needs `library`, a library path or a registered name");
        };
        if !is_path(lib) {
            let l = registry
                .plugin(K::KIND, lib)
                .with_context(|| format!("at `{at}.library`"))?;
            self.options = resolve_plugin_options(
                &l,
                std::mem::take(&mut self.options),
                &format!("{at}.options"),
            )?;
        }
        Ok(())
    }
}

pub(super) fn register_plugin_ref<K: PluginKind>(r: &mut Registry, summary: &'static str) {
    r.register::<PluginRef<K>, _>(
        Spec {
            kind: K::KIND,
            name: PLUGIN,
            summary,
            needs_annotations: true,
            simulator: false,
        },
        |o, ctx| {
            let Some(spec) = &o.library else {
                bail!("a plugin needs `library`");
            };
            let lib = ctx.registry.plugin(K::KIND, spec)?;
            let options = if is_path(spec) {
                resolve_plugin_options(&lib, o.options.clone(), "options")?
            } else {
                o.options.clone()
            };
            build_plugin(K::KIND, &lib, &options, ctx)
        },
    );
}
