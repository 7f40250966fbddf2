//! # loci-expert-oracle
//!
//! **A simulator, not a method.** The oracle expert reads the true position that evaluation
//! runs attach to each simulated panorama ([`loci_core::Panorama::true_position_m`]) and
//! returns a Gaussian log-likelihood around it over the patch grid:
//! `log p(o | patch) = −d² / (2 σ²)`, d the distance from the patch centre to the truth.
//!
//! It stands for "an ideal position fix of accuracy σ" and is used to test filters end to
//! end and to bound what any observation model can achieve on a path set. It refuses to run
//! on panoramas without a true position, so it can never leak into a real deployment.

use loci_core::{ComponentError, Evidence, Expert, Observation, PatchGrid, PointM};

/// Registry name of the oracle expert.
pub const NAME: &str = loci_config::names::ORACLE;
/// Default σ of the simulated position fix, metres (an upper bound for comparisons, not a
/// number from the paper).
pub const DEFAULT_SIGMA_M: f64 = 50.0;

/// Options of `{ type = "oracle", … }`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct OracleOptions {
    /// σ of the simulated position fix, metres (50).
    pub sigma_m: f64,
}

impl Default for OracleOptions {
    fn default() -> Self {
        OracleOptions {
            sigma_m: DEFAULT_SIGMA_M,
        }
    }
}

/// The oracle expert (see the crate docs).
pub struct OracleExpert {
    centres: Vec<PointM>,
    sigma_m: f64,
}

impl OracleExpert {
    /// An oracle over the patches of `patches` with standard deviation `sigma_m` metres.
    pub fn new(patches: &PatchGrid, sigma_m: f64) -> Result<OracleExpert, ComponentError> {
        if !(sigma_m.is_finite() && sigma_m > 0.0) {
            return Err(ComponentError::new(
                NAME,
                format!("sigma_m must be a positive finite number, got {sigma_m}"),
            ));
        }
        Ok(OracleExpert {
            centres: patches.centres().to_vec(),
            sigma_m,
        })
    }
}

impl Expert for OracleExpert {
    fn name(&self) -> &str {
        NAME
    }

    fn patches(&self) -> usize {
        self.centres.len()
    }

    fn log_likelihood(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        let truth = observation.panorama.true_position_for(NAME)?;
        loci_core::check_patch_output(NAME, patch_ll, self.centres.len())?;
        let k = 1.0 / (2.0 * self.sigma_m * self.sigma_m);
        for (o, c) in patch_ll.iter_mut().zip(&self.centres) {
            *o = (-(c - truth).norm_squared() * k) as f32;
        }
        Ok(Evidence::Informative)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use loci_core::{Panorama, RectM};

    #[test]
    fn peaks_at_the_patch_nearest_the_truth_and_refuses_real_panoramas() {
        let grid = PatchGrid::lattice(
            RectM::new(PointM::new(0.0, 0.0), PointM::new(500.0, 500.0)),
            73.0,
            36.5,
        )
        .unwrap();
        let oracle = OracleExpert::new(&grid, 30.0).unwrap();
        let truth = PointM::new(210.0, 330.0);
        let pano = Panorama {
            id: "p".into(),
            true_position_m: Some(truth),
            ..Default::default()
        };
        let mut ll = vec![0.0; oracle.patches()];
        let obs = Observation {
            panorama: &pano,
            annotations: &[],
            history: &[],
        };
        assert_eq!(
            oracle.log_likelihood(&obs, &mut ll).unwrap(),
            Evidence::Informative
        );
        let best = (0..ll.len())
            .max_by(|&a, &b| ll[a].total_cmp(&ll[b]))
            .unwrap();
        let nearest = (0..ll.len())
            .min_by(|&a, &b| {
                (grid.centres()[a] - truth)
                    .norm()
                    .total_cmp(&(grid.centres()[b] - truth).norm())
            })
            .unwrap();
        assert_eq!(best, nearest);
        let real = Panorama {
            id: "real".into(),
            ..Default::default()
        };
        let obs = Observation {
            panorama: &real,
            annotations: &[],
            history: &[],
        };
        let err = oracle
            .log_likelihood(&obs, &mut ll)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("oracle") && err.contains("no true position"),
            "{err}"
        );
        assert!(OracleExpert::new(&grid, 0.0).is_err());
    }
}
