//! The observation side of a run: an extractor's annotations scored by a product of experts,
//! fused (weights or a fusion rule) and mapped to the filter's cells — one observation's
//! log-likelihood per cell, what a filter's update takes.

use crate::share::StepShare;
use crate::timing::StageTimes;
use loci_core::{
    Annotation, CellPatchMap, ComponentError, Evidence, Expert, Extractor, Observation, Panorama,
};
use std::sync::Arc;

pub use crate::fusion::{ExpertSummary, FusionRule, StepContext};

/// The observation side of a run: an optional extractor feeding annotations to a product
/// of experts, whose summed patch log-likelihoods are mapped to cells by the maximum rule.
pub struct Observers {
    /// Produces annotations for each panorama; `None` gives experts no annotations.
    pub extractor: Option<Arc<dyn Extractor>>,
    /// The experts; their log-likelihoods are added per patch (product of experts).
    pub experts: Vec<Arc<dyn Expert>>,
    /// Patch → cell mapping for the filter grid.
    pub cells: Arc<CellPatchMap>,
    /// Number of patches every expert must score.
    pub patches: usize,
    /// Per-expert exponents of the product of experts (tempering), in `experts` order;
    /// missing entries are 1. The fused patch log-likelihood is `Σ_e w_e · ll_e`.
    pub weights: Vec<f32>,
    /// A rule that decides the weights per step from per-expert summaries (replaces
    /// `weights` for the steps where it answers).
    pub rule: Option<Arc<dyn FusionRule>>,
    /// Which components are simulators and so receive each panorama's true position (the
    /// truth gate, see [`loci_core::Panorama`]); everything else gets the id and picture.
    pub truth: TruthAccess,
    /// Each pose's picture by panorama id (`--panorama-dir`), handed to every component as
    /// [`Panorama::image_path`]; `None` when the run has no pictures.
    pub images: Option<Arc<PanoramaImages>>,
}

/// Panorama pictures by id (from a VIGOR folder or a `path,lat,lon,id` CSV).
pub type PanoramaImages = std::collections::HashMap<String, std::path::PathBuf>;

/// Which observation components receive the ground truth: the simulators, as their
/// registrations (or a plugin's manifest) declare them.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TruthAccess {
    /// The extractor is a simulator.
    pub extractor: bool,
    /// Each expert, in `experts` order, is a simulator (missing entries: not).
    pub experts: Vec<bool>,
}

impl TruthAccess {
    /// Whether any component sees the truth.
    pub fn any(&self) -> bool {
        self.extractor || self.experts.iter().any(|&x| x)
    }

    fn expert(&self, i: usize) -> bool {
        self.experts.get(i).copied().unwrap_or(false)
    }
}

/// Scratch buffers of one worker, sized once.
#[derive(Default)]
pub(crate) struct Scratch {
    patch_sum: Vec<f32>,
    per_expert: Vec<f32>,
    /// The last observation's log-likelihood per cell.
    pub(crate) cell_ll: Vec<f32>,
    /// The path's earlier panoramas, most recent first ([`loci_core::Observation::history`];
    /// kept by the localizer, cleared for each path).
    pub(crate) history: Vec<loci_core::PastPanorama>,
}

impl Scratch {
    /// The buffers of a run over `cells` cells with `observers`.
    pub(crate) fn for_run(cells: usize, observers: Option<&Observers>) -> Scratch {
        Scratch {
            patch_sum: vec![0.0; observers.map_or(0, |o| o.patches)],
            per_expert: Vec::new(),
            cell_ll: vec![0.0; if observers.is_some() { cells } else { 0 }],
            history: Vec::new(),
        }
    }
}

impl Observers {
    /// A description for logs and summaries, e.g. `"none"` or `"oracle"`.
    pub fn describe(&self) -> String {
        if self.experts.is_empty() {
            return "none".into();
        }
        let names: Vec<String> = self.experts.iter().map(|e| e.describe()).collect();
        match &self.extractor {
            Some(x) => format!("{} ← {}", names.join(" × "), x.name()),
            None => names.join(" × "),
        }
    }

    /// Where this side's annotations and pictures come from (see [`crate::share`]).
    fn source_key(&self) -> crate::share::SourceKey {
        (
            crate::share::identity(self.extractor.as_ref()),
            crate::share::identity(self.images.as_ref()),
        )
    }

