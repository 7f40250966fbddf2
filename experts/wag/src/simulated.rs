//! **A simulator, not a method**: an image expert for studies where no imagery or trained
//! model exists (the role the simulated extractor plays for the MSM expert). It reads the true
//! position evaluation runs attach to simulated panoramas and makes the cosine similarity a
//! trained WAG model would give each patch, from three documented parts:
//!
//! `s_p = peak · exp(−d_p² / (2 ℓ²)) + confusion · ⟨a(c_p), a(t)⟩ + noise · ε_p`
//!
//! - **the peak** at the true patch: d_p is the distance from patch p's centre c_p to the true
//!   position t, ℓ = `peak_length_m`. Patches containing t off-centre (the paper's
//!   semi-positives) get part of it;
//! - **spatially correlated confusion** (self-similar areas): a(x) ∈ ℝ^k is a smooth random
//!   "appearance" field (k = [`APPEARANCE_DIM`] independent Gaussian fields of correlation
//!   length `confusion_length_m`, random Fourier features, unit variance, scaled by 1/√k).
//!   Places near t look like t (⟨a, a⟩ ≈ 1), and far-away places look like it by chance
//!   (⟨a(c), a(t)⟩ ~ N(0, 1/k)) — the confusion moves slowly along a path because a(t) does;
//! - **noise**: ε_p ~ N(0, 1) independent per panorama and patch, from a generator seeded by
//!   (`seed`, panorama id), so results do not depend on threads or order.
//!
//! The similarities go through the same eq. 6 as the real expert, with σ = `sigma`. The
//! defaults are calibrated (see `docs/image-expert.md`) so that WAG alone converges about as
//! slowly as the paper's WAG in large environments.

use crate::log_likelihood_in_place;
use loci_core::hash::StableHash;
use loci_core::{ComponentError, Evidence, Expert, Observation, PatchGrid, PointM};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// Registry name of the simulated image expert.
pub const NAME: &str = loci_config::names::WAG_SIM;
/// Dimension of the appearance field.
pub const APPEARANCE_DIM: usize = 4;
/// Random Fourier features per appearance dimension.
const FEATURES: usize = 48;
/// Patches per parallel work item of [`SimImageExpert::similarities`].
const SIM_CHUNK: usize = 8192;

thread_local! {
    /// The noise of one panorama, kept per thread between calls (one allocation per thread).
    static NOISE: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Parameters of the simulated image expert (see the module docs); also its registry options
/// (strict: unknown keys are refused, missing ones take the defaults).
#[derive(
    Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(default, deny_unknown_fields)]
pub struct SimImageParams {
    /// Seed of the appearance field and of the noise (per panorama id).
    pub seed: u64,
    /// Height of the similarity peak at the true position (cosine units).
    pub peak: f64,
    /// Gaussian width ℓ of the peak, metres (patches holding the truth off-centre get part:
    /// semi-positives).
    pub peak_length_m: f64,
    /// Weight of the appearance similarity ⟨a(patch), a(truth)⟩ (self-similar areas).
    pub confusion: f64,
    /// Correlation length of the random appearance field, metres (how slowly confusion
    /// changes along a path).
    pub confusion_length_m: f64,
    /// σ of independent per-patch noise.
    pub noise: f64,
    /// σ_WAG of eq. 6: the simulator's own maximum-likelihood fit on its calibration set
    /// (0.3309; docs/image-expert.md), not the paper's 0.1809.
    pub sigma: f64,
}

/// The calibrated peak (`loci wag calibrate-sim` on Liechtenstein calibration paths, seeds
/// 1000: the candidate whose image-expert-alone EDC₁₀₀, 1,025 m, was nearest the 1,000 m
/// target; docs/image-expert.md).
pub const CALIBRATED_PEAK: f64 = 0.175;
/// σ_WAG of the simulator at [`CALIBRATED_PEAK`]: its own half-normal maximum-likelihood fit
/// on the calibration poses (as the paper fits σ_WAG on true pairs), not the paper's 0.1809 —
/// which would make its log-likelihood about 3.3× too sharp.
pub const CALIBRATED_SIGMA: f64 = 0.3309;

impl Default for SimImageParams {
    fn default() -> Self {
        SimImageParams {
            seed: 0,
            peak: CALIBRATED_PEAK,
            peak_length_m: 30.0,
            confusion: 0.30,
            confusion_length_m: 200.0,
            noise: 0.08,
            sigma: CALIBRATED_SIGMA,
        }
    }
}

