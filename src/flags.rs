//! Parsed command-line flags for components, kept apart from the validated configuration.
//!
//! Flags are one front end among several: `flag_config` turns them, against the registry,
//! into the same `ExperimentConfig` a Lua script or the demo produces; this module knows
//! neither the registry nor the built-ins. Component names are never spelled
//! here: `--observations`, `--matcher`, `--extractor` and `--filter` take any registered name,
//! and each registration says which flags fill its options (`Registry::options_from_flags`).
//! Flag defaults are the components' own default constants, so `--help` shows them.

use anyhow::{Context, Result, bail};
use clap::Args;
use loci_config::{GridConfig, LoggingConfig};
use loci_expert_msm::{DEFAULT_SIGMA_L, DEFAULT_THRESHOLD};
use loci_extractor_sim::SimOptions;
use loci_filter_histogram::DEFAULT_SIGMA_N_M_PER_SQRT_M;
use loci_registry::builtins::BearingExpertOptions;
use serde_json::{Map, Value};
use std::path::PathBuf;

/// The name `--observations` takes for "only the `--expert-plugin` experts".
pub const OBSERVATIONS_PLUGINS: &str = "plugins";
/// The name `--observations` takes for "odometry only".
pub const OBSERVATIONS_NONE: &str = "none";
/// What `--matcher`, `--extractor`, `--expert-plugin` … take for a plugin given by path or
/// name in their `…-plugin` flag.
pub const PLUGIN: &str = loci_registry::builtins::names::PLUGIN;

/// MSM expert flags.
#[derive(Args, Clone, Debug)]
pub struct MsmArgs {
    /// Matcher: a registered name (`loci plugin list`), e.g. learned, tag-similarity,
    /// coarse, or `plugin` with `--matcher-plugin`.
    #[arg(long, default_value = loci_config::DEFAULT_MATCHER)]
    pub matcher: String,
    #[arg(long, default_value_t = DEFAULT_THRESHOLD)]
    pub threshold: f32,
    #[arg(long, default_value_t = DEFAULT_SIGMA_L)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub sigma_l: f64,
    #[arg(long, default_value = "sum")]
    pub aggregation: String,
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[arg(long)]
    pub embeddings: Option<PathBuf>,
    /// Matcher plugin for `--matcher plugin`: a registered name or a library path.
    #[arg(long)]
    pub matcher_plugin: Option<PathBuf>,
    /// Its options, a JSON object.
    #[arg(long, default_value = "{}")]
    pub matcher_plugin_options: String,
    /// MSM vetting window, metres travelled (0: off, the default): an annotation whose
    /// landmark was not reported in the path's panoramas of the last M metres weighs
    /// `--vetting-unseen-weight` (docs/far-field.md "Vetting").
    #[arg(long, default_value_t = 0.0)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub vetting_window_m: f64,
    /// Weight factor of an annotation vetting did not confirm, in [0, 1].
    #[arg(long, default_value_t = loci_expert_msm::vetting::DEFAULT_UNSEEN_WEIGHT)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub vetting_unseen_weight: f64,
    #[arg(long, default_value_t = BearingExpertOptions::default().kappa)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub bearing_kappa: f64,
    #[arg(long, default_value_t = BearingExpertOptions::default().floor)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub bearing_floor: f64,
}

