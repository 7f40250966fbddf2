//! Errors of sweep planning, task bookkeeping and Slurm calls.

use std::path::PathBuf;

/// Errors of the sweep folder and of Slurm commands.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A file or folder could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A sweep file is malformed.
    #[error("{}: {message}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The folder was planned for other experiments.
    #[error("{} was planned for other experiments: {differences}; plan into a new folder (or remove this one)", path.display())]
    PlannedDifferently {
        /// The sweep folder.
        path: PathBuf,
        /// What differs.
        differences: String,
    },
    /// The manifest was written by another version of the framework.
    #[error("{}: planned by loci {planned} (format version {format_version}), this is loci {this}; re-plan the sweep with this version into a new folder", path.display())]
    OtherVersion {
        /// The manifest.
        path: PathBuf,
        /// The version that planned it.
        planned: String,
        /// Its manifest format version.
        format_version: u32,
        /// This binary's version.
        this: String,
    },
    /// A task index outside the manifest.
    #[error("task index {index} is out of range: {} has {count} tasks (0..={})", path.display(), count.saturating_sub(1))]
    IndexOutOfRange {
        /// The manifest.
        path: PathBuf,
        /// The index asked for.
        index: usize,
        /// How many tasks there are.
        count: usize,
    },
    /// A bad planning request.
    #[error("{0}")]
    BadPlan(String),
    /// A Slurm command could not be started.
    #[error(
        "cannot run `{command}`: {source} (is Slurm installed and on PATH? `loci sweep submit --local` runs the tasks without it)"
    )]
    SlurmMissing {
        /// The command.
        command: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A Slurm command failed.
    #[error("`{command}` failed ({status}): {stderr}")]
    SlurmFailed {
        /// The command line.
        command: String,
        /// Its exit status.
        status: String,
        /// What it printed on stderr.
        stderr: String,
    },
}

pub(crate) fn io(path: &std::path::Path) -> impl Fn(std::io::Error) -> SweepError + '_ {
    move |source| SweepError::Io {
        path: path.to_owned(),
        source,
    }
}
