//! Choosing and building observation components from command-line options.

use crate::registry::Registry;
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use loci_core::{CellGrid, CellPatchMap, Expert, Extractor, LandmarkMap, Matcher, PatchGrid};
use loci_eval::Observers;
use loci_expert_msm::{
    Aggregation, DEFAULT_SIGMA_L, DEFAULT_THRESHOLD, MsmExpert, MsmIndex, MsmOptions,
};
use loci_expert_oracle::OracleExpert;
use loci_extractor_replay::{Missing, ReplayExtractor};
use loci_extractor_sim::{SimOptions, SimulatedExtractor};
use loci_matcher_baseline::{CoarseClassMatcher, TagSimilarityMatcher};
use loci_matcher_learned::saved::{LearnedMatcher, MapCacheStatus};
use loci_plugin::abi::Kind;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;

/// Where the observation likelihood comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObservationSource {
    /// No observations: odometry only.
    None,
    /// The MSM expert: extractor → matcher → Hungarian patch scores → eq. 5.
    Msm,
    /// Simulated position fix around the truth (a bound, not a method).
    Oracle,
    /// Only the experts given with `--expert-plugin` (annotations from `--extractor`).
    Plugins,
}

/// Which matcher scores annotations against map bundles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum MatcherKind {
    /// Names, categories and house numbers (instance-level semantics).
    TagSimilarity,
    /// Category keys only (what a rasterized OSM map keeps).
    Coarse,
    /// The learned correspondence classifier (`--model FILE.safetensors`).
    Learned,
    /// A matcher plugin (`--matcher-plugin NAME|LIB`, options `--matcher-plugin-options`).
    Plugin,
}

/// Where annotations come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExtractorKind {
    /// The VLM simulator (needs simulated paths with true positions).
    Simulated,
    /// Stored annotations from `--annotations FILE` (JSONL), by panorama id.
    Replay,
    /// An extractor plugin (`--extractor-plugin LIB`, options `--extractor-plugin-options`).
    Plugin,
    /// A VLM asked live (`--vlm-config FILE.json`, images from `--panorama-dir`); for
    /// evaluations prefer `loci extract` once, then `replay`.
    Vlm,
}

/// What to do with panoramas missing from the annotation file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum MissingKind {
    /// Stop with an error naming the panorama.
    Error,
    /// Treat the panorama as having no annotations.
    Empty,
}

/// Patch-score aggregation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum AggregationKind {
    /// Σ w_i · C_ij (paper).
    Sum,
    /// max w_i · C_ij.
    Max,
    /// Σ w_i · logit C_ij.
    LogOdds,
}

/// MSM expert options.
#[derive(Args, Clone, Debug, Serialize)]
pub struct MsmArgs {
    /// Matcher.
    #[arg(long, value_enum, default_value_t = MatcherKind::Learned)]
    pub matcher: MatcherKind,
    /// Hungarian matching threshold (paper §Approach Details: 0.8).
    #[arg(long, default_value_t = DEFAULT_THRESHOLD)]
    pub threshold: f32,
    /// σ_l of the landmark likelihood, eq. 5 (paper: 0.4673, fit on Seattle).
    #[arg(long, default_value_t = DEFAULT_SIGMA_L)]
    pub sigma_l: f64,
    /// How kept matches are combined into a patch score.
    #[arg(long, value_enum, default_value_t = AggregationKind::Sum)]
    pub aggregation: AggregationKind,
    /// Trained model for `--matcher learned` (its `.json` header beside it; default: the
    /// shipped Helsinki model, models/loci-matcher-helsinki.safetensors).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Value embeddings for a model trained with a file encoder.
    #[arg(long)]
    pub embeddings: Option<PathBuf>,
    /// Matcher plugin for `--matcher plugin`: a registered name or a library path.
    #[arg(long)]
    pub matcher_plugin: Option<PathBuf>,
    /// Its options, a JSON object.
    #[arg(long, default_value = "{}")]
    pub matcher_plugin_options: String,
}

