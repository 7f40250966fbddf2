//! Test fixture: an expert whose declared options schema is not valid JSON. A host must
//! refuse the library when it registers it, naming its path.

use loci_core::{ComponentError, Evidence, Expert, Observation};
use loci_plugin::{Configure, PluginConfig};

/// Never configured: the host refuses the library first.
pub struct BadSchema;

impl Configure for BadSchema {
    const OPTIONS_SCHEMA: &'static str = r#"{"sigma_m": {"default": 1.0,"#;
    fn configure(_config: &PluginConfig) -> Result<Self, String> {
        Ok(BadSchema)
    }
}

impl Expert for BadSchema {
    fn name(&self) -> &str {
        "bad-schema"
    }
    fn patches(&self) -> usize {
        0
    }
    fn log_likelihood(
        &self,
        _observation: &Observation<'_>,
        _patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        Ok(Evidence::Uninformative)
    }
}

loci_plugin::export_expert!(
    BadSchema,
    "bad-schema",
    "0.0.1",
    "test fixture with an invalid options schema"
);
