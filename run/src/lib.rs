//! # loci-run
//!
//! One run of a resolved experiment configuration: everything it builds before its first
//! path (grids, filter, experts, extractor, fusion rule, pictures — [`mod@prepare`]), the truth
//! gate and `summary.json`'s `evaluation` block ([`evaluation`]), running the paths
//! ([`mod@execute`]) and publishing its files ([`outputs`]).
//!
//! Key design decision: **front ends only make configurations.** Flags, Lua scripts, JSON
//! files, the demo and sweep tasks each produce an [`loci_config::ExperimentConfig`] and hand
//! it here; nothing in this crate reads a flag. The provenance block is made by the caller
//! (the binary knows the commit it was built from) and passed in.

pub mod error;
pub mod evaluation;
pub mod execute;
pub mod fusion;
pub mod memory;
pub mod outputs;
pub mod prepare;
pub mod progress;

pub use error::RunError;
pub use evaluation::{Evaluation, truth_access};
pub use execute::{RunItem, RunOrigin, RunOutput, execute, execute_together, fmt_ci};
pub use outputs::{
    PartialNote, RunFacts, Tasks, label_from, method_label, publish_run_outputs, stage_run_files,
    write_run_outputs,
};
pub use prepare::{Prepared, build_observers, prepare};
