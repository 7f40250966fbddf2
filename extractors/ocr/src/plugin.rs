//! The OCR extractor's plugin configuration: `extractors/ocr/plugin/` (`loci-plugin-ocr`)
//! builds the `cdylib` (`libloci_plugin_ocr.so`, plugin name `ocr-plugin`) that exports
//! [`OcrExtractor`] through the loci-plugin ABI with this [`Configure`] implementation. Its
//! options are [`OcrOptions`]' keys, strict, with the same defaults; an empty `models_dir`
//! or `onnx_runtime` resolves against `$LOCI_MODELS_DIR`, else `models/` in the working
//! directory.

use crate::extractor::{OcrExtractor, OcrOptions, default_models_dir};
use loci_plugin::{Configure, PluginConfig};

impl Configure for OcrExtractor {
    fn options_schema() -> Result<String, String> {
        loci_plugin::options_schema::<OcrOptions>()
    }
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: OcrOptions = config.options()?;
        OcrExtractor::new(o, &default_models_dir()).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_defaults_are_the_options_defaults_and_cover_every_option() {
        let text = OcrExtractor::options_schema().unwrap_or_default();
        let schema: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(&text).unwrap_or_default();
        let defaults: serde_json::Map<String, serde_json::Value> = schema
            .iter()
            .map(|(k, v)| (k.clone(), v["default"].clone()))
            .collect();
        let parsed: OcrOptions = serde_json::from_value(serde_json::Value::Object(defaults))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(parsed, OcrOptions::default());
        assert_eq!(schema.len(), 16);
        assert_eq!(schema["det_threshold"]["default"], serde_json::json!(0.3));
        assert!(
            schema
                .values()
                .all(|v| v["doc"].as_str().is_some_and(|d| !d.is_empty()))
        );
    }
}
