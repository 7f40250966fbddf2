//! The simulated extractor's options as a configuration names them (Lua `extractor = {
//! type = "simulated", … }`, the `--sim-*` flags): one serde type whose doc comments are the
//! documentation lines. Defaults: the paper's human evaluation of VLM annotations.

use crate::{DescribeStyle, SimOptions};
use serde::{Deserialize, Serialize};

/// Options of `{ type = "simulated", … }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SimulatedOptions {
    /// Seed of the simulated observations.
    pub seed: u64,
    /// Mean annotations per panorama, Poisson (paper dataset table, Chicago: 2.5).
    pub mean_annotations: f64,
    /// Share of valid annotations (paper human evaluation: 0.809).
    pub p_valid: f64,
    /// Share valid with a minor tag mistake (paper human evaluation: 0.046).
    pub p_minor: f64,
    /// Share invalid, hallucinated or not present (paper human evaluation: 0.145).
    pub p_invalid: f64,
    /// How a valid annotation describes its landmark: verbose (default; held out from the
    /// shipped matcher's training), terse (the shipped matcher's training style) or verbatim
    /// (the map's tags copied, names noisy: the former simulator); docs/fidelity.md row 24.
    pub style: String,
    /// Report far landmarks seen beyond the patch, at a bearing (docs/far-field.md; off: the
    /// paper's extraction).
    pub far: bool,
    /// σ of a far report's bearing error, degrees, in [0, 180].
    pub far_bearing_sigma_deg: f64,
    /// Most far reports per panorama, 0..=100.
    pub far_max_per_panorama: usize,
    /// Mean far hallucinations per panorama (Poisson), in [0, 100].
    pub far_mean_hallucinations: f64,
    /// A far report's probability decays as exp(−d / (this · the class's range)), in (0, 100].
    pub far_decay_fraction: f64,
    /// Probability that a far report keeps the landmark's name, in [0, 1].
    pub far_p_name: f64,
}

impl Default for SimulatedOptions {
    fn default() -> Self {
        let d = SimOptions::default();
        SimulatedOptions {
            seed: d.seed,
            mean_annotations: d.mean_annotations_per_panorama,
            p_valid: d.p_valid,
            p_minor: d.p_minor,
            p_invalid: d.p_invalid,
            style: d.style.name.to_owned(),
            far: d.far.enabled,
            far_bearing_sigma_deg: d.far.bearing_sigma_deg,
            far_max_per_panorama: d.far.max_per_panorama,
            far_mean_hallucinations: d.far.mean_hallucinations,
            far_decay_fraction: d.far.decay_fraction,
            far_p_name: d.far.p_name,
        }
    }
}

impl SimulatedOptions {
    /// The simulator's options for patches of `patch_side_m` (what the observer sees).
    ///
    /// # Errors
    /// An unknown style, listing the known ones.
    pub fn to_sim_options(&self, patch_side_m: f64) -> Result<SimOptions, loci_core::ValueError> {
        Ok(SimOptions {
            mean_annotations_per_panorama: self.mean_annotations,
            p_valid: self.p_valid,
            p_minor: self.p_minor,
            p_invalid: self.p_invalid,
            style: DescribeStyle::by_name(&self.style)?,
            visibility_side_m: patch_side_m,
            far: crate::FarSimOptions {
                enabled: self.far,
                bearing_sigma_deg: self.far_bearing_sigma_deg,
                max_per_panorama: self.far_max_per_panorama,
                mean_hallucinations: self.far_mean_hallucinations,
                decay_fraction: self.far_decay_fraction,
                p_name: self.far_p_name,
            },
            seed: self.seed,
        })
    }
}
