//! The composition of `loci run`'s flags into a configuration (ripgrep's low-level flags →
//! high-level arguments): the parsed flags of `flags` are turned, against the registry,
//! into the same [`ExperimentConfig`] a Lua script or the demo produces. Arrows run one way:
//! `flags` knows neither the registry nor the built-ins; this module knows both.

use crate::flags::{
    ComponentFlags, ExtractorArgs, MsmArgs, OBSERVATIONS_NONE, OBSERVATIONS_PLUGINS,
    ObservationArgs, PLUGIN, RunFlags, WagArgs, defaults, json_object,
};
use anyhow::{Context, Result, bail};
use loci_config::{ComponentConfig, ExperimentConfig, ExpertConfig};
use loci_filter_particle::ParticleConfig;
use loci_plugin::abi::Kind;
use loci_registry::builtins::{
    HistogramFilterOptions, LearnedOptions, MsmExpertOptions, OracleOptions, ParticleFilterOptions,
    ReplayOptions, SimImageOptions, SimulatedOptions, VlmOptions, WagOptions, names,
};
use loci_registry::{Origin, Registry, is_path};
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
        options_from_flags(registry, Kind::Extractor, &x.extractor, flags, &options)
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
                let c = options_from_flags(registry, Kind::Expert, name, flags, &Map::new())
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
        options_from_flags(registry, Kind::Matcher, &self.matcher, &flags, &options)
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
        c.filter = options_from_flags(
            registry,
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

/// How the command line's flags fill a built-in's options (`None`: the component has no
/// flags of its own and takes a JSON options object, as plugins do). Flags are this binary's
/// front end, so the table lives here, keyed by the registry's names.
fn builtin_flags(kind: Kind, name: &str) -> Option<FlagsFn> {
    Some(match (kind, name) {
        (Kind::Expert, names::MSM) => flags(
            |f: &ComponentFlags, r: &Registry| -> Result<MsmExpertOptions> {
                Ok(MsmExpertOptions {
                    matcher: f.msm.matcher_component(r)?,
                    threshold: f.msm.threshold,
                    sigma_l: f.msm.sigma_l,
                    aggregation: parse_choice(&f.msm.aggregation, "--aggregation")?,
                })
            },
        ),
        (Kind::Expert, names::ORACLE) => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<OracleOptions> {
                Ok(OracleOptions {
                    sigma_m: f.oracle_sigma_m,
                })
            },
        ),
        (Kind::Expert, names::WAG_SIM) => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<SimImageOptions> {
                Ok(SimImageOptions {
                    sigma: f.wag.sigma_wag.unwrap_or(SimImageOptions::default().sigma),
                    seed: f.extractor.sim_seed,
                    ..SimImageOptions::default()
                })
            },
        ),
        (Kind::Expert, names::WAG) => {
            flags(|f: &ComponentFlags, _: &Registry| -> Result<WagOptions> {
                Ok(wag_options(&f.wag))
            })
        }
        (Kind::Extractor, loci_config::DEFAULT_EXTRACTOR) => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<SimulatedOptions> {
                Ok(simulated_options(&f.extractor))
            },
        ),
        (Kind::Extractor, names::REPLAY) => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<ReplayOptions> {
                Ok(ReplayOptions {
                    annotations: f.extractor.annotations.clone(),
                    missing: parse_choice(
                        &f.extractor.missing_annotations,
                        "--missing-annotations",
                    )?,
                })
            },
        ),
        (Kind::Extractor, names::VLM) => {
            flags(|f: &ComponentFlags, _: &Registry| -> Result<VlmOptions> {
                Ok(VlmOptions {
                    config: f.extractor.vlm_config.clone(),
                    // `--panorama-dir` is the run's `panoramas`, handed to every component.
                    panoramas: None,
                    view_px: f.extractor.vlm_view_px,
                })
            })
        }
        (Kind::Extractor, names::OCR) => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<loci_extractor_ocr::OcrOptions> {
                // `--panorama-dir` is the run's `panoramas`, handed to every component.
                Ok(f.extractor.ocr.options(None, f.extractor.vlm_view_px))
            },
        ),
        (Kind::Matcher, loci_config::DEFAULT_MATCHER) => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<LearnedOptions> {
                Ok(LearnedOptions {
                    model: f.msm.model.clone(),
                    embeddings: f.msm.embeddings.clone(),
                })
            },
        ),
        (Kind::Filter, loci_config::DEFAULT_FILTER) => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<HistogramFilterOptions> {
                let a = &f.filter;
                if a.particles.is_some()
                    || a.filter_seed.is_some()
                    || a.roughening_k.is_some()
                    || a.uniform_fraction.is_some()
                    || a.resample_ess_fraction.is_some()
                {
                    bail!(
                        "--particles, --filter-seed, --roughening-k, --uniform-fraction and --resample-ess-fraction apply to --filter particle, not the histogram filter"
                    );
                }
                Ok(HistogramFilterOptions {
                    sigma_n_m_per_sqrt_m: f.filter.sigma_n_m_per_sqrt_m,
                    prior: parse_choice(&f.filter.prior, "--prior")?,
                    prior_sigma_m: f.filter.prior_sigma_m,
                    ..HistogramFilterOptions::default()
                })
            },
        ),
        (Kind::Filter, names::PARTICLE) => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<ParticleFilterOptions> {
                let a = &f.filter;
                let d = ParticleConfig::default();
                Ok(ParticleFilterOptions(ParticleConfig {
                    particles: a.particles.unwrap_or(d.particles),
                    sigma_n_m_per_sqrt_m: a.sigma_n_m_per_sqrt_m,
                    prior: parse_choice(&a.prior, "--prior")?,
                    prior_sigma_m: a.prior_sigma_m,
                    resample_ess_fraction: a
                        .resample_ess_fraction
                        .unwrap_or(d.resample_ess_fraction),
                    roughening_k: a.roughening_k.unwrap_or(d.roughening_k),
                    uniform_fraction: a.uniform_fraction.unwrap_or(d.uniform_fraction),
                    seed: a.filter_seed.unwrap_or(d.seed),
                }))
            },
        ),
        _ => return None,
    })
}

