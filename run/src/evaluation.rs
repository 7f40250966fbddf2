//! The truth gate of a run: which components are simulators and were handed the ground
//! truth, and `summary.json`'s `evaluation` block that says so.

use crate::RunError;
use crate::error::invalid;
use loci_config::ExperimentConfig;
use loci_eval::PathSet;
use loci_registry::Registry;
use serde::{Deserialize, Serialize};

/// `summary.json`'s `evaluation`: where the observations came from and which components
/// were handed ground truth, so that no reader takes a simulation for a measurement.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// `simulated` when every observation comes from simulators (a simulator expert, or an
    /// expert reading a simulator's annotations), `real` when none does, `none` for an
    /// odometry-only run (no observation at all: nothing to call real or simulated — its
    /// odometry is whatever the paths carry), `mixed` otherwise.
    pub observations: String,
    /// The components that received the ground truth: simulators (`extractor:simulated`,
    /// `experts[1]:wag-sim`) and a filter given the true start (`filter:histogram (start
    /// pose)`). Empty for a run of real observations from a uniform prior.
    pub truth_seen_by: Vec<String>,
    /// Each observation source and whether it is simulated, e.g. `experts[2]:msm ←
    /// extractor:replay (real)`.
    pub sources: Vec<String>,
    /// How the paths were made (the path file's `generator`: `random-walk`, or
    /// `trajectory:<file>` for windows of a recorded trajectory).
    pub paths: String,
}

impl Evaluation {
    /// The evaluation block of a resolved configuration run on paths from `generator`;
    /// `replayed_simulation`: its extractor replays a simulator's annotations
    /// ([`loci_core::Extractor::replays_simulation`]).
    pub fn of(
        config: &ExperimentConfig,
        registry: &Registry,
        generator: &str,
        replayed_simulation: bool,
    ) -> Result<Self, RunError> {
        let truth = truth_access(config, registry)?;
        let mut truth_seen_by = Vec::new();
        let extractor = config
            .extractor
            .as_ref()
            .filter(|_| registry.needs_annotations(config));
        if let Some(x) = extractor
            && truth.extractor
        {
            truth_seen_by.push(format!("extractor:{}", x.type_name));
        }
        let mut sources = Vec::new();
        let mut simulated = 0usize;
        for (i, e) in config.experts.iter().enumerate() {
            let at = format!("experts[{}]:{}", i + 1, e.type_name);
            let sim = truth.experts.get(i).copied().unwrap_or(false);
            if sim {
                truth_seen_by.push(at.clone());
            }
            let entry = registry
                .get(loci_plugin::abi::Kind::Expert, &e.type_name)
                .ok();
            let reads = entry.is_some_and(|x| x.needs_annotations);
            // An expert the host program registered (a Python function) is code outside
            // LOCI-rs: the truth gate cannot see what else it reads.
            let host = match entry.map(|x| &x.origin) {
                Some(loci_registry::Origin::Host(by)) => {
                    format!("; {by}, code outside LOCI-rs")
                }
                _ => String::new(),
            };
            let from = match (reads, extractor) {
                (true, Some(x)) if replayed_simulation => {
                    format!(" ← extractor:{} of a simulation", x.type_name)
                }
                (true, Some(x)) => format!(" ← extractor:{}", x.type_name),
                _ => String::new(),
            };
            let is_sim = sim || (reads && (truth.extractor || replayed_simulation));
            simulated += usize::from(is_sim);
            sources.push(format!(
                "{at}{from} ({}{host})",
                if is_sim { "simulated" } else { "real" }
            ));
        }
        if loci_registry::start_pose_wanted(&config.filter) {
            truth_seen_by.push(format!("filter:{} (start pose)", config.filter.type_name));
        }
        let observations = if config.experts.is_empty() {
            "none"
        } else if simulated == 0 {
            "real"
        } else if simulated == config.experts.len() {
            "simulated"
        } else {
            "mixed"
        };
        Ok(Evaluation {
            observations: observations.into(),
            truth_seen_by,
            sources,
            paths: generator.to_owned(),
        })
    }
}

/// Which observation components of a resolved configuration are simulators (the truth gate).
pub fn truth_access(
    config: &ExperimentConfig,
    registry: &Registry,
) -> Result<loci_eval::TruthAccess, RunError> {
    use loci_plugin::abi::Kind;
    let extractor = match &config.extractor {
        Some(x) if registry.needs_annotations(config) => {
            registry.is_simulator(Kind::Extractor, x)?
        }
        _ => false,
    };
    let experts = config
        .experts
        .iter()
        .map(|e| registry.is_simulator(Kind::Expert, &e.component()))
        .collect::<Result<Vec<bool>, _>>()?;
    Ok(loci_eval::TruthAccess { extractor, experts })
}

/// Refuses simulators on recorded paths (trajectory windows) unless the configuration
/// allows them: there a simulator would observe the recorded track, not the panoramas.
pub(crate) fn check_simulators_on_recorded(
    config: &ExperimentConfig,
    evaluation: &Evaluation,
    set: &PathSet,
) -> Result<(), RunError> {
    let simulators: Vec<&String> = evaluation
        .truth_seen_by
        .iter()
        .filter(|c| !c.starts_with("filter:"))
        .collect();
    if set.is_recorded() && !simulators.is_empty() && !config.allow_simulated_on_recorded {
        return Err(invalid(format!(
            "{} holds windows of a recorded trajectory ({}), but {} {} a simulator that observes the ground truth — here the recorded track — instead of the panoramas; use a real extractor and experts (e.g. --extractor replay, --observations wag), or pass --allow-simulated-on-recorded (Lua/JSON `allow_simulated_on_recorded = true`) to run it anyway",
            config.paths.display(),
            set.generator,
            simulators
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            if simulators.len() == 1 { "is" } else { "are" }
        )));
    }
    Ok(())
}
