//! Every built-in component, registered once: its name, summary, typed options (with their
//! defaults — the paper's numbers, cited in the component crates), how the command line's
//! flags fill them, and its constructor: one registration per component, in one module per
//! kind. [`names`] (`loci_config::names`) is the only place a built-in component's name is
//! written.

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

/// The built-in components' names (written once, in `loci-config`).
pub use loci_config::names;

/// Registers every built-in component, one registration per component.
pub fn register_all(r: &mut Registry) {
    experts::register(r);
    extractors::register(r);
    matchers::register(r);
    filters::register(r);
}

/// No options.
#[derive(Clone, Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NoOptions {}

impl ComponentOptions for NoOptions {}
