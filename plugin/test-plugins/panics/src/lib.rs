//! Test fixture: an expert whose `log_likelihood` panics, and whose configuration fails when
//! the options say `{"fail": true}`.

use loci_core::{ComponentError, Evidence, Expert, Observation};
use loci_plugin::{Configure, PluginConfig};

/// Panics when observing.
pub struct Panics(usize);

impl Configure for Panics {
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        if config.options.get("fail").and_then(|v| v.as_bool()) == Some(true) {
            return Err("asked to fail".into());
        }
        Ok(Panics(config.context.patch_centres_m.len()))
    }
}

impl Expert for Panics {
    fn name(&self) -> &str {
        "panics"
    }
    fn patches(&self) -> usize {
        self.0
    }
    fn log_likelihood(
        &self,
        _observation: &Observation<'_>,
        _patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        panic!("deliberate panic in observe")
    }
}

loci_plugin::export_expert!(Panics, "panics", "0.0.1", "test fixture that panics");
