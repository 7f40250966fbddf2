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
use loci_filter_histogram::HistogramConfig;
use loci_filter_particle::ParticleConfig;
use loci_plugin::abi::Kind;
use loci_registry::builtins::{
    BearingExpertOptions, LearnedOptions, MsmExpertOptions, OracleOptions, ReplayOptions,
    SimImageOptions, SimulatedOptions, VlmOptions, WagOptions, names,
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
    match kind {
        Kind::Expert => expert_flags(name),
        Kind::Extractor => extractor_flags(name),
        Kind::Matcher => matcher_flags(name),
        Kind::Filter => filter_flags(name),
    }
}

/// [`builtin_flags`] for the built-in experts.
fn expert_flags(name: &str) -> Option<FlagsFn> {
    Some(match name {
        names::MSM => flags(
            |f: &ComponentFlags, r: &Registry| -> Result<MsmExpertOptions> {
                Ok(MsmExpertOptions {
                    matcher: f.msm.matcher_component(r)?,
                    threshold: f.msm.threshold,
                    sigma_l: f.msm.sigma_l,
                    aggregation: parse_choice(&f.msm.aggregation, "--aggregation")?,
                    vetting: loci_expert_msm::Vetting {
                        window_m: f.msm.vetting_window_m,
                        unseen_weight: f.msm.vetting_unseen_weight,
                    },
                })
            },
        ),
        names::BEARING => flags(
            |f: &ComponentFlags, r: &Registry| -> Result<BearingExpertOptions> {
                Ok(BearingExpertOptions {
                    matcher: f.msm.matcher_component(r)?,
                    kappa: f.msm.bearing_kappa,
                    floor: f.msm.bearing_floor,
                    ..BearingExpertOptions::default()
                })
            },
        ),
        names::ORACLE => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<OracleOptions> {
                Ok(OracleOptions {
                    sigma_m: f.oracle_sigma_m,
                })
            },
        ),
        names::WAG_SIM => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<SimImageOptions> {
                Ok(SimImageOptions {
                    sigma: f.wag.sigma_wag.unwrap_or(SimImageOptions::default().sigma),
                    seed: f.extractor.sim_seed,
                    ..SimImageOptions::default()
                })
            },
        ),
        names::WAG => flags(|f: &ComponentFlags, _: &Registry| -> Result<WagOptions> {
            Ok(wag_options(&f.wag))
        }),
        _ => return None,
    })
}

/// [`builtin_flags`] for the built-in extractors.
fn extractor_flags(name: &str) -> Option<FlagsFn> {
    Some(match name {
        loci_config::DEFAULT_EXTRACTOR => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<SimulatedOptions> {
                Ok(simulated_options(&f.extractor))
            },
        ),
        names::REPLAY => flags(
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
        names::VLM => {
            flags(|f: &ComponentFlags, _: &Registry| -> Result<VlmOptions> {
                Ok(VlmOptions {
                    config: f.extractor.vlm_config.clone(),
                    // `--panorama-dir` is the run's `panoramas`, handed to every component.
                    panoramas: None,
                    view_px: f.extractor.vlm_view_px,
                    distant: f.extractor.vlm_distant,
                })
            })
        }
        names::OCR => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<loci_extractor_ocr::OcrOptions> {
                // `--panorama-dir` is the run's `panoramas`, handed to every component.
                Ok(f.extractor.ocr.options(None, f.extractor.vlm_view_px))
            },
        ),
        _ => return None,
    })
}

/// [`builtin_flags`] for the built-in matchers.
fn matcher_flags(name: &str) -> Option<FlagsFn> {
    Some(match name {
        loci_config::DEFAULT_MATCHER => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<LearnedOptions> {
                Ok(LearnedOptions {
                    model: f.msm.model.clone(),
                    embeddings: f.msm.embeddings.clone(),
                })
            },
        ),
        _ => return None,
    })
}

