//! The evaluation loop: for every path, per step — observation update, record metrics,
//! then motion (loci-facts.md, "Evaluation") — in parallel over paths.

use crate::error::EvalError;
use crate::metrics::{PathMetrics, RADII_M, StepRecord};
use crate::paths::{EvalPath, PathSet};
use loci_core::{
    Annotation, CellPatchMap, ComponentError, Evidence, Expert, Extractor, Filter, FilterError,
    Observation, Panorama,
};
use rayon::prelude::*;
use std::sync::Arc;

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
}

/// Scratch buffers of one worker, sized once.
struct Scratch {
    patch_sum: Vec<f32>,
    patch_one: Vec<f32>,
    cell_ll: Vec<f32>,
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

    /// Fills `scratch.cell_ll` for `panorama`; returns false when no expert was informative.
    fn cell_log_likelihood(
        &self,
        panorama: &Panorama,
        scratch: &mut Scratch,
    ) -> Result<bool, ComponentError> {
        let annotations: Vec<Annotation> = match &self.extractor {
            Some(x) => x.extract(panorama)?,
            None => Vec::new(),
        };
        let obs = Observation {
            panorama,
            annotations: &annotations,
        };
        scratch.patch_sum.fill(0.0);
        let mut informative = false;
        for e in &self.experts {
            if e.patches() != self.patches {
                return Err(ComponentError::new(
                    e.name(),
                    format!(
                        "scores {} patches but the run's patch grid has {}",
                        e.patches(),
                        self.patches
                    ),
                ));
            }
            if e.log_likelihood(&obs, &mut scratch.patch_one)? == Evidence::Informative {
                informative = true;
                for (s, v) in scratch.patch_sum.iter_mut().zip(&scratch.patch_one) {
                    *s += v;
                }
            }
        }
        if !informative {
            return Ok(false);
        }
        self.cells
            .max_to_cells(&scratch.patch_sum, &mut scratch.cell_ll)
            .map_err(|e| ComponentError::new("fusion", e.to_string()))?;
        Ok(true)
    }
}

/// Builds the filter for one path (its prior may depend on the path, e.g. a Gaussian at
/// the start pose).
pub type FilterFactory<'a> = dyn Fn(&EvalPath) -> Result<Box<dyn Filter>, FilterError> + Sync + 'a;

/// Runs one path.
fn run_path(
    path: &EvalPath,
    make_filter: &FilterFactory<'_>,
    observers: Option<&Observers>,
    scratch: &mut Scratch,
) -> Result<PathMetrics, EvalError> {
    let n = path.positions_m.len();
    let fail = |step: usize| {
        move |source| EvalError::Filter {
            path_id: path.id,
            step,
            source,
        }
    };
    let mut filter = make_filter(path).map_err(fail(0))?;
    let mut records = Vec::with_capacity(n);
    let mut distance_m = 0.0;
    for k in 0..n {
        let truth = path.position(k);
        let mut observed = false;
        if let Some(obs) = observers {
            let ll = path.latlon_deg[k];
            let pano = Panorama {
                id: path.panorama_id(k),
                image_path: None,
                recorded_position: Some(loci_core::LatLon::new(ll[0], ll[1])),
                true_position_m: Some(truth),
            };
            observed =
                obs.cell_log_likelihood(&pano, scratch)
                    .map_err(|source| EvalError::Component {
                        path_id: path.id,
                        step: k,
                        source,
                    })?;
            if observed {
                filter.update(&scratch.cell_ll).map_err(fail(k))?;
            }
        }
        let est = filter.estimate();
        records.push(StepRecord {
            step: k,
            distance_m,
            mass_within: RADII_M.map(|r| filter.mass_within(truth, r)),
            error_mean_m: (est.mean_m - truth).norm(),
            error_mode_m: (est.mode_m - truth).norm(),
            observed,
        });
        if k + 1 < n {
            filter.predict(path.odometry(k)).map_err(fail(k))?;
            distance_m += path.step_length_m(k);
        }
    }
    let lengths: Vec<f64> = (0..n.saturating_sub(1))
        .map(|k| path.step_length_m(k))
        .collect();
    Ok(PathMetrics::from_records(path.id, records, &lengths))
}

/// Runs every path of `set` in parallel and returns the metrics in path order.
/// `progress` is called once per finished path. The first failing path aborts the run.
pub fn run_paths(
    set: &PathSet,
    cells: usize,
    make_filter: &FilterFactory<'_>,
    observers: Option<&Observers>,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<PathMetrics>, EvalError> {
    let patches = observers.map_or(0, |o| o.patches);
    set.paths
        .par_iter()
        .map_init(
            || Scratch {
                patch_sum: vec![0.0; patches],
                patch_one: vec![0.0; patches],
                cell_ll: vec![0.0; if observers.is_some() { cells } else { 0 }],
            },
            |scratch, path| {
                let r = run_path(path, make_filter, observers, scratch);
                progress();
                r
            },
        )
        .collect()
}
