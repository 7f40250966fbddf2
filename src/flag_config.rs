//! The composition of `loci run`'s flags into a configuration (ripgrep's low-level flags →
//! high-level arguments): the parsed flags of `flags` are turned, against the registry,
//! into the same [`ExperimentConfig`] a Lua script or the demo produces. Arrows run one way:
//! `flags` knows neither the registry nor the built-ins; this module knows both.

use crate::flags::{
    ComponentFlags, MsmArgs, OBSERVATIONS_NONE, OBSERVATIONS_PLUGINS, ObservationArgs, PLUGIN,
    RunFlags, defaults, json_object,
};
use crate::registry::{Registry, is_path};
use anyhow::{Context, Result, bail};
use loci_config::{ComponentConfig, ExperimentConfig, ExpertConfig};
use loci_plugin::abi::Kind;
use serde_json::{Map, Value};

/// A plugin chosen by `spec` (a registered name or a library path) as a component: the
/// plugin itself when registered by name, else the `plugin` component with `library`.
pub fn plugin_component(
    registry: &Registry,
    kind: Kind,
    spec: &std::path::Path,
    options: Map<String, Value>,
) -> Result<ComponentConfig> {
    if is_path(spec) {
        return Ok(ComponentConfig::new(PLUGIN)
            .with("library", spec.display().to_string())
            .with("options", Value::Object(options)));
    }
    let name = spec.to_string_lossy().into_owned();
    // A name must be a registered plugin (a built-in name is refused with a hint).
    registry.plugin(kind, spec)?;
    Ok(ComponentConfig {
        type_name: name,
        options,
    })
}

impl ObservationArgs {
    /// The extractor these flags choose, as a component.
    pub fn extractor_component(
        &self,
        registry: &Registry,
        flags: &ComponentFlags,
    ) -> Result<ComponentConfig> {
        let x = &self.extractor;
        let options = json_object(&x.extractor_plugin_options, "--extractor-plugin-options")?;
        if x.extractor == PLUGIN {
            let Some(spec) = &x.extractor_plugin else {
                bail!("--extractor plugin needs --extractor-plugin NAME|LIB");
            };
            return plugin_component(registry, Kind::Extractor, spec, options);
        }
        registry.options_from_flags(Kind::Extractor, &x.extractor, flags, &options)
    }

    /// The experts these flags choose: the `--observations` expert (unless none/plugins),
    /// then every `--expert-plugin`, in that order, each at weight 1.
    pub fn experts(
        &self,
        registry: &Registry,
        flags: &ComponentFlags,
    ) -> Result<Vec<ExpertConfig>> {
        if self.expert_plugin_options.len() > self.expert_plugin.len() {
            bail!(
                "{} --expert-plugin-options for {} --expert-plugin",
                self.expert_plugin_options.len(),
                self.expert_plugin.len()
            );
        }
        let mut experts = Vec::new();
        let source = self.observations.as_str();
        if source != OBSERVATIONS_NONE && source != OBSERVATIONS_PLUGINS {
            for name in source.split(',').map(str::trim) {
                let c = registry
                    .options_from_flags(Kind::Expert, name, flags, &Map::new())
                    .with_context(|| format!("--observations {source}"))?;
                experts.push(ExpertConfig::new(c));
            }
        }
        for (i, spec) in self.expert_plugin.iter().enumerate() {
            let options = json_object(
                self.expert_plugin_options
                    .get(i)
                    .map_or("{}", String::as_str),
                "--expert-plugin-options",
            )?;
            experts.push(ExpertConfig::new(plugin_component(
                registry,
                Kind::Expert,
                spec,
                options,
            )?));
        }
        if source == OBSERVATIONS_PLUGINS && self.expert_plugin.is_empty() {
            bail!("--observations plugins needs at least one --expert-plugin NAME|LIB");
        }
        Ok(experts)
    }
}

impl MsmArgs {
    /// The matcher these flags choose, as a component.
    pub fn matcher_component(&self, registry: &Registry) -> Result<ComponentConfig> {
        let options = json_object(&self.matcher_plugin_options, "--matcher-plugin-options")?;
        if self.matcher == PLUGIN {
            let Some(spec) = &self.matcher_plugin else {
                bail!("--matcher plugin needs --matcher-plugin NAME|LIB");
            };
            return plugin_component(registry, Kind::Matcher, spec, options);
        }
        let flags = ComponentFlags {
            msm: self.clone(),
            extractor: defaults()?,
            filter: defaults()?,
            oracle_sigma_m: loci_expert_oracle::DEFAULT_SIGMA_M,
            wag: defaults()?,
        };
        registry.options_from_flags(Kind::Matcher, &self.matcher, &flags, &options)
    }
}

impl RunFlags {
    /// The experiment these flags describe, resolved against `registry`.
    pub fn to_config(&self, registry: &Registry) -> Result<ExperimentConfig> {
        let flags = self.observations.component_flags(&self.filter);
        let mut c =
            ExperimentConfig::new(self.map.clone(), self.paths.clone(), self.output.clone());
        c.grid = self.grid.to_config();
        c.plugins = self.observations.plugins.clone();
        let filter_options = json_object(&self.filter.filter_options, "--filter-options")?;
        c.filter = registry.options_from_flags(
            Kind::Filter,
            &self.filter.filter,
            &flags,
            &filter_options,
        )?;
        c.experts = self.observations.experts(registry, &flags)?;
        if registry.needs_annotations(&c) {
            c.extractor = Some(self.observations.extractor_component(registry, &flags)?);
        }
        c.panoramas = self.observations.extractor.panorama_dir.clone();
        c.allow_simulated_on_recorded = self.allow_simulated_on_recorded;
        c.outputs.curve_step_m = self.curve_step_m;
        c.logging = self.rerun.to_config();
        registry.resolve_config(&mut c)?;
        Ok(c)
    }
}