/// [`builtin_flags`] for the built-in filters.
fn filter_flags(name: &str) -> Option<FlagsFn> {
    Some(match name {
        loci_config::DEFAULT_FILTER => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<HistogramConfig> {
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
                Ok(HistogramConfig {
                    sigma_n_m_per_sqrt_m: f.filter.sigma_n_m_per_sqrt_m,
                    prior: parse_choice(&f.filter.prior, "--prior")?,
                    prior_sigma_m: f.filter.prior_sigma_m,
                    ..HistogramConfig::default()
                })
            },
        ),
        names::PARTICLE => flags(
            |f: &ComponentFlags, _: &Registry| -> Result<ParticleConfig> {
                let a = &f.filter;
                let d = ParticleConfig::default();
                Ok(ParticleConfig {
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
                })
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
        far: x.sim_far,
        ..SimulatedOptions::default()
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
        Origin::Plugin(_) | Origin::Host(_) => None,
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

/// A flag that sets one option of one built-in: its help text is that option's
/// documentation line (the doc comment of the option's field in the component's crate), so
/// the text is written once. Such flags carry no doc comment in `flags`.
struct OptionFlag {
    /// The flag's clap id (the field name).
    id: &'static str,
    /// The component's kind.
    kind: Kind,
    /// The component's registered name.
    component: &'static str,
    /// The option's key.
    key: &'static str,
}

const fn option_flag(
    id: &'static str,
    kind: Kind,
    component: &'static str,
    key: &'static str,
) -> OptionFlag {
    OptionFlag {
        id,
        kind,
        component,
        key,
    }
}

/// Every flag that fills exactly one built-in option (flags that fill several, such as
/// `--sim-seed` or `--sigma-wag`, keep their own help).
const OPTION_FLAGS: &[OptionFlag] = &[
    option_flag("threshold", Kind::Expert, names::MSM, "threshold"),
    option_flag("sigma_l", Kind::Expert, names::MSM, "sigma_l"),
    option_flag("bearing_kappa", Kind::Expert, names::BEARING, "kappa"),
    option_flag("bearing_floor", Kind::Expert, names::BEARING, "floor"),
    option_flag("aggregation", Kind::Expert, names::MSM, "aggregation"),
    option_flag("oracle_sigma_m", Kind::Expert, names::ORACLE, "sigma_m"),
    option_flag(
        "wag_patch_embeddings",
        Kind::Expert,
        names::WAG,
        "patch_embeddings",
    ),
    option_flag(
        "wag_panorama_embeddings",
        Kind::Expert,
        names::WAG,
        "panorama_embeddings",
    ),
    option_flag(
        "wag_panorama_model",
        Kind::Expert,
        names::WAG,
        "panorama_model",
    ),
    option_flag("wag_storage", Kind::Expert, names::WAG, "storage"),
    option_flag("model", Kind::Matcher, names::LEARNED, "model"),
    option_flag("embeddings", Kind::Matcher, names::LEARNED, "embeddings"),
    option_flag("annotations", Kind::Extractor, names::REPLAY, "annotations"),
    option_flag(
        "missing_annotations",
        Kind::Extractor,
        names::REPLAY,
        "missing",
    ),
    option_flag(
        "sim_mean_annotations",
        Kind::Extractor,
        names::SIMULATED,
        "mean_annotations",
    ),
    option_flag("sim_p_valid", Kind::Extractor, names::SIMULATED, "p_valid"),
    option_flag("sim_p_minor", Kind::Extractor, names::SIMULATED, "p_minor"),
    option_flag(
        "sim_p_invalid",
        Kind::Extractor,
        names::SIMULATED,
        "p_invalid",
    ),
    option_flag("sim_style", Kind::Extractor, names::SIMULATED, "style"),
    option_flag("sim_far", Kind::Extractor, names::SIMULATED, "far"),
    option_flag("vlm_config", Kind::Extractor, names::VLM, "config"),
    option_flag("vlm_distant", Kind::Extractor, names::VLM, "distant"),
    option_flag("ocr_models_dir", Kind::Extractor, names::OCR, "models_dir"),
    option_flag(
        "ocr_min_text_score",
        Kind::Extractor,
        names::OCR,
        "min_text_score",
    ),
    option_flag(
        "ocr_det_side_px",
        Kind::Extractor,
        names::OCR,
        "det_side_px",
    ),
    option_flag("ocr_lexicon", Kind::Extractor, names::OCR, "lexicon"),
    option_flag("ocr_threads", Kind::Extractor, names::OCR, "threads"),
    option_flag("prior", Kind::Filter, names::HISTOGRAM, "prior"),
    option_flag(
        "prior_sigma_m",
        Kind::Filter,
        names::HISTOGRAM,
        "prior_sigma_m",
    ),
    option_flag(
        "sigma_n_m_per_sqrt_m",
        Kind::Filter,
        names::HISTOGRAM,
        "sigma_n_m_per_sqrt_m",
    ),
    option_flag("particles", Kind::Filter, names::PARTICLE, "particles"),
    option_flag("filter_seed", Kind::Filter, names::PARTICLE, "seed"),
    option_flag(
        "roughening_k",
        Kind::Filter,
        names::PARTICLE,
        "roughening_k",
    ),
    option_flag(
        "uniform_fraction",
        Kind::Filter,
        names::PARTICLE,
        "uniform_fraction",
    ),
    option_flag(
        "resample_ess_fraction",
        Kind::Filter,
        names::PARTICLE,
        "resample_ess_fraction",
    ),
];

/// The help text of one option flag: `<component> option <key>: <doc>`, with the option's
/// default when clap shows none (flags whose absence means "the component's default").
fn option_help(f: &OptionFlag, registry: &Registry, clap_default: bool) -> Option<String> {
    let entry = registry.get(f.kind, f.component).ok()?;
    let doc = entry.docs.iter().find(|(k, _)| k == f.key)?.1.as_str();
    let default = entry
        .defaults
        .as_ref()
        .and_then(|d| d.get(f.key))
        .filter(|v| !clap_default && !v.is_null());
    Some(match default {
        Some(v) => format!("{} option `{}`: {doc} [default: {v}]", f.component, f.key),
        None => format!("{} option `{}`: {doc}", f.component, f.key),
    })
}

/// `cmd` and all its subcommands with the help of every [`OPTION_FLAGS`] flag that has none
/// taken from its option's documentation in `registry` (flags of the same id that carry
/// their own doc comment, in other commands, are left alone).
pub fn with_option_help(cmd: clap::Command, registry: &Registry) -> clap::Command {
    cmd.mut_args(|a| {
        let Some(f) = OPTION_FLAGS.iter().find(|f| a.get_id() == f.id) else {
            return a;
        };
        if a.get_help().is_some() {
            return a;
        }
        let clap_default = !a.get_default_values().is_empty();
        match option_help(f, registry, clap_default) {
            Some(h) => a.help(h),
            None => a,
        }
    })
    .mut_subcommands(|c| with_option_help(c, registry))
}

/// The options reference (docs/options.md): for every entry of `registry`, its options with
/// their defaults, the flag that sets each (when one does) and its documentation line — all
/// derived from the components' options types.
pub fn options_markdown(registry: &Registry) -> String {
    let cell = |t: &str| t.replace('|', "\\|");
    let mut out = String::from(
        "# Component options\n\nGenerated by `loci plugin list --markdown` from each component's options type (the doc\ncomments of its fields, the values of its `Default`); a test keeps this file equal to that\noutput. In Lua write an option as a key of the component's table (`{ type = \"msm\", threshold\n= 0.5 }`); in JSON under `options`. A `null` default means none: the option is optional, or\nrequired where its meaning says so.\n",
    );
    for e in registry.entries() {
        out.push_str(&format!(
            "\n## {} `{}`\n\n{}\n",
            e.kind.name(),
            e.name,
            cell(&e.summary)
        ));
        if e.docs.is_empty() {
            out.push_str("\nNo options.\n");
            continue;
        }
        out.push_str("\n| option | default | flag | meaning |\n|---|---|---|---|\n");
        for (key, doc) in &e.docs {
            let default = e
                .defaults
                .as_ref()
                .and_then(|d| d.get(key))
                .map_or("null".to_owned(), ToString::to_string);
            let flag = OPTION_FLAGS
                .iter()
                .find(|f| f.kind == e.kind && f.component == e.name && f.key == key)
                .map_or(String::new(), |f| format!("`--{}`", f.id.replace('_', "-")));
            out.push_str(&format!(
                "| `{key}` | `{}` | {flag} | {} |\n",
                cell(&default),
                cell(doc)
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn every_option_flag_takes_its_help_from_its_option() {
        let r = Registry::built_in();
        let cmd = with_option_help(crate::Cli::command(), &r);
        cmd.clone().debug_assert();
        let run = cmd.find_subcommand("run").unwrap();
        for f in OPTION_FLAGS {
            let a = run
                .get_arguments()
                .find(|a| a.get_id() == f.id)
                .unwrap_or_else(|| panic!("`loci run` has no flag `{}`", f.id));
            let help = a.get_help().map(ToString::to_string).unwrap_or_default();
            let entry = r.get(f.kind, f.component).unwrap();
            let doc = &entry.docs.iter().find(|(k, _)| k == f.key).unwrap().1;
            assert!(help.contains(doc.as_str()), "{}: {help}", f.id);
        }
        let particles = run
            .get_arguments()
            .find(|a| a.get_id() == "particles")
            .unwrap();
        let help = particles.get_help().unwrap().to_string();
        assert!(help.ends_with("[default: 100000]"), "{help}");
        // No flag of `run` is left without help.
        for a in run.get_arguments() {
            assert!(
                a.get_help().is_some() || a.is_positional(),
                "--{} has no help",
                a.get_id()
            );
        }
    }

    #[test]
    fn docs_options_md_is_the_generated_reference() {
        let want = options_markdown(&Registry::built_in());
        let have = include_str!("../docs/options.md");
        assert!(
            have == want,
            "docs/options.md is stale: regenerate it with `env -u LOCI_PLUGIN_PATH loci plugin list --markdown > docs/options.md`"
        );
        assert!(
            want.contains("| `threshold` | `0.8` | `--threshold` | Hungarian matching threshold")
        );
    }
}
