//! Test fixture of the truth gate: an expert plugin whose manifest declares it a simulator
//! (`Configure::SIMULATOR`, ABI 1.2), so the host must hand it every panorama's true position.
//! An observation without one is an error naming the panorama; otherwise it has nothing to
//! say (uninformative).

use loci_core::{ComponentError, Evidence, Expert, Observation};
use loci_plugin::{Configure, PluginConfig};

/// Fails on any observation that lacks the truth.
pub struct TruthSim {
    patches: usize,
}

impl Configure for TruthSim {
    const SIMULATOR: bool = true;

    fn configure(config: &PluginConfig) -> Result<Self, String> {
        Ok(TruthSim {
            patches: config.context.patch_centres_m.len(),
        })
    }
}

impl Expert for TruthSim {
    fn name(&self) -> &str {
        "truth-sim"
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
            Some(_) => Ok(Evidence::Uninformative),
            None => Err(ComponentError::new(
                "truth-sim",
                format!(
                    "panorama {:?} arrived without the true position, but this plugin's manifest declares it a simulator",
                    observation.panorama.id
                ),
            )),
        }
    }
}

loci_plugin::export_expert!(
    TruthSim,
    "truth-sim",
    "0.0.1",
    "test fixture: a simulator plugin that fails without the ground truth"
);
