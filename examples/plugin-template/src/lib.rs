//! Template expert plugin: a weak position fix (a coarse GNSS or Wi-Fi estimate) as a
//! Gaussian over patch centres. Copy this crate, rename it, and replace the likelihood.
//!
//! Options (strict): `centre_m = [east, north]` (metres, map frame), `sigma_m` (> 0). They
//! are one serde type, [`FixPriorOptions`]: its doc comments and defaults become the schema
//! `loci plugin list` shows and the host checks (`Configure::options_schema`), so the
//! schema cannot drift from what `configure` parses.

use loci_core::{ComponentError, Evidence, Expert, Observation, PointM};
use loci_plugin::{Configure, PluginConfig};
use serde::{Deserialize, Serialize};

/// The expert: one Gaussian, the same at every step.
pub struct FixPrior {
    centres: Vec<PointM>,
    centre_m: PointM,
    sigma_m: f64,
}

/// The plugin's options (a `None` default: required).
#[derive(Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct FixPriorOptions {
    /// The prior's centre `[x, y]` in the map's metric frame, metres (required).
    pub centre_m: Option<[f64; 2]>,
    /// Its standard deviation, metres (required, > 0).
    pub sigma_m: Option<f64>,
}

impl Configure for FixPrior {
    fn options_schema() -> Result<String, String> {
        loci_plugin::options_schema::<FixPriorOptions>()
    }
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: FixPriorOptions = config.options()?;
        let (Some(centre_m), Some(sigma_m)) = (o.centre_m, o.sigma_m) else {
            return Err("fix-prior needs `centre_m` and `sigma_m`".into());
        };
        if !(sigma_m > 0.0 && sigma_m.is_finite()) {
            return Err(format!("sigma_m must be > 0, got {sigma_m}"));
        }
        if config.context.patch_centres_m.is_empty() {
            return Err("the context has no patch centres".into());
        }
        Ok(FixPrior {
            centres: config
                .context
                .patch_centres_m
                .iter()
                .map(|&[x, y]| PointM::new(x, y))
                .collect(),
            centre_m: PointM::new(centre_m[0], centre_m[1]),
            sigma_m,
        })
    }
}

impl Expert for FixPrior {
    fn name(&self) -> &str {
        "fix-prior"
    }
    fn describe(&self) -> String {
        format!("fix-prior(σ = {} m)", self.sigma_m)
    }
    fn patches(&self) -> usize {
        self.centres.len()
    }
    fn log_likelihood(
        &self,
        _observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        if patch_ll.len() != self.centres.len() {
            return Err(ComponentError::new(
                "fix-prior",
                format!(
                    "{} patches expected, buffer has {}",
                    self.centres.len(),
                    patch_ll.len()
                ),
            ));
        }
        let s2 = 2.0 * self.sigma_m * self.sigma_m;
        for (ll, c) in patch_ll.iter_mut().zip(&self.centres) {
            *ll = (-(c - self.centre_m).norm_squared() / s2) as f32;
        }
        Ok(Evidence::Informative)
    }
}

// The one line that makes this crate a plugin.
loci_plugin::export_expert!(
    FixPrior,
    "fix-prior",
    env!("CARGO_PKG_VERSION"),
    "template: Gaussian prior around a coarse position fix"
);