impl MsmArgs {
    /// The expert's options.
    pub fn options(&self) -> MsmOptions {
        MsmOptions {
            threshold: self.threshold,
            sigma_l: self.sigma_l,
            aggregation: match self.aggregation {
                AggregationKind::Sum => Aggregation::Sum,
                AggregationKind::Max => Aggregation::Max,
                AggregationKind::LogOdds => Aggregation::WeightedLogOdds,
            },
        }
    }

    /// The matcher. A learned matcher caches its map side next to `map_file` when given
    /// (`<map>.matcher-cache`, rebuilt when the model or the map change) and, given the
    /// bundles it will score against, prepares that map side now and says where it came from.
    pub fn matcher(
        &self,
        registry: &Registry,
        context: &loci_plugin::PluginContext,
        map_file: Option<&std::path::Path>,
        bundles: Option<&[loci_core::TagBundle]>,
    ) -> Result<Arc<dyn Matcher>> {
        Ok(match self.matcher {
            MatcherKind::Plugin => {
                let Some(spec) = &self.matcher_plugin else {
                    bail!("--matcher plugin needs --matcher-plugin NAME|LIB");
                };
                let lib = registry.plugin(Kind::Matcher, spec)?;
                let m = lib.matcher(&loci_plugin::PluginConfig {
                    context: context.clone(),
                    options: plugin_options(
                        &self.matcher_plugin_options,
                        "--matcher-plugin-options",
                    )?,
                })?;
                eprintln!(
                    "matcher plugin: {} {} from {}",
                    lib.meta().name,
                    lib.meta().version,
                    lib.path().display()
                );
                Arc::new(m)
            }
            MatcherKind::TagSimilarity => Arc::new(TagSimilarityMatcher::new()),
            MatcherKind::Coarse => Arc::new(CoarseClassMatcher),
            MatcherKind::Learned => {
                let model = match &self.model {
                    Some(m) => m.clone(),
                    None => crate::encoders::default_model().ok_or_else(|| {
                        anyhow::anyhow!(
                            "--matcher learned: no --model given and the shipped model {} is missing (train one with `loci matcher train`)",
                            crate::encoders::DEFAULT_MODEL
                        )
                    })?,
                };
                let mut m = crate::encoders::load_matcher(&model, self.embeddings.as_deref())?;
                if let Some(f) = map_file {
                    m = m.with_map_cache(LearnedMatcher::cache_file_for(f));
                }
                eprintln!(
                    "matcher: learned model {} (value encoder {}, kept epoch {})",
                    model.display(),
                    m.header().encoder.id,
                    m.header().best_epoch
                );
                if let Some(b) = bundles {
                    let t = std::time::Instant::now();
                    m.prepare(b)?;
                    let how = match m.cache_status() {
                        MapCacheStatus::Loaded(f) => format!("read from {}", f.display()),
                        MapCacheStatus::Written(f) => {
                            format!("computed, cached in {}", f.display())
                        }
                        MapCacheStatus::WriteFailed(f, e) => {
                            format!("computed; could not cache it in {}: {e}", f.display())
                        }
                        MapCacheStatus::Computed | MapCacheStatus::None => "computed".into(),
                    };
                    eprintln!(
                        "matcher: map side of {} bundles {how} ({:.1} s)",
                        b.len(),
                        t.elapsed().as_secs_f64()
                    );
                }
                Arc::new(m)
            }
        })
    }
}

