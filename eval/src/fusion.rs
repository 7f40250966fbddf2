//! The product of experts for one step: each expert's patch log-likelihoods weighted and
//! summed, `Σ_e w_e · ll_e`, with the weights configured or decided per step by a
//! [`FusionRule`] from per-expert summaries; and the one key per expert instance that rules,
//! `fusion_weights.csv` and timings name experts by.

use loci_core::ComponentError;

/// What a fusion rule sees of one expert at one step.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ExpertSummary {
    /// The expert's key ([`expert_keys`]): its name, `#i` when several share it.
    pub name: String,
    /// Whether the expert had anything to say.
    pub informative: bool,
    /// Largest patch log-likelihood (−∞ when none is finite).
    pub max_ll: f32,
    /// Mean of the finite patch log-likelihoods (0 when none).
    pub mean_ll: f32,
}

/// What a fusion rule sees of one step.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StepContext {
    /// Path id.
    pub path_id: usize,
    /// Step index on the path.
    pub step: usize,
    /// Annotations the extractor returned.
    pub annotations: usize,
    /// One summary per expert, in `experts` order.
    pub experts: Vec<ExpertSummary>,
}

/// Decides the product-of-experts weights per step (e.g. a Lua function).
pub trait FusionRule: Send + Sync + std::fmt::Debug {
    /// One weight per expert (≥ 0, finite), in `ctx.experts` order.
    fn weights(&self, ctx: &StepContext) -> Result<Vec<f32>, String>;
}

/// One key per expert instance, in order: its name, with `#i` (its 1-based position among
/// the experts) when several experts share the name — `["msm", "road-prior"]`, or
/// `["msm#1", "msm#2"]` for two MSM experts, so that a rule can weight them apart.
pub fn expert_keys(names: &[&str]) -> Vec<String> {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            if names.iter().filter(|m| *m == n).count() > 1 {
                format!("{n}#{}", i + 1)
            } else {
                (*n).to_owned()
            }
        })
        .collect()
}

/// Where in a run a step is (what a fusion rule is told besides the experts).
pub(crate) struct StepInfo {
    pub(crate) path_id: usize,
    pub(crate) step: usize,
    pub(crate) annotations: usize,
}

/// The fused step: the weight each expert got, and whether any informative expert had a
/// weight above zero (else the step is unobserved).
pub(crate) struct Fused {
    pub(crate) weights: Vec<f32>,
    pub(crate) used: bool,
}

/// The experts of a fusion: how many, their names in order (needed, and given, only with a
/// rule), configured weights (missing: 1), the rule, if any, and the number of patches each
/// scores.
pub(crate) struct Experts<'a> {
    pub(crate) count: usize,
    pub(crate) names: &'a [&'a str],
    pub(crate) weights: &'a [f32],
    pub(crate) rule: Option<&'a dyn FusionRule>,
    pub(crate) patches: usize,
}

/// Writes `Σ_e w_e · ll_e` over the informative experts into `patch_sum`, `per_expert`
/// holding expert `e`'s patch log-likelihoods at `e·P..(e+1)·P`. The weights are the
/// configured ones (missing: 1), or the rule's answer, checked (one per expert, finite,
/// ≥ 0).
pub(crate) fn fuse(
    experts: &Experts<'_>,
    at: &StepInfo,
    informative: &[bool],
    per_expert: &[f32],
    patch_sum: &mut [f32],
) -> Result<Fused, ComponentError> {
    let n = experts.count;
    let p = experts.patches;
    let mut weights: Vec<f32> = (0..n)
        .map(|i| experts.weights.get(i).copied().unwrap_or(1.0))
        .collect();
    if let Some(rule) = experts.rule {
        let keys = expert_keys(experts.names);
        let ctx = StepContext {
            path_id: at.path_id,
            step: at.step,
            annotations: at.annotations,
            experts: keys
                .into_iter()
                .enumerate()
                .map(|(i, key)| summary(key, informative[i], &per_expert[i * p..(i + 1) * p]))
                .collect(),
        };
        weights = rule
            .weights(&ctx)
            .map_err(|m| ComponentError::new("fusion rule", m))?;
        if weights.len() != n || weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(ComponentError::new(
                "fusion rule",
                format!(
                    "returned weights {weights:?} for {n} experts; each must be finite and >= 0"
                ),
            ));
        }
    }
    patch_sum.fill(0.0);
    let mut used = false;
    for (i, &w) in weights.iter().enumerate() {
        if !informative[i] || w == 0.0 {
            continue;
        }
        used = true;
        let ll = &per_expert[i * p..(i + 1) * p];
        if w == 1.0 {
            for (s, v) in patch_sum.iter_mut().zip(ll) {
                *s += v;
            }
        } else {
            for (s, v) in patch_sum.iter_mut().zip(ll) {
                // −∞ stays −∞ for any w > 0.
                *s += w * v;
            }
        }
    }
    Ok(Fused { weights, used })
}

/// An expert's summary for a rule: its largest and mean finite patch log-likelihood.
fn summary(name: String, informative: bool, ll: &[f32]) -> ExpertSummary {
    let (mut max, mut sum, mut n) = (f32::NEG_INFINITY, 0.0f64, 0usize);
    for &v in ll {
        if v.is_finite() {
            max = max.max(v);
            sum += f64::from(v);
            n += 1;
        }
    }
    ExpertSummary {
        name,
        informative,
        max_ll: max,
        mean_ll: if n > 0 { (sum / n as f64) as f32 } else { 0.0 },
    }
}

#[cfg(test)]
mod tests {
    use super::expert_keys;

    #[test]
    fn an_expert_key_is_its_name_with_its_position_when_repeated() {
        assert_eq!(expert_keys(&["msm", "road-prior"]), ["msm", "road-prior"]);
        assert_eq!(
            expert_keys(&["msm", "wag", "msm"]),
            ["msm#1", "wag", "msm#3"]
        );
        assert!(expert_keys(&[]).is_empty());
    }
}
