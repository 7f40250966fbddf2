//! What the registry holds besides its built-in and plugin entries: experts the hosting
//! program registers while it runs (the Python binding's functions), and the one instance per
//! configuration of every expert and extractor built in a [`crate::Shared`].

use crate::error::{Result, bail};
use crate::{BuildContext, Built, Entry, Origin, Registry};
use loci_config::ComponentConfig;
use loci_core::Expert;
use loci_plugin::abi::Kind;
use serde_json::{Map, Value};
use std::sync::Arc;

/// The experts and extractors built in one [`crate::Shared`], by kind, resolved configuration and
/// grids ([`Registry::build_expert`]).
#[derive(Default)]
struct Instances(std::sync::Mutex<std::collections::HashMap<String, Built>>);

impl Instances {
    fn get(&self, key: &str) -> Option<Built> {
        // A poisoned lock means a constructor panicked elsewhere: build afresh.
        self.0.lock().ok().and_then(|m| m.get(key).cloned())
    }

    fn put(&self, key: String, built: Built) {
        if let Ok(mut m) = self.0.lock() {
            m.insert(key, built);
        }
    }
}

impl Registry {
    /// Registers an expert that the hosting program makes while it runs (the Python
    /// binding's `experts={name: fn}`), chosen by `name` like any expert. It takes no options
    /// (an option given to it is refused, naming it); `origin` says where it comes from (e.g.
    /// `python function scorer`). A name already registered, or one that is not a component
    /// name (1 to 64 of `a-z 0-9 - _`, starting with a letter), is refused.
    pub fn register_host_expert<B>(
        &mut self,
        name: &str,
        origin: &str,
        needs_annotations: bool,
        build: B,
    ) -> Result<()>
    where
        B: Fn(&BuildContext<'_>) -> Result<Arc<dyn Expert>> + Send + Sync + 'static,
    {
        let valid = (1..=64).contains(&name.len())
            && name.starts_with(|c: char| c.is_ascii_lowercase())
            && name
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_');
        if !valid {
            bail!(
                "expert name `{name}`: give 1 to 64 characters of a-z, 0-9, `-` and `_`, starting with a letter"
            );
        }
        if let Some(i) = self.position(Kind::Expert, name) {
            bail!(
                "an expert named `{name}` is already registered ({}); choose another name",
                self.entries[i].origin()
            );
        }
        let owned = name.to_owned();
        let refuse_options = move |options: Map<String, Value>, _: &Registry, at: &str| {
            match options.keys().next() {
                Some(k) => bail!(
                    "{at}: expert `{owned}` (registered by the host program) takes no options, got `{k}`"
                ),
                None => Ok(options),
            }
        };
        self.entries.push(Entry {
            kind: Kind::Expert,
            name: name.to_owned(),
            summary: format!("{origin} (registered by the host program)"),
            origin: Origin::Host(origin.to_owned()),
            needs_annotations,
            simulator: false,
            defaults: Some(Map::new()),
            docs: Vec::new(),
            resolve: Box::new(refuse_options),
            build: Box::new(move |_, ctx| Ok(Built::Expert(build(ctx)?))),
        });
        Ok(())
    }

    /// Builds component `c`, or hands out the instance already built for the same kind,
    /// resolved configuration and grids in `ctx.shared` (experts and extractors: runs that
    /// hold one instance share its per-pose results, `loci_eval::share`). Components are
    /// deterministic functions of what they are given, so an instance serves any number of
    /// runs as a fresh one would.
    pub(crate) fn build_shared(
        &self,
        kind: Kind,
        c: &ComponentConfig,
        ctx: &BuildContext<'_>,
    ) -> Result<Built> {
        let Ok(config) = serde_json::to_string(c) else {
            return self.build(kind, c, ctx);
        };
        let key = format!(
            "{}:{config}:{}:{}x{}:{:?}:{}",
            kind.name(),
            ctx.grid.cell_size_m,
            ctx.grid.cols,
            ctx.grid.rows,
            (ctx.grid.origin_m.x, ctx.grid.origin_m.y),
            ctx.patches.len()
        );
        let instances = ctx.shared.get_or_insert(Instances::default);
        if let Some(b) = instances.get(&key) {
            return Ok(b);
        }
        let b = self.build(kind, c, ctx)?;
        instances.put(key, b.clone());
        Ok(b)
    }
}