/// Extractor options (the simulator's rates default to the paper's human evaluation).
#[derive(Args, Clone, Debug, Serialize)]
pub struct ExtractorArgs {
    /// Extractor.
    #[arg(long, value_enum, default_value_t = ExtractorKind::Simulated)]
    pub extractor: ExtractorKind,
    /// Annotation file (JSONL) for `--extractor replay`.
    #[arg(long)]
    pub annotations: Option<PathBuf>,
    /// Panoramas missing from the annotation file.
    #[arg(long, value_enum, default_value_t = MissingKind::Error)]
    pub missing_annotations: MissingKind,
    /// Simulator: mean annotations per panorama (paper dataset table, Chicago: 2.5).
    #[arg(long, default_value_t = SimOptions::default().mean_annotations_per_panorama)]
    pub sim_mean_annotations: f64,
    /// Simulator: share of valid annotations (paper human evaluation: 0.809).
    #[arg(long, default_value_t = SimOptions::default().p_valid)]
    pub sim_p_valid: f64,
    /// Simulator: share valid with a minor tag mistake (0.046).
    #[arg(long, default_value_t = SimOptions::default().p_minor)]
    pub sim_p_minor: f64,
    /// Simulator: share invalid, hallucinated or not present (0.145).
    #[arg(long, default_value_t = SimOptions::default().p_invalid)]
    pub sim_p_invalid: f64,
    /// Simulator: probability of noise in a read name.
    #[arg(long, default_value_t = SimOptions::default().p_name_noise)]
    pub sim_p_name_noise: f64,
    /// Simulator: probability that a mapped house number is reported.
    #[arg(long, default_value_t = SimOptions::default().p_keep_housenumber)]
    pub sim_p_keep_housenumber: f64,
    /// Simulator: probability that each other non-category, non-name tag is reported.
    #[arg(long, default_value_t = SimOptions::default().p_keep_other_tag)]
    pub sim_p_keep_other_tag: f64,
    /// Simulator: seed.
    #[arg(long, default_value_t = 0)]
    pub sim_seed: u64,
    /// Extractor plugin for `--extractor plugin`: a registered name or a library path.
    #[arg(long)]
    pub extractor_plugin: Option<PathBuf>,
    /// Its options, a JSON object.
    #[arg(long, default_value = "{}")]
    pub extractor_plugin_options: String,
    /// Backend config (JSON, the keys of `loci extract --config`) for `--extractor vlm`.
    #[arg(long)]
    pub vlm_config: Option<PathBuf>,
    /// Panorama images for `--extractor vlm`: a directory in the VIGOR naming or a CSV.
    #[arg(long)]
    pub panorama_dir: Option<PathBuf>,
    /// Side of the pinhole views for `--extractor vlm`, px (default: 1024, 2048 for
    /// panoramas wider than 4096).
    #[arg(long)]
    pub vlm_view_px: Option<u32>,
}

impl ExtractorArgs {
    /// The simulated extractor with `sim`'s rates (the demo's configuration).
    pub fn simulated(sim: &SimOptions) -> ExtractorArgs {
        ExtractorArgs {
            extractor: ExtractorKind::Simulated,
            annotations: None,
            missing_annotations: MissingKind::Error,
            sim_mean_annotations: sim.mean_annotations_per_panorama,
            sim_p_valid: sim.p_valid,
            sim_p_minor: sim.p_minor,
            sim_p_invalid: sim.p_invalid,
            sim_p_name_noise: sim.p_name_noise,
            sim_p_keep_housenumber: sim.p_keep_housenumber,
            sim_p_keep_other_tag: sim.p_keep_other_tag,
            sim_seed: sim.seed,
            extractor_plugin: None,
            extractor_plugin_options: "{}".into(),
            vlm_config: None,
            panorama_dir: None,
            vlm_view_px: None,
        }
    }

    /// The simulator's options for patches of `patch_side_m`.
    pub fn sim_options(&self, patch_side_m: f64) -> SimOptions {
        SimOptions {
            mean_annotations_per_panorama: self.sim_mean_annotations,
            p_valid: self.sim_p_valid,
            p_minor: self.sim_p_minor,
            p_invalid: self.sim_p_invalid,
            p_name_noise: self.sim_p_name_noise,
            p_keep_housenumber: self.sim_p_keep_housenumber,
            p_keep_other_tag: self.sim_p_keep_other_tag,
            visibility_side_m: patch_side_m,
            seed: self.sim_seed,
        }
    }

