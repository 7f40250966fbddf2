//! Every built-in component, registered once: its name, summary, typed options (with their
//! defaults — the paper's numbers, cited in the component crates), how the command line's
//! flags fill them, and its constructor: one registration per component, in one module per
//! kind. [`names`] is the only place a built-in component's name is written.

mod experts;
mod extractors;
mod filters;
mod matchers;
mod plugin_ref;

pub use experts::*;
pub use extractors::*;
pub use filters::*;
pub use matchers::*;

use crate::{ComponentOptions, Registry};
use serde::{Deserialize, Serialize};

/// The built-in components' names: written here once, used by the registrations below and
/// by front ends that compose configurations in code (the demo, `fit-sigma`).
pub mod names {
    /// The MSM expert.
    pub const MSM: &str = loci_expert_msm::NAME;
    /// The oracle expert.
    pub const ORACLE: &str = "oracle";
    /// The particle filter.
    pub const PARTICLE: &str = "particle";
    /// The replay extractor.
    pub const REPLAY: &str = "replay";
    /// The live VLM extractor.
    pub const VLM: &str = "vlm";
    /// The offline OCR extractor.
    pub const OCR: &str = loci_extractor_ocr::NAME;
    /// The learned matcher.
    pub const LEARNED: &str = loci_config::DEFAULT_MATCHER;
    /// The tag-similarity matcher.
    pub const TAG_SIMILARITY: &str = "tag-similarity";
    /// The coarse-class matcher.
    pub const COARSE: &str = "coarse";
    /// The WAG image expert.
    pub const WAG: &str = "wag";
    /// The simulated image expert.
    pub const WAG_SIM: &str = "wag-sim";
    /// The reference component of each kind: a plugin given by library path or name.
    pub const PLUGIN: &str = "plugin";
}

/// Registers every built-in component, one registration per component.
pub fn register_all(r: &mut Registry) {
    experts::register(r);
    extractors::register(r);
    matchers::register(r);
    filters::register(r);
}

/// No options.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoOptions {}

impl ComponentOptions for NoOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[];
}