/// A component's options from the command line's flags.
type FlagsFn = Box<dyn Fn(&ComponentFlags, &Registry) -> Result<Map<String, Value>>>;

/// A [`FlagsFn`] that serialises typed options.
fn flags<O: serde::Serialize + 'static>(
    f: impl Fn(&ComponentFlags, &Registry) -> Result<O> + 'static,
) -> FlagsFn {
    Box::new(move |flags, r| {
        let o = f(flags, r)?;
        match serde_json::to_value(o)? {
            Value::Object(mut m) => {
                m.values_mut().for_each(loci_registry::shortest_f32);
                Ok(m)
            }
            other => bail!("options must be an object, got {other}"),
        }
    })
}

/// A flag value as one of a serde enum's names, with the known names in the error.
fn parse_choice<T: serde::de::DeserializeOwned>(value: &str, flag: &str) -> Result<T> {
    serde_json::from_value(Value::String(value.to_owned()))
        .map_err(|e| anyhow::anyhow!("{flag} {value}: {e}"))
}

/// The VLM simulator's options from the `--sim-*` flags.
pub fn simulated_options(x: &ExtractorArgs) -> SimulatedOptions {
    SimulatedOptions {
        seed: x.sim_seed,
        mean_annotations: x.sim_mean_annotations,
        p_valid: x.sim_p_valid,
        p_minor: x.sim_p_minor,
        p_invalid: x.sim_p_invalid,
        style: x.sim_style.clone(),
    }
}

/// The WAG expert's options the `--wag-*` flags give.
pub fn wag_options(a: &WagArgs) -> WagOptions {
    WagOptions {
        patch_embeddings: a.wag_patch_embeddings.clone(),
        panorama_embeddings: a.wag_panorama_embeddings.clone(),
        panorama_model: a.wag_panorama_model.clone(),
        storage: a.wag_storage.clone(),
        sigma: a.sigma_wag.unwrap_or(loci_expert_wag::DEFAULT_SIGMA_WAG),
    }
}

/// The options of component `name` of `kind` from the command line's flags: its own
/// flags for a built-in, `plugin_options` (a JSON object) for a plugin.
pub fn options_from_flags(
    registry: &Registry,
    kind: Kind,
    name: &str,
    flags: &ComponentFlags,
    plugin_options: &Map<String, Value>,
) -> Result<ComponentConfig> {
    let e = registry.get(kind, name)?;
    let from_flags = match e.origin {
        Origin::BuiltIn => builtin_flags(kind, name),
        Origin::Plugin(_) => None,
    };
    let options = match from_flags {
        Some(_) if !plugin_options.is_empty() => bail!(
            "{} `{name}` is built in and takes its options from flags (see `loci plugin list`); a JSON options object is for plugins (got {})",
            kind.name(),
            Value::Object(plugin_options.clone())
        ),
        Some(f) => f(flags, registry)?,
        None => plugin_options.clone(),
    };
    Ok(ComponentConfig {
        type_name: name.to_owned(),
        options,
    })
}
