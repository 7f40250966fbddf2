//! # loci-extractor-vlm
//!
//! The paper's first stage (§Approach A, Table I) and its teacher (§Approach C, Table II):
//! a vision-language model reads four pinhole views of a panorama and answers with
//! OSM-style landmark annotations; the same kind of model labels correspondences between a
//! panorama's annotations and nearby map bundles to train the matcher.
//!
//! Key design decision: **prompts are data, not code.** Each prompt is a versioned text file
//! with the JSON schema of its answer (`prompts/`); the version (name + content hash) is part
//! of every cache key and output record, so editing a prompt can never be mistaken for a
//! rerun of the old one.

pub mod answer;
pub mod backend;
pub mod batch;
pub mod client;
pub mod extract;
pub mod extractor;
pub mod label;
pub mod options;
pub mod pinhole;
pub mod prompt;

pub use extractor::VlmExtractor;
pub use options::VlmOptions;
