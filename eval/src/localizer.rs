//! The streaming localizer: one filter and the observation side, driven an observation and an
//! odometry displacement at a time — what a robot (`loci serve`) and the evaluation runner
//! ([`crate::runner`], one per path) both drive, so that a replayed path and a live stream go
//! through the same code.
//!
//! Key decision: the localizer knows nothing of ground truth. The runner passes a pose's
//! true position only so that simulators (the truth gate, [`crate::TruthAccess`]) can be
//! evaluated; a live caller passes none, and a configuration with a simulator then fails on
//! its first observation, naming the gate.

use crate::observers::{Observers, Scratch};
use crate::share::StepShare;
use crate::timing::StepTiming;
use loci_core::{Annotation, BundleMatch, ComponentError, Filter, FilterError, Panorama};
use loci_core::{PointM, VectorM};
use std::ops::Deref;

/// Why an observation or motion update failed.
#[derive(Debug, thiserror::Error)]
pub enum LocalizeError {
    /// A component (extractor, expert, fusion) failed.
    #[error(transparent)]
    Component(#[from] ComponentError),
    /// The filter refused the update.
    #[error(transparent)]
    Filter(#[from] FilterError),
}

/// What one observation did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observed {
    /// Whether any expert was informative (the filter was updated).
    pub informative: bool,
    /// The annotations it was scored on (the extractor's, or the ones given).
    pub annotations: Vec<Annotation>,
}

/// A filter and the observation side (`None`: odometry only). `O` is how the observers are
/// held: borrowed by the runner's workers, shared (`Arc`) by a live session.
pub struct Localizer<O: Deref<Target = Observers>> {
    filter: Box<dyn Filter>,
    observers: Option<O>,
    scratch: Scratch,
    path_id: usize,
    observations: usize,
}

/// The per-call extras of an observation: the true position (for simulators only), the step
/// index the fusion rule sees, where to put the matched bundles and the timings.
#[derive(Default)]
pub struct ObserveExtras<'a> {
    /// The true position, metres, handed to simulators only; `None` when live.
    pub truth_m: Option<PointM>,
    /// The step index the fusion rule is told (default: the number of observations so far).
    pub step: Option<usize>,
    /// Receives the map bundles the annotations matched, best first.
    pub matches: Option<&'a mut Vec<BundleMatch>>,
    /// Receives the stage times and the filter update's time.
    pub timing: Option<&'a mut StepTiming>,
    /// Results of other runs at the same pose to reuse, and to add this run's to
    /// ([`crate::share`]).
    pub share: Option<&'a mut StepShare>,
}

impl<O: Deref<Target = Observers>> Localizer<O> {
    /// A localizer over `cells` cells with `filter` (holding its prior) and `observers`;
    /// `path_id` is what the fusion rule is told.
    pub fn new(
        filter: Box<dyn Filter>,
        observers: Option<O>,
        cells: usize,
        path_id: usize,
    ) -> Localizer<O> {
        let scratch = Scratch::for_run(cells, observers.as_deref());
        Localizer::with_scratch(filter, observers, scratch, path_id)
    }

    /// [`Localizer::new`] with the scratch buffers of an earlier localizer (the runner's
    /// workers reuse theirs from path to path).
    pub(crate) fn with_scratch(
        filter: Box<dyn Filter>,
        observers: Option<O>,
        mut scratch: Scratch,
        path_id: usize,
    ) -> Localizer<O> {
        // A new path: nothing of the last one's panoramas.
        scratch.history.clear();
        Localizer {
            filter,
            observers,
            scratch,
            path_id,
            observations: 0,
        }
    }

    /// The scratch buffers, for the next localizer.
    pub(crate) fn into_scratch(self) -> Scratch {
        self.scratch
    }

    /// The filter (its belief, estimate, mass within a radius).
    pub fn filter(&self) -> &dyn Filter {
        self.filter.as_ref()
    }

    /// The filter, to change (restore a checkpoint's state into it).
    pub fn filter_mut(&mut self) -> &mut dyn Filter {
        self.filter.as_mut()
    }

    /// Sets the observation count (a restored checkpoint's).
    pub fn set_observations(&mut self, observations: usize) {
        self.observations = observations;
    }

    /// Replaces the filter (a reset to another prior); the observation count restarts.
    pub fn replace_filter(&mut self, filter: Box<dyn Filter>) {
        self.filter = filter;
        self.observations = 0;
        self.scratch.history.clear();
    }

    /// The observation side.
    pub fn observers(&self) -> Option<&Observers> {
        self.observers.as_deref()
    }

    /// Observations made so far (informative or not; one that failed is not counted).
    pub fn observations(&self) -> usize {
        self.observations
    }

    /// The last informative observation's log-likelihood per cell (empty without
    /// observers).
    pub fn last_cell_log_likelihood(&self) -> &[f32] {
        &self.scratch.cell_ll
    }

    /// Observes `panorama`: the extractor (when the experts read annotations) unless
    /// `annotations` are given, the experts, fusion, cells, then the filter's update when
    /// an expert was informative. Without observers nothing happens.
    pub fn observe(
        &mut self,
        panorama: &Panorama,
        annotations: Option<Vec<Annotation>>,
        extras: ObserveExtras<'_>,
    ) -> Result<Observed, LocalizeError> {
        let step = extras.step.unwrap_or(self.observations);
        let Some(obs) = self.observers.as_deref() else {
            self.observations += 1;
            return Ok(Observed::default());
        };
        let ObserveExtras {
            truth_m,
            matches,
            mut timing,
            share,
            ..
        } = extras;
        let (informative, annotations) = obs.cell_log_likelihood(
            panorama,
            annotations,
            truth_m,
            self.path_id,
            step,
            &mut self.scratch,
            matches,
            timing.as_deref_mut().map(|t| &mut t.stages),
            share,
        )?;
        if informative {
            let t = std::time::Instant::now();
            self.filter.update(&self.scratch.cell_ll)?;
            if let Some(tm) = timing {
                tm.filter_update_s = t.elapsed().as_secs_f64();
            }
        }
        // Counted once it is done: a failed observation (an expert's error) is not one.
        self.observations += 1;
        self.scratch.history.insert(
            0,
            loci_core::PastPanorama {
                metres_ago: 0.0,
                annotations: annotations.clone(),
            },
        );
        Ok(Observed {
            informative,
            annotations,
        })
    }

    /// The motion update by `odometry_m` (metres, east/north in the map frame). The past
    /// panoramas age by its length; those more than [`loci_core::HISTORY_M`] behind go.
    pub fn predict(&mut self, odometry_m: VectorM) -> Result<(), FilterError> {
        self.filter.predict(odometry_m)?;
        let d = odometry_m.norm();
        if d.is_finite() {
            for p in &mut self.scratch.history {
                p.metres_ago += d;
            }
        }
        self.scratch
            .history
            .retain(|p| p.metres_ago <= loci_core::HISTORY_M);
        Ok(())
    }
}
