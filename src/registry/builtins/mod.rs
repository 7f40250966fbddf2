//! Every built-in component, registered once: its name, summary, typed options (with their
//! defaults — the paper's numbers, cited in the component crates), how the command line's
//! flags fill them, and its constructor: one registration per component, in one module per
//! kind. [`names`] is the only place a built-in component's name is written.

mod experts;
mod extractors;
mod filters;
mod matchers;
mod plugin_ref;

pub use experts::{MsmExpertOptions, msm_expert, wag_expert, wag_options};
pub use extractors::SimulatedOptions;

use crate::flags::ComponentFlags;
use crate::registry::{ComponentOptions, FlagsFn, Registry};
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The built-in components' names: written here once, used by the registrations below and
/// by front ends that compose configurations in code (the demo, `fit-sigma`).
pub mod names {
    /// The MSM expert.
    pub const MSM: &str = "msm";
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
}

/// Registers every built-in component, one registration per component.
pub fn register_all(r: &mut Registry) {
    experts::register(r);
    extractors::register(r);
    matchers::register(r);
    filters::register(r);
}

/// A `from_flags` that serialises typed options.
fn flags<O: Serialize + 'static>(
    f: impl Fn(&ComponentFlags, &Registry) -> Result<O> + Send + Sync + 'static,
) -> Option<Box<FlagsFn>> {
    Some(Box::new(move |flags, r| {
        let o = f(flags, r)?;
        match serde_json::to_value(o)? {
            Value::Object(mut m) => {
                m.values_mut().for_each(crate::registry::shortest_f32);
                Ok(m)
            }
            other => bail!("options must be an object, got {other}"),
        }
    }))
}

/// A flag value as one of a serde enum's names, with the known names in the error.
fn parse_choice<T: serde::de::DeserializeOwned>(value: &str, flag: &str) -> Result<T> {
    serde_json::from_value(Value::String(value.to_owned()))
        .map_err(|e| anyhow::anyhow!("{flag} {value}: {e}"))
}

/// No options.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoOptions {}

impl ComponentOptions for NoOptions {
    const DOCS: &'static [(&'static str, &'static str)] = &[];
}
