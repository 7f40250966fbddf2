//! The WAG expert's plugin configuration: `experts/wag/plugin/` (`loci-plugin-wag`) builds
//! the `cdylib` (`libloci_plugin_wag.so`) that exports [`WagExpert`] through the loci-plugin
//! ABI with this [`Configure`] implementation. Options
//! (strict): `patch_embeddings` (`.wag` or `.npy`, required), `panorama_embeddings`,
//! `panorama_model` (with `onnx_runtime`, the path of `libonnxruntime.so`), `storage`
//! (`auto`, `f32`, `int8`, `int4`), `sigma`. The context must name the map file and the patch grid
//! (the patch embeddings must have been made for it).

use crate::options::WagPluginOptions;
use crate::{Embeddings, PanoramaEmbeddings, PatchMatrix, Storage, WagExpert};
use loci_plugin::{Configure, PluginConfig};
use std::sync::Arc;

impl Configure for WagExpert {
    fn options_schema() -> Result<String, String> {
        loci_plugin::options_schema::<WagPluginOptions>()
    }
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: WagPluginOptions = config.options()?;
        let Some(patch_embeddings) = o.patch_embeddings else {
            return Err("the wag plugin needs `patch_embeddings`".into());
        };
        let map = config.context.load_map()?;
        let patches = config.context.patch_grid()?;
        let hash = crate::embed::patches_hash(map.frame(), &patches);
        let e = Embeddings::from_file(&patch_embeddings, Some(&hash)).map_err(|e| e.to_string())?;
        if e.rows() != patches.len() {
            return Err(format!(
                "{}: {} patch embeddings for {} patches",
                patch_embeddings.display(),
                e.rows(),
                patches.len()
            ));
        }
        let storage = Storage::parse(&o.storage).map_err(|e| e.to_string())?;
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
    fn the_schema_is_the_options_type_with_the_built_ins_defaults() {
        let v: serde_json::Value =
            serde_json::from_str(&<WagExpert as Configure>::options_schema().unwrap()).unwrap();
        let built_in = crate::WagOptions::default();
        assert_eq!(v["storage"]["default"], built_in.storage.as_str());
        assert_eq!(v["sigma"]["default"].as_f64().unwrap(), built_in.sigma);
        assert!(v["patch_embeddings"]["default"].is_null());
        assert_eq!(v.as_object().unwrap().len(), 6);
        assert!(
            v["onnx_runtime"]["doc"]
                .as_str()
                .unwrap()
                .contains("libonnxruntime")
        );
    }
}