impl SimImageParams {
    /// Checks every parameter is finite and in range, naming the first that is not.
    pub fn validate(&self) -> Result<(), loci_core::ValueError> {
        for (name, v, positive) in [
            ("peak", self.peak, false),
            ("peak_length_m", self.peak_length_m, true),
            ("confusion", self.confusion, false),
            ("confusion_length_m", self.confusion_length_m, true),
            ("noise", self.noise, false),
            ("sigma", self.sigma, true),
        ] {
            let ok = v.is_finite() && if positive { v > 0.0 } else { v >= 0.0 };
            if !ok {
                return Err(loci_core::ValueError::out_of_range(
                    name,
                    v,
                    format!(
                        "must be a finite number {} 0",
                        if positive { ">" } else { "≥" }
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// One appearance field: `FEATURES` cosines per dimension.
struct Field {
    /// Frequencies (rad/m), `APPEARANCE_DIM × FEATURES` pairs.
    omega: Vec<[f64; 2]>,
    /// Phases.
    phase: Vec<f64>,
}

impl Field {
    fn new(seed: u64, length_m: f64) -> Field {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_a11e);
        let n = APPEARANCE_DIM * FEATURES;
        let mut omega = Vec::with_capacity(n);
        let mut phase = Vec::with_capacity(n);
        for _ in 0..n {
            let (x, y): (f64, f64) = (
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            );
            omega.push([x / length_m, y / length_m]);
            phase.push(rng.random_range(0.0..std::f64::consts::TAU));
        }
        Field { omega, phase }
    }

    /// a(x), scaled so that ⟨a(x), a(x)⟩ ≈ 1.
    fn at(&self, p: PointM) -> [f32; APPEARANCE_DIM] {
        let scale = (2.0 / FEATURES as f64).sqrt() / (APPEARANCE_DIM as f64).sqrt();
        let mut out = [0.0f32; APPEARANCE_DIM];
        for (j, o) in out.iter_mut().enumerate() {
            let mut s = 0.0;
            for m in j * FEATURES..(j + 1) * FEATURES {
                s += (self.omega[m][0] * p.x + self.omega[m][1] * p.y + self.phase[m]).cos();
            }
            *o = (s * scale) as f32;
        }
        out
    }
}

/// The simulated image expert (see the module docs).
pub struct SimImageExpert {
    params: SimImageParams,
    centres: Vec<PointM>,
    appearance: Vec<[f32; APPEARANCE_DIM]>,
    field: Field,
}

impl SimImageExpert {
    /// The expert over `patches`.
    pub fn new(
        patches: &PatchGrid,
        params: SimImageParams,
    ) -> Result<SimImageExpert, ComponentError> {
        params
            .validate()
            .map_err(|m| ComponentError::new(NAME, m.to_string()))?;
        let field = Field::new(params.seed, params.confusion_length_m);
        let appearance = patches.centres().iter().map(|&c| field.at(c)).collect();
        Ok(SimImageExpert {
            params,
            centres: patches.centres().to_vec(),
            appearance,
            field,
        })
    }

    /// The similarities of every patch for a panorama taken at `truth` (into `out`).
    ///
    /// The noise is one generator's stream in patch order (so it depends on the seed and the
    /// panorama alone); it is drawn on one worker while the others compute the peak and the
    /// confusion in parallel, and the two are added in the same order as a single pass would.
    pub fn similarities(&self, panorama_id: &str, truth: PointM, out: &mut [f32]) {
        let p = &self.params;
        let a_t = self.field.at(truth);
        let k = 1.0 / (2.0 * p.peak_length_m * p.peak_length_m);
        let mut h = StableHash::seeded(p.seed);
        h.part(panorama_id.as_bytes());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(h.finish());
        let (peak, conf, noise) = (p.peak as f32, p.confusion as f32, p.noise as f32);
        let n = out.len().min(self.centres.len());
        let mut eps = NOISE.with(|b| std::mem::take(&mut *b.borrow_mut()));
        eps.resize(n, 0.0);
        let out = &mut out[..n];
        rayon::join(
            || {
                for e in eps.iter_mut() {
                    *e = StandardNormal.sample(&mut rng);
                }
            },
            || {
                out.par_chunks_mut(SIM_CHUNK)
                    .zip(self.centres.par_chunks(SIM_CHUNK))
                    .zip(self.appearance.par_chunks(SIM_CHUNK))
                    .for_each(|((o, c), a)| {
                        for ((o, c), a) in o.iter_mut().zip(c).zip(a) {
                            let d2 = (c - truth).norm_squared();
                            let peak_term = if d2 * k < 30.0 {
                                peak * (-(d2 * k)).exp() as f32
                            } else {
                                0.0
                            };
                            let dot: f32 = a.iter().zip(&a_t).map(|(x, y)| x * y).sum();
                            *o = peak_term + conf * dot;
                        }
                    });
            },
        );
        out.par_chunks_mut(SIM_CHUNK)
            .zip(eps.par_chunks(SIM_CHUNK))
            .for_each(|(o, e)| {
                for (o, e) in o.iter_mut().zip(e) {
                    *o = (*o + noise * e).clamp(-1.0, 1.0);
                }
            });
        NOISE.with(|b| *b.borrow_mut() = eps);
    }
}

impl Expert for SimImageExpert {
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
        let pano = observation.panorama;
        let truth = pano.true_position_for(NAME)?;
        loci_core::check_patch_output(NAME, patch_ll, self.centres.len())?;
        self.similarities(&pano.id, truth, patch_ll);
        Ok(log_likelihood_in_place(patch_ll, self.params.sigma))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use loci_core::{Panorama, RectM};

    fn grid() -> PatchGrid {
        PatchGrid::lattice(
            RectM::new(PointM::new(0.0, 0.0), PointM::new(3000.0, 3000.0)),
            73.0,
            36.5,
        )
        .unwrap()
    }

    #[test]
    fn the_appearance_field_has_unit_self_similarity_and_decorrelates_with_distance() {
        let f = Field::new(3, 200.0);
        let mut near = 0.0;
        let mut far = 0.0;
        let mut selfsim = 0.0;
        let n = 400;
        for i in 0..n {
            let p = PointM::new(37.0 * i as f64, 11.0 * i as f64);
            let a = f.at(p);
            let dot = |b: [f32; APPEARANCE_DIM]| {
                a.iter().zip(&b).map(|(x, y)| f64::from(x * y)).sum::<f64>()
            };
            selfsim += dot(a);
            near += dot(f.at(PointM::new(p.x + 20.0, p.y)));
            far += dot(f.at(PointM::new(p.x + 5000.0, p.y - 3000.0)));
        }
        let (selfsim, near, far) = (selfsim / n as f64, near / n as f64, far / n as f64);
        assert!((selfsim - 1.0).abs() < 0.25, "⟨a,a⟩ = {selfsim}");
        assert!(near > 0.8 * selfsim, "20 m: {near}");
        assert!(far.abs() < 0.2, "far: {far}");
    }

    #[test]
    fn the_parallel_similarities_are_the_bits_of_one_sequential_pass() {
        // The definition, one patch after another with one generator (the module docs).
        let g = grid();
        let e = SimImageExpert::new(&g, SimImageParams::default()).unwrap();
        let p = e.params;
        for (id, truth) in [
            ("p0-s3", PointM::new(1210.0, 1730.0)),
            ("q", PointM::new(5.0, 2990.0)),
        ] {
            let a_t = e.field.at(truth);
            let k = 1.0 / (2.0 * p.peak_length_m * p.peak_length_m);
            let mut h = StableHash::seeded(p.seed);
            h.part(id.as_bytes());
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(h.finish());
            let want: Vec<f32> = e
                .centres
                .iter()
                .zip(&e.appearance)
                .map(|(c, a)| {
                    let d2 = (c - truth).norm_squared();
                    let peak = if d2 * k < 30.0 {
                        p.peak as f32 * (-(d2 * k)).exp() as f32
                    } else {
                        0.0
                    };
                    let dot: f32 = a.iter().zip(&a_t).map(|(x, y)| x * y).sum();
                    let eps: f32 = StandardNormal.sample(&mut rng);
                    (peak + p.confusion as f32 * dot + p.noise as f32 * eps).clamp(-1.0, 1.0)
                })
                .collect();
            let mut got = vec![0.0; g.len()];
            e.similarities(id, truth, &mut got);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "{id}");
        }
    }

    #[test]
    fn peaks_near_the_truth_is_deterministic_and_refuses_real_panoramas() {
        let g = grid();
        let e = SimImageExpert::new(&g, SimImageParams::default()).unwrap();
        let truth = PointM::new(1210.0, 1730.0);
        let pano = Panorama {
            id: "p0-s3".into(),
            true_position_m: Some(truth),
            ..Default::default()
        };
        let obs = Observation {
            panorama: &pano,
            annotations: &[],
            history: &[],
        };
        let mut a = vec![0.0; g.len()];
        let mut b = vec![0.0; g.len()];
        assert_eq!(
            e.log_likelihood(&obs, &mut a).unwrap(),
            Evidence::Informative
        );
        e.log_likelihood(&obs, &mut b).unwrap();
        assert_eq!(a, b);
        // One view is weak evidence (as a real WAG's is), but on average over places the
        // patch nearest the truth scores about `peak`·exp(−d²/2ℓ²) + `confusion`·⟨a, a⟩ above
        // the typical patch (⟨a(t), a(t)⟩ has mean 1 over places).
        let mut lift = 0.0;
        let n = 40;
        for i in 0..n {
            let t = PointM::new(300.0 + 61.0 * i as f64, 2700.0 - 53.0 * i as f64);
            let nearest = (0..g.len())
                .min_by(|&x, &y| {
                    (g.centres()[x] - t)
                        .norm()
                        .total_cmp(&(g.centres()[y] - t).norm())
                })
                .unwrap();
            e.similarities(&format!("q{i}"), t, &mut a);
            let mut sorted = a.clone();
            sorted.sort_by(f32::total_cmp);
            lift += f64::from(a[nearest] - sorted[sorted.len() / 2]) / f64::from(n);
        }
        let p = SimImageParams::default();
        assert!(lift > 0.6 * (p.peak + p.confusion), "lift {lift}");
        let real = Panorama {
            id: "real".into(),
            ..Default::default()
        };
        let err = e
            .log_likelihood(
                &Observation {
                    panorama: &real,
                    annotations: &[],
                    history: &[],
                },
                &mut a,
            )
            .unwrap_err()
            .to_string();
        assert!(err.contains("no true position"), "{err}");
        let bad = SimImageParams {
            peak_length_m: 0.0,
            ..SimImageParams::default()
        };
        assert!(SimImageExpert::new(&g, bad).is_err());
    }
}