    /// The experts' keys, in order: one per expert instance — its name ([`Expert::name`]),
    /// with `#i` (its 1-based position) when several experts share the name. What fusion
    /// rules, `fusion_weights.csv` and the per-expert times of `timing.json` and `loci bench
    /// step` name experts by ([`crate::fusion::expert_keys`]).
    pub fn expert_keys(&self) -> Vec<String> {
        let names: Vec<&str> = self.experts.iter().map(|e| e.name()).collect();
        crate::fusion::expert_keys(&names)
    }

    /// Fills `scratch.cell_ll` for `panorama` (which carries no truth; a simulator gets a
    /// copy with `truth_m`); returns false when no expert was informative, and the
    /// panorama's annotations. The pipeline: extract → score experts → fuse → to cells,
    /// each stage timed here into `times` when given. With `matches`, every expert also
    /// reports the map bundles its annotations matched ([`Expert::observe`], scored once),
    /// sorted best first.
    ///
    /// With `given` annotations the extractor is not asked (a live localizer fed annotations
    /// from elsewhere). Without `truth_m` (a live localizer has none) a run whose
    /// components include a simulator is an error naming it.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn cell_log_likelihood(
        &self,
        panorama: &Panorama,
        given: Option<Vec<Annotation>>,
        truth_m: Option<loci_core::PointM>,
        path_id: usize,
        step: usize,
        scratch: &mut Scratch,
        mut matches: Option<&mut Vec<loci_core::BundleMatch>>,
        mut times: Option<&mut StageTimes>,
        mut share: Option<&mut StepShare>,
    ) -> Result<(bool, Vec<Annotation>), ComponentError> {
        let mut clock = Stopwatch::start();
        // The truth gate: only simulators see the copy with the true position.
        let sighted = match (self.truth.any(), truth_m) {
            (false, _) => None,
            (true, Some(t)) => Some(Panorama {
                true_position_m: Some(t),
                ..panorama.clone()
            }),
            (true, None) => {
                return Err(ComponentError::new(
                    "truth gate",
                    "a simulator (a component that is given the true position) cannot run without ground truth, as a live localizer has none; use real components",
                ));
            }
        };
        let for_component = |sees: bool| match (&sighted, sees) {
            (Some(s), true) => s,
            _ => panorama,
        };
        if given.is_some() {
            // Annotations from elsewhere: nothing computed from them is shared.
            share = None;
        }
        let annotations = self.annotations(
            given,
            for_component(self.truth.extractor),
            share.as_deref_mut(),
        )?;
        let extract_s = clock.lap();
        if let Some(t) = times.as_deref_mut() {
            t.extract_s = extract_s;
            t.experts_s.clear();
            t.weights.clear();
        }
        let informative = self.score_experts(
            &annotations,
            &for_component,
            scratch,
            matches.as_deref_mut(),
            &mut clock,
            times.as_deref_mut().map(|t| &mut t.experts_s),
            share,
        )?;
        if let Some(m) = matches {
            m.sort_by(|x, y| y.score.total_cmp(&x.score));
        }
        if !informative.iter().any(|&x| x) {
            return Ok((false, annotations));
        }
        let step_info = crate::fusion::StepInfo {
            path_id,
            step,
            annotations: annotations.len(),
        };
        // The names are for the rule's keys; without a rule nothing is made per step.
        let names: Vec<&str> = match self.rule {
            Some(_) => self.experts.iter().map(|e| e.name()).collect(),
            None => Vec::new(),
        };
        let experts = crate::fusion::Experts {
            count: self.experts.len(),
            names: &names,
            weights: &self.weights,
            rule: self.rule.as_deref(),
            patches: self.patches,
        };
        let fused = crate::fusion::fuse(
            &experts,
            &step_info,
            &informative,
            &scratch.per_expert,
            &mut scratch.patch_sum,
        )?;
        let fusion_s = clock.lap();
        if let Some(t) = times.as_deref_mut() {
            t.weights.clone_from(&fused.weights);
            t.fusion_s = fusion_s;
        }
        if !fused.used {
            return Ok((false, annotations));
        }
        self.cells
            .max_to_cells(&scratch.patch_sum, &mut scratch.cell_ll)
            .map_err(|e| ComponentError::new("fusion", e.to_string()))?;
        let cells_s = clock.lap();
        if let Some(t) = times {
            t.cells_s = cells_s;
        }
        Ok((true, annotations))
    }

    /// The panorama's annotations: `given`, or the extractor's (from `share` when another
    /// run at this pose already asked the same extractor), or none without an extractor.
    fn annotations(
        &self,
        given: Option<Vec<Annotation>>,
        panorama: &Panorama,
        share: Option<&mut StepShare>,
    ) -> Result<Vec<Annotation>, ComponentError> {
        let Some(x) = &self.extractor else {
            return Ok(given.unwrap_or_default());
        };
        if let Some(a) = given {
            return Ok(a);
        }
        let source = self.source_key();
        match share {
            Some(s) => match s.annotations(source) {
                Some(a) => Ok(a),
                None => {
                    let a = x.extract(panorama)?;
                    s.keep_annotations(source, &a);
                    Ok(a)
                }
            },
            None => x.extract(panorama),
        }
    }

    /// Every expert's patch log-likelihoods into `scratch.per_expert` (expert `i` at
    /// `i·P..(i+1)·P`), checked (patch count; no NaN or +∞, named by the expert); returns
    /// which experts were informative. Each expert's time is pushed to `expert_s`.
    #[allow(clippy::too_many_arguments)]
    fn score_experts<'p>(
        &self,
        annotations: &[Annotation],
        for_component: &dyn Fn(bool) -> &'p Panorama,
        scratch: &mut Scratch,
        mut matches: Option<&mut Vec<loci_core::BundleMatch>>,
        clock: &mut Stopwatch,
        mut expert_s: Option<&mut Vec<f64>>,
        mut share: Option<&mut StepShare>,
    ) -> Result<Vec<bool>, ComponentError> {
        // A run that reports matched bundles scores itself (the share holds no matches).
        if matches.is_some() {
            share = None;
        }
        let source = self.source_key();
        let p = self.patches;
        scratch.per_expert.resize(self.experts.len() * p, 0.0);
        let mut informative = vec![false; self.experts.len()];
        for (i, e) in self.experts.iter().enumerate() {
            if e.patches() != p {
                return Err(ComponentError::new(
                    e.name(),
                    format!(
                        "scores {} patches but the run's patch grid has {p}",
                        e.patches()
                    ),
                ));
            }
            let out = &mut scratch.per_expert[i * p..(i + 1) * p];
            let key = crate::share::identity(Some(e));
            if let Some(shared) = share.as_deref_mut().and_then(|s| s.score(key, source, out)) {
                informative[i] = shared;
                let s = clock.lap();
                if let Some(t) = expert_s.as_deref_mut() {
                    t.push(s);
                }
                continue;
            }
            let obs = Observation {
                panorama: for_component(self.truth.expert(i)),
                annotations,
                history: &scratch.history,
            };
            let evidence = match matches.as_deref_mut() {
                Some(m) => e.observe(&obs, out, m)?,
                None => e.log_likelihood(&obs, out)?,
            };
            // A NaN or +∞ would poison the sum of experts; the expert that produced it is
            // named here, where it is still known.
            if let Some(j) = out.iter().position(|v| v.is_nan() || *v == f32::INFINITY) {
                return Err(ComponentError::new(
                    e.name(),
                    format!(
                        "log-likelihood of patch {j} is {}; an expert must give finite values or -inf",
                        out[j]
                    ),
                ));
            }
            informative[i] = evidence == Evidence::Informative;
            if let Some(sh) = share.as_deref_mut() {
                sh.keep_score(key, source, informative[i], out);
            }
            let s = clock.lap();
            if let Some(t) = expert_s.as_deref_mut() {
                t.push(s);
            }
        }
        Ok(informative)
    }
}

/// Wall time between laps, seconds.
struct Stopwatch(std::time::Instant);

impl Stopwatch {
    fn start() -> Stopwatch {
        Stopwatch(std::time::Instant::now())
    }

    /// Seconds since the last lap (or the start).
    fn lap(&mut self) -> f64 {
        let now = std::time::Instant::now();
        let s = (now - self.0).as_secs_f64();
        self.0 = now;
        s
    }
}