/// Extractor flags (the simulator's rates default to the paper's human evaluation).
#[derive(Args, Clone, Debug)]
pub struct ExtractorArgs {
    /// Extractor: a registered name, e.g. simulated, replay, vlm, or `plugin` with
    /// `--extractor-plugin`.
    #[arg(long, default_value = loci_config::DEFAULT_EXTRACTOR)]
    pub extractor: String,
    #[arg(long)]
    pub annotations: Option<PathBuf>,
    #[arg(long, default_value = "error")]
    pub missing_annotations: String,
    #[arg(long, default_value_t = SimOptions::default().mean_annotations_per_panorama)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub sim_mean_annotations: f64,
    #[arg(long, default_value_t = SimOptions::default().p_valid)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub sim_p_valid: f64,
    #[arg(long, default_value_t = SimOptions::default().p_minor)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub sim_p_minor: f64,
    #[arg(long, default_value_t = SimOptions::default().p_invalid)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub sim_p_invalid: f64,
    #[arg(long, default_value = SimOptions::default().style.name)]
    pub sim_style: String,
    #[arg(long)]
    pub sim_far: bool,
    /// Seed of the simulated observations: the VLM simulator and the simulated image expert
    /// (`wag-sim`).
    #[arg(long, default_value_t = SimOptions::default().seed)]
    pub sim_seed: u64,
    /// Extractor plugin for `--extractor plugin`: a registered name or a library path.
    #[arg(long)]
    pub extractor_plugin: Option<PathBuf>,
    /// Its options (or those of the plugin `--extractor NAME`), a JSON object.
    #[arg(long, default_value = "{}")]
    pub extractor_plugin_options: String,
    #[arg(long)]
    pub vlm_config: Option<PathBuf>,
    #[arg(long)]
    pub vlm_distant: bool,
    /// Each pose's picture, by panorama id: a directory in the VIGOR naming or a CSV
    /// `path,lat,lon[,id]`. Handed to every component that reads pictures: the VLM and OCR
    /// extractors and the WAG expert's live encoder (`--wag-panorama-model`).
    #[arg(long)]
    pub panorama_dir: Option<PathBuf>,
    /// Side of the pinhole views for `--extractor vlm` or `ocr`, px (default: 1024, 2048
    /// for panoramas wider than 4096).
    #[arg(long)]
    pub vlm_view_px: Option<u32>,
    #[command(flatten)]
    pub ocr: OcrArgs,
}

/// Flags of the OCR extractor (`--extractor ocr`, `loci extract --backend ocr`); the rest of
/// its options are set in a Lua configuration (docs/ocr-extractor.md).
#[derive(Args, Clone, Debug)]
pub struct OcrArgs {
    #[arg(long)]
    pub ocr_models_dir: Option<PathBuf>,
    #[arg(long, default_value_t = loci_extractor_ocr::OcrOptions::default().min_text_score)]
    pub ocr_min_text_score: f32,
    #[arg(long, default_value_t = loci_extractor_ocr::OcrOptions::default().det_side_px)]
    pub ocr_det_side_px: u32,
    #[arg(long)]
    pub ocr_lexicon: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub ocr_threads: usize,
    /// Read only the four views, not the four turned by 45° as well (ocr option `seam_views`
    /// false): about half the reading time, but a sign on a seam between two views is read
    /// as two fragments.
    #[arg(long)]
    pub ocr_no_seam_views: bool,
}

impl OcrArgs {
    /// The extractor's options from these flags, the panoramas and the view side.
    pub fn options(
        &self,
        panoramas: Option<&std::path::Path>,
        view_px: Option<u32>,
    ) -> loci_extractor_ocr::OcrOptions {
        loci_extractor_ocr::OcrOptions {
            models_dir: self.ocr_models_dir.clone().unwrap_or_default(),
            panoramas: panoramas.map(PathBuf::from).unwrap_or_default(),
            view_px: view_px.unwrap_or(0),
            min_text_score: self.ocr_min_text_score,
            det_side_px: self.ocr_det_side_px,
            lexicon: self.ocr_lexicon.clone().unwrap_or_default(),
            threads: self.ocr_threads,
            seam_views: !self.ocr_no_seam_views,
            ..loci_extractor_ocr::OcrOptions::default()
        }
    }
}

/// Filter flags.
#[derive(Args, Clone, Debug)]
pub struct FilterArgs {
    /// Filter: a registered name (built in: histogram) or a filter plugin's name.
    #[arg(long, default_value = loci_config::DEFAULT_FILTER)]
    pub filter: String,
    /// Options of a filter plugin, a JSON object.
    #[arg(long, default_value = "{}")]
    pub filter_options: String,
    #[arg(long, default_value = "uniform")]
    pub prior: String,
    #[arg(long, default_value_t = loci_config::DEFAULT_PRIOR_SIGMA_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub prior_sigma_m: f64,
    #[arg(long, default_value_t = DEFAULT_SIGMA_N_M_PER_SQRT_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub sigma_n_m_per_sqrt_m: f64,
    #[arg(long)]
    pub particles: Option<usize>,
    #[arg(long)]
    pub filter_seed: Option<u64>,
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub roughening_k: Option<f64>,
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub uniform_fraction: Option<f64>,
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub resample_ess_fraction: Option<f64>,
}

