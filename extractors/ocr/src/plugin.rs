//! The OCR extractor's plugin configuration: `extractors/ocr/plugin/` (`loci-plugin-ocr`)
//! builds the `cdylib` (`libloci_plugin_ocr.so`, plugin name `ocr-plugin`) that exports
//! [`OcrExtractor`] through the loci-plugin ABI with this [`Configure`] implementation. Its
//! options are [`OcrOptions`]' keys, strict, with the same defaults; an empty `models_dir`
//! or `onnx_runtime` resolves against `$LOCI_MODELS_DIR`, else `models/` in the working
//! directory.

use crate::extractor::{OcrExtractor, OcrOptions, default_models_dir};
use loci_plugin::{Configure, PluginConfig};

/// The plugin schema: every option of [`crate::extractor::OPTION_DOCS`] with its [`OcrOptions::default`].
pub const OPTIONS_SCHEMA: &str = r#"{
    "models_dir": {"default": "", "doc": "folder of det.onnx, rec.onnx, cls.onnx (empty: pp-ocrv4 in $LOCI_MODELS_DIR or models/)"},
    "onnx_runtime": {"default": "", "doc": "libonnxruntime.so (empty: onnxruntime/libonnxruntime.so in the models folder)"},
    "panoramas": {"default": "", "doc": "panorama images for live runs: a VIGOR-named directory or a CSV path,lat,lon (empty: each panorama's image path)"},
    "view_px": {"default": 0, "doc": "side of the four pinhole views, px (0: 1024, 2048 for panoramas wider than 4096)"},
    "det_side_px": {"default": 736, "doc": "longer side of the detector input, px"},
    "det_threshold": {"default": 0.3, "doc": "binarisation threshold of the detection map (PP-OCRv4: 0.3)"},
    "box_threshold": {"default": 0.5, "doc": "least mean detection probability in a box (PP-OCRv4: 0.5)"},
    "unclip_ratio": {"default": 1.6, "doc": "growth of detected boxes (PP-OCRv4: 1.6)"},
    "use_orientation": {"default": true, "doc": "check each line's orientation and turn upside-down ones"},
    "orientation_threshold": {"default": 0.9, "doc": "least upside-down probability before a line is turned (PP-OCR: 0.9)"},
    "min_text_score": {"default": 0.8, "doc": "least recognition score of a line that becomes an annotation"},
    "min_name_chars": {"default": 3, "doc": "least letters of a name"},
    "rec_batch_size": {"default": 8, "doc": "lines per recogniser batch"},
    "lexicon": {"default": "", "doc": "lexicon file, JSON {\"key=value\": [words]} (empty: the shipped one)"},
    "threads": {"default": 0, "doc": "ONNX Runtime threads per model (0: every core)"}
}"#;

impl Configure for OcrExtractor {
    const OPTIONS_SCHEMA: &'static str = OPTIONS_SCHEMA;
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: OcrOptions = config.options()?;
        OcrExtractor::new(o, &default_models_dir()).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::extractor::OPTION_DOCS;

    #[test]
    fn schema_defaults_are_the_options_defaults_and_cover_every_option() {
        let schema: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(OPTIONS_SCHEMA).unwrap_or_default();
        let defaults: serde_json::Map<String, serde_json::Value> = schema
            .iter()
            .map(|(k, v)| (k.clone(), v["default"].clone()))
            .collect();
        let parsed: OcrOptions = serde_json::from_value(serde_json::Value::Object(defaults))
            .unwrap_or_else(|e| panic!("{e}"));
        let d = OcrOptions::default();
        assert_eq!(parsed, d);
        let keys: Vec<&str> = schema.keys().map(String::as_str).collect();
        let mut documented: Vec<&str> = OPTION_DOCS.iter().map(|(k, _)| *k).collect();
        documented.sort_unstable();
        let mut sorted = keys.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, documented);
        for (k, doc) in OPTION_DOCS {
            assert_eq!(schema[k]["doc"].as_str(), Some(doc), "{k}");
        }
        let v = serde_json::to_value(&d).unwrap_or_default();
        assert_eq!(v.as_object().map(|o| o.len()), Some(OPTION_DOCS.len()));
    }
}
