//! Where a step's wall time goes: the stage table every timing output is written from.
//!
//! Invariant: [`STAGES`] is the one list of stage names. `timings.csv`'s columns, the means of
//! `timing.json` ([`crate::metrics::RunDigest::mean_stage_seconds`]) and `loci bench step`'s stages are
//! all made from it, in its order; only `experts` expands to one `expert:<name>` entry per
//! expert where a name per expert is wanted.

/// The stages of one step, in the order of every timing output: the extractor, the experts
/// (summed in `timings.csv`, one entry per expert elsewhere), the fusion of the experts, the
/// patch → cell maximum, the filter's observation update, the metrics, the step logger, the
/// filter's motion update and the whole step.
pub const STAGES: [&str; 9] = [
    "extract",
    "experts",
    "fusion",
    "cells",
    "filter_update",
    "metrics",
    "logging",
    "filter_predict",
    "step",
];

/// Where one observation's time went, seconds (`timings.csv`, `loci bench step`), and the
/// fusion weights it used.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// The extractor.
    pub extract_s: f64,
    /// Each expert's log-likelihood, in expert order (named by
    /// [`crate::Observers::expert_keys`]; no string is made per step).
    pub experts_s: Vec<f64>,
    /// The weighted sum of the experts (and the fusion rule, when there is one).
    pub fusion_s: f64,
    /// Patch → cell maximum.
    pub cells_s: f64,
    /// The weight each expert got in the fusion (the configured weights, or what the fusion
    /// rule returned), in expert order; empty when no expert was informative.
    pub weights: Vec<f32>,
}

/// Where one step's wall time went, seconds (a run's `timings.csv`): the observation's
/// stages, then the filter's update, the metrics, the step logger and the motion update.
/// Wall times differ from run to run, so they are kept out of `steps.csv`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepTiming {
    /// Extractor, each expert (a matcher runs inside its expert: MSM's time includes the
    /// matching), fusion, patch → cell maximum; all zero without observations.
    pub stages: StageTimes,
    /// The filter's observation update.
    pub filter_update_s: f64,
    /// The estimate and the mass within each radius.
    pub metrics_s: f64,
    /// The step logger (Rerun), when there is one.
    pub logging_s: f64,
    /// The filter's motion update (odometry) to the next pose; zero at the last pose.
    pub filter_predict_s: f64,
    /// The whole step.
    pub step_s: f64,
}

impl StepTiming {
    /// Seconds per stage of [`STAGES`], in its order (`experts` is the sum over the experts).
    pub fn seconds(&self) -> [f64; STAGES.len()] {
        [
            self.stages.extract_s,
            self.stages.experts_s.iter().sum(),
            self.stages.fusion_s,
            self.stages.cells_s,
            self.filter_update_s,
            self.metrics_s,
            self.logging_s,
            self.filter_predict_s,
            self.step_s,
        ]
    }

    /// Adds `other`'s seconds to these, stage by stage and expert by expert (an expert
    /// missing on one side counts as zero; the fusion weights are not added).
    pub fn add(&mut self, other: &StepTiming) {
        let (a, b) = (&mut self.stages, &other.stages);
        a.extract_s += b.extract_s;
        if a.experts_s.len() < b.experts_s.len() {
            a.experts_s.resize(b.experts_s.len(), 0.0);
        }
        for (acc, v) in a.experts_s.iter_mut().zip(&b.experts_s) {
            *acc += v;
        }
        a.fusion_s += b.fusion_s;
        a.cells_s += b.cells_s;
        self.filter_update_s += other.filter_update_s;
        self.metrics_s += other.metrics_s;
        self.logging_s += other.logging_s;
        self.filter_predict_s += other.filter_predict_s;
        self.step_s += other.step_s;
    }

    /// Divides every stage's seconds by `count` (a mean from a sum).
    pub fn divide(&mut self, count: f64) {
        let s = &mut self.stages;
        s.extract_s /= count;
        s.experts_s.iter_mut().for_each(|v| *v /= count);
        s.fusion_s /= count;
        s.cells_s /= count;
        self.filter_update_s /= count;
        self.metrics_s /= count;
        self.logging_s /= count;
        self.filter_predict_s /= count;
        self.step_s /= count;
    }

    /// Seconds per stage by name, in the order of [`STAGES`], with `experts` expanded to
    /// `expert:<name>` per expert (`expert_keys` in expert order; the number `i + 1` for an
    /// expert without a name).
    pub fn named_seconds(&self, expert_keys: &[String]) -> Vec<(String, f64)> {
        let mut out = Vec::with_capacity(STAGES.len() + self.stages.experts_s.len());
        for (stage, s) in STAGES.iter().zip(self.seconds()) {
            if *stage == "experts" {
                out.extend(self.stages.experts_s.iter().enumerate().map(|(i, v)| {
                    let name = expert_keys
                        .get(i)
                        .cloned()
                        .unwrap_or_else(|| (i + 1).to_string());
                    (format!("expert:{name}"), *v)
                }));
            } else {
                out.push(((*stage).to_owned(), s));
            }
        }
        out
    }
}

/// `timings.csv`'s header: `path_id,step`, then `<stage>_s` for every stage of [`STAGES`].
pub fn timings_header() -> String {
    let mut h = String::from("path_id,step");
    for s in STAGES {
        h.push(',');
        h.push_str(s);
        h.push_str("_s");
    }
    h
}
