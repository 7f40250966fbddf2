//! # loci-plugin-ocr
//!
//! The offline OCR extractor built as a plugin: `loci run --extractor plugin
//! --extractor-plugin target/…/libloci_plugin_ocr.so --extractor-plugin-options
//! '{"panoramas": "…"}'`. The options and their parsing live with the extractor
//! (`loci_extractor_ocr::plugin`); this crate only exports it, so that the symbols exist in
//! the shared library and nowhere else.

loci_plugin::export_extractor!(
    loci_extractor_ocr::OcrExtractor,
    "ocr-plugin",
    env!("CARGO_PKG_VERSION"),
    "offline OCR of signs and house numbers (PP-OCRv4 through ONNX Runtime): names, house numbers, lexicon categories"
);