    /// The extractor.
    pub fn build(
        &self,
        registry: &Registry,
        map: &Arc<LandmarkMap>,
        patch_side_m: f64,
        context: &loci_plugin::PluginContext,
    ) -> Result<Arc<dyn Extractor>> {
        Ok(match self.extractor {
            ExtractorKind::Plugin => {
                let Some(spec) = &self.extractor_plugin else {
                    bail!("--extractor plugin needs --extractor-plugin NAME|LIB");
                };
                let lib = registry.plugin(Kind::Extractor, spec)?;
                let e = lib.extractor(&loci_plugin::PluginConfig {
                    context: context.clone(),
                    options: plugin_options(
                        &self.extractor_plugin_options,
                        "--extractor-plugin-options",
                    )?,
                })?;
                eprintln!(
                    "extractor plugin: {} {} from {}",
                    lib.meta().name,
                    lib.meta().version,
                    lib.path().display()
                );
                Arc::new(e)
            }
            ExtractorKind::Vlm => {
                let Some(file) = &self.vlm_config else {
                    bail!("--extractor vlm needs --vlm-config FILE.json");
                };
                let text = std::fs::read_to_string(file)
                    .with_context(|| format!("cannot read {}", file.display()))?;
                let cfg: loci_extractor_vlm::client::BackendConfig = serde_json::from_str(&text)
                    .with_context(|| format!("{}: bad backend config", file.display()))?;
                eprintln!(
                    "extractor: VLM {} over {} (asked live at every step)",
                    cfg.model,
                    cfg.backend.name()
                );
                Arc::new(loci_extractor_vlm::VlmExtractor::new(
                    cfg,
                    loci_extractor_vlm::prompt::Prompt::extraction(),
                    self.panorama_dir.as_deref(),
                    loci_extractor_vlm::extract::ViewOptions {
                        side_px: self.vlm_view_px,
                        ..Default::default()
                    },
                )?)
            }
            ExtractorKind::Simulated => Arc::new(SimulatedExtractor::new(
                map.clone(),
                self.sim_options(patch_side_m),
            )?),
            ExtractorKind::Replay => {
                let Some(file) = &self.annotations else {
                    bail!("--extractor replay needs --annotations FILE");
                };
                let missing = match self.missing_annotations {
                    MissingKind::Error => Missing::Error,
                    MissingKind::Empty => Missing::Empty,
                };
                let r = ReplayExtractor::from_file(file, missing)?;
                eprintln!(
                    "{}: annotations for {} panoramas ({} annotations without vocabulary tags dropped)",
                    file.display(),
                    r.panoramas(),
                    r.dropped_empty()
                );
                Arc::new(r)
            }
        })
    }
}

/// All observation options of `run`.
#[derive(Args, Clone, Debug, Serialize)]
pub struct ObservationArgs {
    /// Observation source.
    #[arg(long, value_enum, default_value_t = ObservationSource::None)]
    pub observations: ObservationSource,
    /// σ of the oracle's simulated position fix, metres.
    #[arg(long, default_value_t = 50.0)]
    pub oracle_sigma_m: f64,
    #[command(flatten)]
    pub msm: MsmArgs,
    #[command(flatten)]
    pub extractor: ExtractorArgs,
    /// Plugin libraries to register by the name they report (repeatable; also every library
    /// in the directories of `LOCI_PLUGIN_PATH`).
    #[arg(long = "plugin")]
    pub plugins: Vec<PathBuf>,
    /// Expert plugins, each a registered name or a library path (repeatable); their experts
    /// are multiplied with the others.
    #[arg(long)]
    pub expert_plugin: Vec<PathBuf>,
    /// Options of each `--expert-plugin`, a JSON object, in the same order (default `{}`).
    #[arg(long)]
    pub expert_plugin_options: Vec<String>,
    /// Product-of-experts weights, in expert order (built-in first, then plugins); set by
    /// Lua experiments (`weight` of each expert).
    #[arg(skip)]
    pub weights: Vec<f32>,
    /// A per-step fusion rule (a Lua function in an experiment file).
    #[arg(skip)]
    #[serde(skip)]
    pub rule: Option<Arc<dyn loci_eval::runner::FusionRule>>,
}

/// The context every plugin receives: the map file, the patch grid and the cell grid.
pub fn plugin_context(
    map_file: Option<&std::path::Path>,
    patches: &PatchGrid,
    grid: &CellGrid,
) -> loci_plugin::PluginContext {
    loci_plugin::PluginContext {
        map_path: map_file.map(|p| p.to_owned()),
        patch_side_m: Some(patches.side_m()),
        patch_centres_m: patches.centres().iter().map(|c| [c.x, c.y]).collect(),
        cell_origin_m: Some([grid.origin_m.x, grid.origin_m.y]),
        cell_size_m: Some(grid.cell_size_m),
        cell_cols_rows: Some([grid.cols, grid.rows]),
    }
}

