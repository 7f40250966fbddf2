//! What runs that observe the same poses share within one step (the demo's methods, an
//! experiment set run together): an extractor's annotations and an expert's patch
//! log-likelihoods, computed by the first run that needs them and copied for the others.
//!
//! Key decision: **sharing is by component identity, within one step.** Runs share a
//! component only when they hold the same instance (`Arc` pointer; `loci_run` builds one
//! instance per distinct resolved configuration), and an expert's answer is shared only
//! between runs whose annotations came from the same extractor instance and whose pictures
//! came from the same picture list. Components are deterministic functions of what they are
//! given (the panorama, its annotations, the truth for simulators — the same for every run at
//! one pose), so every run sees exactly the numbers it would have computed alone; nothing is
//! kept past the step, so memory does not grow with path length.

use loci_core::Annotation;

/// Identity of a shared object: the address of what an `Arc` points to (0: none).
pub(crate) fn identity<T: ?Sized>(x: Option<&std::sync::Arc<T>>) -> usize {
    x.map_or(0, |a| std::sync::Arc::as_ptr(a).cast::<()>() as usize)
}

/// Where an observation's annotations and pictures come from: (extractor, picture list).
pub(crate) type SourceKey = (usize, usize);

struct Score {
    expert: usize,
    source: SourceKey,
    informative: bool,
    patch_ll: Vec<f32>,
}

/// One step's shared results. [`StepShare::clear`] it before each step; buffers are kept.
#[derive(Default)]
pub struct StepShare {
    annotations: Vec<(SourceKey, Vec<Annotation>)>,
    scores: Vec<Score>,
    spare: Vec<Vec<f32>>,
    /// Results handed out from the share instead of computed (for tests and timing).
    pub(crate) reused: usize,
}

impl StepShare {
    /// Forgets the last step's results (keeping their buffers).
    pub fn clear(&mut self) {
        self.annotations.clear();
        for s in self.scores.drain(..) {
            self.spare.push(s.patch_ll);
        }
    }

    /// Results reused so far instead of computed.
    pub fn reused(&self) -> usize {
        self.reused
    }

    pub(crate) fn annotations(&mut self, source: SourceKey) -> Option<Vec<Annotation>> {
        let found = self
            .annotations
            .iter()
            .find(|(k, _)| *k == source)
            .map(|(_, a)| a.clone());
        self.reused += usize::from(found.is_some());
        found
    }

    pub(crate) fn keep_annotations(&mut self, source: SourceKey, annotations: &[Annotation]) {
        self.annotations.push((source, annotations.to_vec()));
    }

    /// Copies the stored answer of `expert` for `source` into `out`; its evidence.
    pub(crate) fn score(
        &mut self,
        expert: usize,
        source: SourceKey,
        out: &mut [f32],
    ) -> Option<bool> {
        let s = self
            .scores
            .iter()
            .find(|s| s.expert == expert && s.source == source && s.patch_ll.len() == out.len())?;
        out.copy_from_slice(&s.patch_ll);
        self.reused += 1;
        Some(s.informative)
    }

    pub(crate) fn keep_score(
        &mut self,
        expert: usize,
        source: SourceKey,
        informative: bool,
        patch_ll: &[f32],
    ) {
        let mut buf = self.spare.pop().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(patch_ll);
        self.scores.push(Score {
            expert,
            source,
            informative,
            patch_ll: buf,
        });
    }
}