/// WAG image expert flags.
#[derive(Args, Clone, Debug)]
pub struct WagArgs {
    #[arg(long)]
    pub wag_patch_embeddings: Option<PathBuf>,
    #[arg(long)]
    pub wag_panorama_model: Option<PathBuf>,
    #[arg(long, default_value = "auto")]
    pub wag_storage: String,
    #[arg(long)]
    pub wag_panorama_embeddings: Option<PathBuf>,
    /// σ_WAG of eq. 6 [default: the paper's 0.1809 (§Baselines, fit on Seattle) for `wag`;
    /// its own maximum-likelihood fit on its calibration set for `wag-sim`].
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub sigma_wag: Option<f64>,
}

/// Every flag group a component's options may come from (what a registration's
/// `from_flags` reads).
#[derive(Clone, Debug)]
pub struct ComponentFlags {
    /// MSM expert and matcher flags.
    pub msm: MsmArgs,
    /// Extractor flags.
    pub extractor: ExtractorArgs,
    /// Filter flags.
    pub filter: FilterArgs,
    /// σ of the oracle's position fix, metres.
    pub oracle_sigma_m: f64,
    /// WAG expert flags.
    pub wag: WagArgs,
}

/// All observation flags of `run`.
#[derive(Args, Clone, Debug)]
pub struct ObservationArgs {
    /// Observation source: none (odometry only), an expert's registered name (msm, wag,
    /// oracle, …) or several joined by commas (`msm,wag`: their product), or plugins (only
    /// the `--expert-plugin` experts).
    #[arg(long, default_value = OBSERVATIONS_NONE)]
    pub observations: String,
    #[arg(long, default_value_t = loci_expert_oracle::DEFAULT_SIGMA_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub oracle_sigma_m: f64,
    #[command(flatten)]
    pub msm: MsmArgs,
    #[command(flatten)]
    pub extractor: ExtractorArgs,
    #[command(flatten)]
    pub wag: WagArgs,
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
}

/// A JSON object from a flag.
pub fn json_object(text: &str, flag: &str) -> Result<Map<String, Value>> {
    let v: Value =
        serde_json::from_str(text).with_context(|| format!("{flag}: not JSON: {text}"))?;
    match v {
        Value::Object(m) => Ok(m),
        _ => bail!("{flag}: expected a JSON object, got {text}"),
    }
}

impl ObservationArgs {
    /// The flag groups as the registrations read them.
    pub fn component_flags(&self, filter: &FilterArgs) -> ComponentFlags {
        ComponentFlags {
            msm: self.msm.clone(),
            extractor: self.extractor.clone(),
            filter: filter.clone(),
            oracle_sigma_m: self.oracle_sigma_m,
            wag: self.wag.clone(),
        }
    }
}

/// A flag group at its defaults (as if none of its flags were given).
pub fn defaults<T: Args + clap::FromArgMatches>() -> Result<T> {
    let m = T::augment_args(clap::Command::new("defaults"))
        .try_get_matches_from(["defaults"])
        .context("the flags' defaults")?;
    Ok(T::from_arg_matches(&m)?)
}

/// Patch and cell geometry flags.
#[derive(Args, Clone, Debug)]
pub struct GridArgs {
    /// Side of the square overhead patches, metres (paper §Dataset: 640 px at zoom 20 ≈ 73 m).
    #[arg(long, default_value_t = loci_core::grid::DEFAULT_PATCH_SIDE_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub patch_side_m: f64,
    /// Distance between patch centres, metres [default: half the side, 50 % overlap].
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub patch_stride_m: Option<f64>,
    /// Patch centres from a file (VIGOR `satellite_<lat>_<lon>.png` names or `lat,lon`
    /// lines) or a VIGOR satellite folder, instead of the lattice.
    #[arg(long)]
    pub patch_centres: Option<PathBuf>,
    /// Side of the filter's cells, metres [default: a quarter of the patch side on the patch
    /// lattice, 18.25 m for 73 m patches, so each patch covers exactly 4 × 4 cells (the
    /// reference); the paper says ~20 m]. Another value covers the map with cells of that
    /// side, not aligned with the patches.
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub cell_size_m: Option<f64>,
}

