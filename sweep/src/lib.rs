//! Evaluation sweeps: many experiments × many paths, cut into tasks that Slurm (or this
//! machine) runs, and merged back into one result per experiment.
//!
//! **Key design decision: the sweep folder is the only state, and Slurm is the only
//! scheduler.** This crate plans tasks, names their files and reads their states; it never
//! queues, retries or balances anything itself — `sbatch` job arrays do that on a cluster,
//! and `loci sweep submit --local` only runs the same task command as child processes. Every
//! change of a task's state is one `rename(2)` inside the sweep folder (a partial folder
//! becomes the finished one only after its completion marker is written), so a task killed
//! at any instant leaves either its complete outputs or a partial folder that the next run
//! removes; a shared filesystem with atomic renames (NFS, Lustre, GPFS) is all a cluster
//! needs.
//!
//! Layout of a sweep folder `SWEEP/`:
//!
//! ```text
//! SWEEP/manifest.json                 the plan (format `loci-sweep-manifest`, version 1)
//! SWEEP/experiments/<id>.json         each experiment's resolved configuration
//! SWEEP/tasks/<id>/<start>-<end>/     a finished task (paths start..end, end exclusive):
//!                                     paths.csv, steps.csv, summary.json, timing.json,
//!                                     mass_within.svg and the marker DONE.json (last)
//! SWEEP/tasks/<id>/.<start>-<end>.partial-<host>-<pid>/   a task being run (or killed)
//! SWEEP/tasks/<id>/.<start>-<end>.failed.json             the last failure of a task
//! SWEEP/slurm.sbatch, SWEEP/jobs.json  the job array script and every submission
//! SWEEP/logs/                          one log per task and attempt
//! ```
//!
//! Must never: run an experiment, know a component, or decide how a task is computed — the
//! binary runs tasks; this crate only says which, where, and in what state.

pub mod error;
pub mod manifest;
pub mod slurm;
pub mod state;

pub use error::SweepError;
pub use manifest::{ExperimentEntry, Manifest, PlannedExperiment, TaskEntry};
pub use state::{DoneMarker, TaskState, TaskStatus};

#[cfg(test)]
mod tests;
