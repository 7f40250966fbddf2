//! Test fixture of the truth gate: an expert plugin that does not declare itself a simulator
//! (its manifest says `"simulator": false`), so the host must never hand it a panorama's true
//! position. Every observation that arrives over the wire with one is an error naming the
//! panorama — a run with this plugin succeeds only if no truth reached it. It has nothing
//! to say otherwise (uninformative), so it does not change the run's numbers.

use loci_core::{ComponentError, Evidence, Expert, Observation};
use loci_plugin::{Configure, PluginConfig};

/// Fails on any observation that carries the truth.
pub struct TruthProbe {
    patches: usize,
}

impl Configure for TruthProbe {
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        if config.context.path_start_m.is_some() {
            return Err("the host handed a non-simulator the path's true start".into());
        }
        Ok(TruthProbe {
            patches: config.context.patch_centres_m.len(),
        })
    }
}

impl Expert for TruthProbe {
    fn name(&self) -> &str {
        "truth-probe"
    }

    fn patches(&self) -> usize {
        self.patches
    }

    fn log_likelihood(
        &self,
        observation: &Observation<'_>,
        _patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        match observation.panorama.true_position_m {
            Some(p) => Err(ComponentError::new(
                "truth-probe",
                format!(
                    "panorama {:?} arrived with the true position ({:.1}, {:.1}) m, but this plugin is not a simulator",
                    observation.panorama.id, p.x, p.y
                ),
            )),
            None => Ok(Evidence::Uninformative),
        }
    }
}

loci_plugin::export_expert!(
    TruthProbe,
    "truth-probe",
    "0.0.1",
    "test fixture: fails if it ever receives ground truth"
);