impl GridArgs {
    /// The grid configuration.
    pub fn to_config(&self) -> GridConfig {
        GridConfig {
            patch_side_m: self.patch_side_m,
            patch_stride_m: self.patch_stride_m,
            patch_centres: self.patch_centres.clone(),
            cell_size_m: self.cell_size_m,
        }
    }
}

/// Rerun flags shared by `run`, `demo` and Lua experiments.
#[derive(Args, Clone, Debug, Default)]
pub struct RerunArgs {
    /// Save a Rerun recording (`.rrd`).
    #[arg(long)]
    pub rerun: Option<PathBuf>,
    /// Stream to a running Rerun viewer (default URL rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, num_args = 0..=1, default_missing_value = "rerun+http://127.0.0.1:9876/proxy")]
    pub rerun_connect: Option<String>,
    /// Paths whose belief heatmap is logged at every step (the first N). (0–1,000)
    #[arg(long, default_value_t = loci_config::DEFAULT_RERUN_BELIEFS, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=1000))]
    pub rerun_beliefs: usize,
    /// Size budget of the recording, MB; steps past it are not logged (with a warning).
    #[arg(long, default_value_t = loci_config::DEFAULT_RERUN_MAX_MB)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub rerun_max_mb: f64,
}

impl RerunArgs {
    /// The logging configuration.
    pub fn to_config(&self) -> LoggingConfig {
        LoggingConfig {
            rerun: self.rerun.clone(),
            rerun_connect: self.rerun_connect.clone(),
            rerun_beliefs: self.rerun_beliefs,
            rerun_max_mb: self.rerun_max_mb,
        }
    }

    /// Overrides `logging` with the flags that were given (a Lua run's `--rerun`).
    pub fn apply_to(&self, logging: &mut LoggingConfig) {
        if self.rerun.is_some() {
            logging.rerun = self.rerun.clone();
        }
        if self.rerun_connect.is_some() {
            logging.rerun_connect = self.rerun_connect.clone();
        }
        if self.rerun_max_mb != loci_config::DEFAULT_RERUN_MAX_MB {
            logging.rerun_max_mb = self.rerun_max_mb;
        }
        if self.rerun_beliefs != loci_config::DEFAULT_RERUN_BELIEFS {
            logging.rerun_beliefs = self.rerun_beliefs;
        }
    }
}

/// `loci run` with flags.
#[derive(Args, Clone, Debug)]
pub struct RunFlags {
    /// Map file.
    #[arg(long)]
    pub map: PathBuf,
    /// Path file made by `loci paths` for this map.
    #[arg(long)]
    pub paths: PathBuf,
    /// Output directory (paths.csv, steps.csv, summary.json, mass_within.svg).
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub observations: ObservationArgs,
    #[command(flatten)]
    pub filter: FilterArgs,
    /// Spacing of the mass-within curves in summary.json and the plot, metres.
    #[arg(long, default_value_t = loci_config::DEFAULT_CURVE_STEP_M)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub curve_step_m: f64,
    #[command(flatten)]
    pub grid: GridArgs,
    #[command(flatten)]
    pub rerun: RerunArgs,
    /// Let simulators (the VLM simulator, wag-sim, oracle, plugins whose manifest declares
    /// them simulators) run on recorded paths (trajectory windows), where they would observe
    /// the recorded track; refused without it.
    #[arg(long)]
    pub allow_simulated_on_recorded: bool,
    /// Print the resolved configuration (JSON) instead of running; `--print-config lua`
    /// prints it as a Lua experiment script.
    #[arg(long, num_args = 0..=1, default_missing_value = "json", value_parser = ["json", "lua"])]
    pub print_config: Option<String>,
}

/// The value parser of every floating-point flag: a finite number (`NaN` and `inf` parse as
/// `f64` but are never a meaningful setting, and would reach the configuration as JSON `null`).
pub fn finite_f64(text: &str) -> std::result::Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{text}` is not a finite number"))
    }
}
