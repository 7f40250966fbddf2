//! `loci sweep status`.

use super::LOCI_VERSION;
use anyhow::{Context, Result};
use clap::Args;
use loci_sweep::slurm::{self, SlurmView, Submission};
use loci_sweep::state::task_states;
use loci_sweep::{Manifest, TaskState, TaskStatus};
use std::path::{Path, PathBuf};

/// `loci sweep status SWEEP [--json]`.
#[derive(Args)]
pub struct StatusArgs {
    /// The sweep folder.
    pub sweep: PathBuf,
    /// Print every task's state as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Slurm states after which a task that left no marker has failed.
const FAILED_STATES: [&str; 9] = [
    "FAILED",
    "CANCELLED",
    "TIMEOUT",
    "OUT_OF_MEMORY",
    "NODE_FAIL",
    "PREEMPTED",
    "BOOT_FAIL",
    "DEADLINE",
    "REVOKED",
];

/// Every task's state from the markers, refined by what Slurm says about the recorded jobs
/// (asked only when jobs were submitted, and with `ask_slurm`).
pub fn current_states(
    sweep: &Path,
    manifest: &Manifest,
    ask_slurm: bool,
) -> (Vec<TaskStatus>, SlurmView, Vec<Submission>) {
    let jobs = slurm::read_jobs(sweep).unwrap_or_else(|e| {
        eprintln!("warning: {e}");
        Vec::new()
    });
    let view = if ask_slurm && !jobs.is_empty() {
        slurm::query(&jobs)
    } else {
        SlurmView::default()
    };
    let mut states = task_states(sweep, &manifest.tasks, &|o| view.owner_alive(o));
    for s in &mut states {
        let Some((job, st)) = view.latest(&jobs, s.index) else {
            continue;
        };
        let first = st.split_whitespace().next().unwrap_or("");
        match s.state {
            TaskState::Pending if slurm::is_active(st) => {
                s.detail = format!("job {job}_{}: {st}", s.index);
                if first == "RUNNING" {
                    s.state = TaskState::Running;
                }
            }
            TaskState::Pending if FAILED_STATES.contains(&first) => {
                s.state = TaskState::Failed;
                s.detail = format!("job {job}_{}: {st}", s.index);
            }
            TaskState::Failed if s.owner.is_some() => {
                s.detail = format!("{} — Slurm: {st}", s.detail);
            }
            _ => {}
        }
    }
    (states, view, jobs)
}

/// `N tasks: a done, b running, c failed, d pending`.
pub fn print_counts(states: &[TaskStatus]) {
    let n = |k: TaskState| states.iter().filter(|s| s.state == k).count();
    eprintln!(
        "{} tasks: {} done, {} running, {} failed, {} pending",
        states.len(),
        n(TaskState::Done),
        n(TaskState::Running),
        n(TaskState::Failed),
        n(TaskState::Pending)
    );
}

pub fn run(a: StatusArgs) -> Result<()> {
    let sweep = a
        .sweep
        .canonicalize()
        .with_context(|| format!("{}", a.sweep.display()))?;
    let manifest = Manifest::load(&sweep, LOCI_VERSION)?;
    let (states, view, jobs) = current_states(&sweep, &manifest, true);
    if a.json {
        let n = |k: TaskState| states.iter().filter(|s| s.state == k).count();
        let v = serde_json::json!({
            "sweep": sweep,
            "tasks": states,
            "counts": {
                "done": n(TaskState::Done),
                "running": n(TaskState::Running),
                "failed": n(TaskState::Failed),
                "pending": n(TaskState::Pending),
            },
            "jobs": jobs.iter().map(|j| &j.job_id).collect::<Vec<_>>(),
            "slurm": {"squeue": view.squeue_ok, "sacct": view.sacct_note.is_none() && !jobs.is_empty()},
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("experiment\tdone\trunning\tfailed\tpending");
    for e in &manifest.experiments {
        let of = |k: TaskState| {
            states
                .iter()
                .filter(|s| s.experiment == e.id && s.state == k)
                .count()
        };
        println!(
            "{}\t{}\t{}\t{}\t{}",
            e.id,
            of(TaskState::Done),
            of(TaskState::Running),
            of(TaskState::Failed),
            of(TaskState::Pending)
        );
    }
    for s in states.iter().filter(|s| s.state != TaskState::Done) {
        println!(
            "task {}\t{}\tpaths {}..{}\t{}\t{}",
            s.index,
            s.experiment,
            s.paths[0],
            s.paths[1],
            s.state.as_str(),
            s.detail
        );
    }
    print_counts(&states);
    if !jobs.is_empty() && !view.squeue_ok {
        eprintln!("note: squeue did not answer; states come from the sweep folder alone");
    }
    Ok(())
}