fn plugin_options(text: &str, flag: &str) -> Result<serde_json::Value> {
    let v: serde_json::Value =
        serde_json::from_str(text).with_context(|| format!("{flag}: not JSON: {text}"))?;
    if !v.is_object() {
        bail!("{flag}: expected a JSON object, got {text}");
    }
    Ok(v)
}

/// The experts of `--expert-plugin`, configured with the context.
pub fn plugin_experts(
    obs: &ObservationArgs,
    registry: &Registry,
    context: &loci_plugin::PluginContext,
) -> Result<Vec<Arc<dyn Expert>>> {
    if obs.expert_plugin_options.len() > obs.expert_plugin.len() {
        bail!(
            "{} --expert-plugin-options for {} --expert-plugin",
            obs.expert_plugin_options.len(),
            obs.expert_plugin.len()
        );
    }
    let mut out: Vec<Arc<dyn Expert>> = Vec::new();
    for (i, path) in obs.expert_plugin.iter().enumerate() {
        let options = plugin_options(
            obs.expert_plugin_options
                .get(i)
                .map_or("{}", String::as_str),
            "--expert-plugin-options",
        )?;
        let lib = registry.plugin(Kind::Expert, path)?;
        let e = lib.expert(&loci_plugin::PluginConfig {
            context: context.clone(),
            options,
        })?;
        eprintln!(
            "expert plugin: {} {} from {}",
            lib.meta().name,
            lib.meta().version,
            lib.path().display()
        );
        out.push(Arc::new(e));
    }
    Ok(out)
}

/// Builds the observers for a run; `index` is reused when given (it depends only on the map
/// and the patch grid).
pub fn build_observers(
    obs: &ObservationArgs,
    map_file: Option<&std::path::Path>,
    map: &Arc<LandmarkMap>,
    patches: &PatchGrid,
    grid: &CellGrid,
    index: Option<Arc<MsmIndex>>,
) -> Result<Option<Observers>> {
    let cells = || Arc::new(CellPatchMap::build(grid, patches));
    let context = plugin_context(map_file, patches, grid);
    // Every component is configured before the experiment starts; the first that fails
    // stops it with its name.
    let registry = Registry::new(&obs.plugins)?;
    let plugin_experts = plugin_experts(obs, &registry, &context)?;
    let mut experts: Vec<Arc<dyn Expert>> = Vec::new();
    let mut extractor = None;
    match obs.observations {
        ObservationSource::None => {}
        ObservationSource::Oracle => {
            experts.push(Arc::new(OracleExpert::new(patches, obs.oracle_sigma_m)?));
        }
        ObservationSource::Msm => {
            let index = index.unwrap_or_else(|| Arc::new(MsmIndex::from_map(map, patches)));
            let bundles = Arc::new(map.bundles().to_vec());
            let matcher = obs
                .msm
                .matcher(&registry, &context, map_file, Some(&bundles))?;
            let expert = MsmExpert::with_index(index, bundles, matcher, obs.msm.options())
                .context("configuring the MSM expert")?;
            experts.push(Arc::new(expert));
            extractor = Some(
                obs.extractor
                    .build(&registry, map, patches.side_m(), &context)?,
            );
        }
        ObservationSource::Plugins => {
            if plugin_experts.is_empty() {
                bail!("--observations plugins needs at least one --expert-plugin LIB");
            }
            extractor = Some(
                obs.extractor
                    .build(&registry, map, patches.side_m(), &context)?,
            );
        }
    }
    experts.extend(plugin_experts);
    if experts.is_empty() {
        return Ok(None);
    }
    for e in &experts {
        if e.patches() != patches.len() {
            bail!(
                "expert `{}` scores {} patches but the experiment has {}",
                e.describe(),
                e.patches(),
                patches.len()
            );
        }
    }
    Ok(Some(Observers {
        extractor,
        experts,
        cells: cells(),
        patches: patches.len(),
        weights: obs.weights.clone(),
        rule: obs.rule.clone(),
    }))
}
