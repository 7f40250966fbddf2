//! Template expert plugin: a weak position fix (a coarse GNSS or Wi-Fi estimate) as a
//! Gaussian over patch centres. Copy this crate, rename it, and replace the likelihood.
//!
//! Options (strict): `centre_m = [east, north]` (metres, map frame), `sigma_m` (> 0).

use loci_core::{ComponentError, Evidence, Expert, Observation, PointM};
use loci_plugin::{Configure, PluginConfig};
use serde::Deserialize;

/// The expert: one Gaussian, the same at every step.
pub struct FixPrior {
    centres: Vec<PointM>,
    centre_m: PointM,
    sigma_m: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    centre_m: [f64; 2],
    sigma_m: f64,
}

impl Configure for FixPrior {
    // What `loci plugin list` shows and the host checks; `null`: required.
    const OPTIONS_SCHEMA: &'static str = r#"{
        "centre_m": {"default": null, "doc": "the prior's centre [x, y] in the map's metric frame, metres (required)"},
        "sigma_m": {"default": null, "doc": "its standard deviation, metres (required, > 0)"}
    }"#;
    fn configure(config: &PluginConfig) -> Result<Self, String> {
        let o: Options = config.options()?;
        if !(o.sigma_m > 0.0 && o.sigma_m.is_finite()) {
            return Err(format!("sigma_m must be > 0, got {}", o.sigma_m));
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
            centre_m: PointM::new(o.centre_m[0], o.centre_m[1]),
            sigma_m: o.sigma_m,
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
