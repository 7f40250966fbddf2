//! # loci-extractor-ocr
//!
//! An offline, free landmark extractor: PaddleOCR's PP-OCRv4 text detector and recogniser
//! and its orientation classifier, run through ONNX Runtime on the same four pinhole views
//! the VLM extractor renders (`loci_extractor_vlm::pinhole`), turn signs into annotations —
//! a street, shop or house name (`name`), a house number (`addr:housenumber`), and, through
//! a small multilingual lexicon, a category (`Kahvila` → `amenity=cafe`).
//!
//! Key design decision: **the models are data, the pipeline is plain Rust.** Everything
//! between the tensors — resizing and normalisation, the DB detector's map → boxes
//! ([`det`]), rotated crops and greedy CTC decoding ([`rec`]), text → tags ([`text`]) — is
//! written and tested here against hand-worked tensors; only the three networks run in
//! ONNX Runtime ([`engine`]). The record version (`prompt_version`) is a hash of the model
//! bytes, the lexicon and every option that changes what is read, so a different model or
//! setting can never be mistaken for a rerun.
//!
//! Entry points: [`OcrExtractor`] (a [`loci_core::Extractor`], registered as `ocr`),
//! [`batch::run_batch`] (`loci extract --backend ocr`), and the plugin crate
//! `extractors/ocr/plugin` (`ocr-plugin`).

pub mod batch;
pub mod det;
pub mod engine;
pub mod extractor;
pub mod geom;
pub mod plugin;
pub mod rec;
pub mod seams;
pub mod text;

pub use engine::{Engine, ModelFiles, OcrError};
pub use extractor::{NAME, OcrExtractor, OcrOptions, Reading};
