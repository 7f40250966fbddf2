//! # loci-serve
//!
//! Live localization for a robot: a [`session::Template`] built once from an experiment
//! configuration — the same registry, experts, extractor, matcher, filter and plugins as
//! `loci run` — and a [`session::Session`] per client that takes observations (annotations,
//! or a picture for the configured extractor) and odometry one message at a time and answers
//! with an [`estimate::LiveEstimate`]: mean and mode in map metres and lat/lon, covariance,
//! mass within 25/50/100 m, entropy, and `converged`/`lost` flags with documented rules.
//! [`stream`] carries the JSON-lines protocol ([`protocol`]) over stdio or TCP;
//! [`checkpoint`] saves and restores a session exactly.
//!
//! Key decision: **a session is the evaluation runner's localizer without the truth.** Both
//! drive [`loci_eval::Localizer`], so feeding one path's annotations and odometry through a
//! session gives the estimates `loci run` writes to `steps.csv`, bit for bit (tested); and a
//! configuration whose components need the true position (simulators) is refused up front.

pub mod checkpoint;
pub mod estimate;
pub mod protocol;
pub mod session;
pub mod stream;

pub use session::{Limits, Session, Template};
pub use stream::{CheckpointPolicy, serve_lines, serve_tcp};

/// What can go wrong serving.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A message that breaks the protocol (named field and rule).
    #[error("{0}")]
    Message(String),
    /// A configuration a live session cannot run.
    #[error("{0}")]
    Config(String),
    /// Building the components failed.
    #[error(transparent)]
    Registry(#[from] loci_registry::RegistryError),
    /// Building the observation side failed.
    #[error(transparent)]
    Run(#[from] loci_run::RunError),
    /// An observation or motion update failed.
    #[error(transparent)]
    Localize(#[from] loci_eval::LocalizeError),
    /// The filter refused.
    #[error(transparent)]
    Filter(#[from] loci_core::FilterError),
    /// A checkpoint could not be written or restored.
    #[error("checkpoint {}: {message}", path.display())]
    Checkpoint {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Reading or writing the stream.
    #[error("{0}")]
    Io(String),
}
