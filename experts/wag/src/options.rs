//! The WAG expert's options: [`WagOptions`] for the built-in `wag` (the registry, Lua
//! `{ type = "wag", … }`, the `--wag-*` flags) and [`WagPluginOptions`] for its plugin build,
//! which adds the one thing the plugin cannot get from the binary (the ONNX Runtime library).
//! Each field's doc comment is its documentation line.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Options of `{ type = "wag", … }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct WagOptions {
    /// Overhead-patch embeddings: a .wag store from `loci wag embed`, or .npy float32
    /// `[patches, dim]` in the run's patch order (`loci wag patches` lists the order)
    /// (required).
    pub patch_embeddings: Option<PathBuf>,
    /// Panorama embeddings, .npy float32 `[panoramas, dim]`, with `<file>.csv` naming each
    /// row's panorama_id (`loci wag embed-panoramas`); this or panorama_model is required.
    pub panorama_embeddings: Option<PathBuf>,
    /// Panorama encoder, ONNX with its `<model>.onnx.json` sidecar: encodes the pictures of
    /// panoramas not in panorama_embeddings.
    pub panorama_model: Option<PathBuf>,
    /// Patch embeddings in memory: f32, int8 (a quarter of the memory traffic; cosines
    /// within 2·10⁻³), int4 (an eighth; cosines within 0.024, eq. 6 within 0.6 nats near the
    /// best patch on real backbone embeddings) or auto (int8 above 64 MiB of f32).
    pub storage: String,
    /// σ_WAG of eq. 6 (paper §Baselines: 0.1809, fit on Seattle; WAG+OSM 0.2462, LOCI-EF
    /// 0.1876).
    pub sigma: f64,
}

impl Default for WagOptions {
    fn default() -> Self {
        WagOptions {
            patch_embeddings: None,
            panorama_embeddings: None,
            panorama_model: None,
            storage: "auto".into(),
            sigma: crate::DEFAULT_SIGMA_WAG,
        }
    }
}

/// Options of the WAG plugin (`libloci_plugin_wag.so`): the built-in's, with the same
/// defaults, and the ONNX Runtime library a panorama encoder needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct WagPluginOptions {
    /// Overhead-patch embeddings: a .wag store from `loci wag embed`, or .npy float32
    /// `[patches, dim]` in the run's patch order (required).
    pub patch_embeddings: Option<PathBuf>,
    /// Panorama embeddings, .npy float32 `[panoramas, dim]`, with `<file>.csv` naming each
    /// row's panorama_id.
    pub panorama_embeddings: Option<PathBuf>,
    /// Panorama encoder, ONNX with its `<model>.onnx.json` sidecar, for panoramas not in
    /// panorama_embeddings.
    pub panorama_model: Option<PathBuf>,
    /// Path of libonnxruntime.so (needed with panorama_model).
    pub onnx_runtime: Option<PathBuf>,
    /// Patch embeddings in memory: auto, f32, int8 or int4.
    pub storage: String,
    /// σ_WAG of eq. 6 (paper §Baselines: 0.1809, fit on Seattle).
    pub sigma: f64,
}

impl Default for WagPluginOptions {
    fn default() -> Self {
        let d = WagOptions::default();
        WagPluginOptions {
            patch_embeddings: d.patch_embeddings,
            panorama_embeddings: d.panorama_embeddings,
            panorama_model: d.panorama_model,
            onnx_runtime: None,
            storage: d.storage,
            sigma: d.sigma,
        }
    }
}
