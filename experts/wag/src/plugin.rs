//! The WAG expert's plugin configuration: `experts/wag/plugin/` (`loci-plugin-wag`) builds
//! the `cdylib` (`libloci_plugin_wag.so`) that exports [`WagExpert`] through the loci-plugin
//! ABI with this [`Configure`] implementation. Options
//! (strict): `patch_embeddings` (`.wag` or `.npy`, required), `panorama_embeddings`,
//! `panorama_model` (with `onnx_runtime`, the path of `libonnxruntime.so`), `storage`
//! (`auto`, `f32`, `int8`), `sigma`. The context must name the map file and the patch grid
//! (the patch embeddings must have been made for it).

use crate::{Embeddings, PanoramaEmbeddings, PatchMatrix, Storage, WagExpert};
use loci_plugin::{Configure, PluginConfig};
use serde::Deserialize;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    patch_embeddings: PathBuf,
    #[serde(default)]
    panorama_embeddings: Option<PathBuf>,
    #[serde(default)]
    panorama_model: Option<PathBuf>,
    #[serde(default)]
    onnx_runtime: Option<PathBuf>,
    #[serde(default = "default_storage")]
    storage: String,
    #[serde(default = "default_sigma")]
    sigma: f64,
}

fn default_storage() -> String {
    "auto".into()
}
fn default_sigma() -> f64 {
    crate::DEFAULT_SIGMA_WAG
}

impl Configure for WagExpert {
    const OPTIONS_SCHEMA: &'static str = r#"{
        "patch_embeddings": {"default": null, "doc": "patch embeddings: a .wag store (loci wag embed) or .npy [patches, dim] in the run's patch order (required)"},
        "panorama_embeddings": {"default": "", "doc": ".npy [panoramas, dim] with <file>.csv naming each row's panorama_id"},
        "panorama_model": {"default": "", "doc": "panorama encoder (ONNX + <model>.onnx.json) for panoramas not in panorama_embeddings"},
        "onnx_runtime": {"default": "", "doc": "path of libonnxruntime.so (needed with panorama_model)"},
        "storage": {"default": "auto", "doc": "patch embeddings in memory: auto, f32 or int8"},
        "sigma": {"default": 0.1809, "doc": "σ_WAG of eq. 6 (paper §Baselines: 0.1809, fit on Seattle)"}
    }"#;
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: Options = config.options()?;
        let map = config.context.load_map()?;
        let patches = config.context.patch_grid()?;
        let hash = crate::embed::patches_hash(map.frame(), &patches);
        let e =
            Embeddings::from_file(&o.patch_embeddings, Some(&hash)).map_err(|e| e.to_string())?;
        if e.rows() != patches.len() {
            return Err(format!(
                "{}: {} patch embeddings for {} patches",
                o.patch_embeddings.display(),
                e.rows(),
                patches.len()
            ));
        }
        let storage = Storage::parse(&o.storage)?;
        let panoramas = match o.panorama_embeddings.filter(|p| !p.as_os_str().is_empty()) {
            Some(p) => Some(Arc::new(
                PanoramaEmbeddings::read(&p).map_err(|e| e.to_string())?,
            )),
            None => None,
        };
        let encoder = match o.panorama_model.filter(|p| !p.as_os_str().is_empty()) {
            Some(m) => {
                let rt = o
                    .onnx_runtime
                    .filter(|p| !p.as_os_str().is_empty())
                    .ok_or("panorama_model needs onnx_runtime (the path of libonnxruntime.so)")?;
                let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
                Some(Arc::new(
                    crate::encoder::ImageEncoder::load(&m, &rt, threads)
                        .map_err(|e| e.to_string())?,
                ))
            }
            None => None,
        };
        WagExpert::with_sources(
            Arc::new(PatchMatrix::new(e, storage)),
            panoramas,
            encoder,
            o.sigma,
        )
        .map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod schema_tests {
    use super::*;

    #[test]
    fn the_declared_defaults_are_the_crates() {
        let v: serde_json::Value =
            serde_json::from_str(<WagExpert as Configure>::OPTIONS_SCHEMA).unwrap();
        assert_eq!(v["storage"]["default"], default_storage());
        assert_eq!(v["sigma"]["default"].as_f64().unwrap(), default_sigma());
        assert!(v["patch_embeddings"]["default"].is_null());
        assert_eq!(v.as_object().unwrap().len(), 6);
    }
}
