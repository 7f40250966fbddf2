//! # loci-extractor-replay
//!
//! An [`Extractor`] that answers from an annotation file ([`loci_core::annotations`]): the
//! annotations stored for the panorama's id. This is how VLM extractions, made once and
//! paid for once, are evaluated any number of times.

use loci_core::{Annotation, AnnotationSet, ComponentError, Extractor, Panorama};
use std::path::{Path, PathBuf};

/// Registry name of the replay extractor.
pub const NAME: &str = loci_config::names::REPLAY;

pub mod options;

pub use options::ReplayOptions;

/// What to do with a panorama the file does not mention (configurations write `error`,
/// `empty`).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum Missing {
    /// An error naming the panorama and the file (default: a silent gap would turn the run
    /// into odometry only without anyone noticing).
    #[default]
    Error,
    /// No annotations.
    Empty,
}

/// The replay extractor.
pub struct ReplayExtractor {
    set: AnnotationSet,
    path: PathBuf,
    missing: Missing,
}

impl ReplayExtractor {
    /// Reads `path`; annotations without vocabulary tags are dropped (see
    /// [`ReplayExtractor::dropped_empty`]).
    pub fn from_file(path: &Path, missing: Missing) -> Result<ReplayExtractor, ComponentError> {
        let set =
            AnnotationSet::read(path).map_err(|e| ComponentError::new(NAME, e.to_string()))?;
        Ok(ReplayExtractor {
            set,
            path: path.to_owned(),
            missing,
        })
    }

    /// Number of panoramas with annotations.
    pub fn panoramas(&self) -> usize {
        self.set.by_panorama.len()
    }

    /// Annotations dropped on reading for having no vocabulary tag.
    pub fn dropped_empty(&self) -> usize {
        self.set.dropped_empty
    }

    /// Records the VLM simulator wrote (`loci simulate`), of [`ReplayExtractor::records`].
    pub fn simulated_records(&self) -> usize {
        self.set.simulated_records()
    }

    /// Records read.
    pub fn records(&self) -> usize {
        self.set.records
    }
}

impl Extractor for ReplayExtractor {
    fn name(&self) -> &str {
        NAME
    }

    /// Any record written by the VLM simulator makes the replay a simulation.
    fn replays_simulation(&self) -> bool {
        self.simulated_records() > 0
    }

    fn extract(&self, panorama: &Panorama) -> Result<Vec<Annotation>, ComponentError> {
        match self.set.by_panorama.get(&panorama.id) {
            Some(a) => Ok(a.clone()),
            None if self.missing == Missing::Empty || self.set.failed.contains(&panorama.id) => {
                Ok(Vec::new())
            }
            None => Err(ComponentError::new(
                NAME,
                format!(
                    "{}: no record for panorama {:?} (use missing = empty to treat it as unannotated)",
                    self.path.display(),
                    panorama.id
                ),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replays_by_id_and_reports_missing_panoramas() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("ann.jsonl");
        std::fs::write(
            &f,
            "{\"panorama_id\":\"a\",\"annotations\":[{\"tags\":{\"shop\":\"kiosk\",\"name\":\"R-kioski\"}}]}\n{\"panorama_id\":\"b\",\"status\":\"failed\"}\n",
        )
        .unwrap();
        let r = ReplayExtractor::from_file(&f, Missing::Error).unwrap();
        let p = |id: &str| Panorama {
            id: id.into(),
            ..Default::default()
        };
        assert_eq!(
            r.extract(&p("a")).unwrap()[0].tags.get("name"),
            Some("R-kioski")
        );
        assert!(r.extract(&p("b")).unwrap().is_empty());
        let err = r.extract(&p("zzz")).unwrap_err().to_string();
        assert!(err.contains("ann.jsonl") && err.contains("zzz"), "{err}");
        let r = ReplayExtractor::from_file(&f, Missing::Empty).unwrap();
        assert!(r.extract(&p("zzz")).unwrap().is_empty());
    }
}
