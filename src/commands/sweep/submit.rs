//! `loci sweep submit`: one Slurm job array, or the same tasks as local child processes.

use super::LOCI_VERSION;
use super::status::{current_states, print_counts};
use anyhow::{Context, Result, bail};
use clap::Args;
use loci_sweep::slurm::{self, SbatchOptions, Submission};
use loci_sweep::{Manifest, TaskState};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// `loci sweep submit SWEEP --slurm [options] | --local [--jobs J]`.
#[derive(Args)]
#[command(group(clap::ArgGroup::new("where").required(true).args(["slurm", "local"])))]
pub struct SubmitArgs {
    /// The sweep folder.
    pub sweep: PathBuf,
    /// Submit one Slurm job array (`sbatch`; the script is SWEEP/slurm.sbatch, the job id is
    /// recorded in SWEEP/jobs.json, logs go to `SWEEP/logs/task-<index>-job-<job>.log`).
    #[arg(long)]
    pub slurm: bool,
    /// Run the tasks on this machine instead, `--jobs` at a time, without Slurm (logs in
    /// `SWEEP/logs/task-<index>-local.log`).
    #[arg(long)]
    pub local: bool,
    /// Only the tasks that are not complete (failed, interrupted or never run), leaving out
    /// those Slurm still has queued or running.
    #[arg(long)]
    pub only_failed: bool,
    /// `--partition` of the job array.
    #[arg(long)]
    pub partition: Option<String>,
    /// `--time` limit per task (HH:MM:SS, D-HH:MM:SS, or minutes).
    #[arg(long)]
    pub time: Option<String>,
    /// CPUs per task (Slurm `--cpus-per-task`; the task runs this many threads).
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: usize,
    /// Memory per task (Slurm `--mem`, e.g. 4G).
    #[arg(long)]
    pub mem: Option<String>,
    /// At most this many tasks at once (the array's `%N`).
    #[arg(long)]
    pub max_parallel: Option<usize>,
    /// Slurm job name.
    #[arg(long, default_value = "loci-sweep")]
    pub job_name: String,
    /// Write SWEEP/slurm.sbatch and print it without submitting.
    #[arg(long)]
    pub dry_run: bool,
    /// With `--local`: tasks run at once (each with cores / J threads unless
    /// RAYON_NUM_THREADS is set).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// The `loci` binary the job runs (default: this one). It must be reachable at this path
    /// from the compute nodes.
    #[arg(long)]
    pub loci: Option<PathBuf>,
}

fn unix_now_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

pub fn run(a: SubmitArgs) -> Result<()> {
    let sweep = a
        .sweep
        .canonicalize()
        .with_context(|| format!("{}", a.sweep.display()))?;
    let manifest = Manifest::load(&sweep, LOCI_VERSION)?;
    let (states, view, jobs) = current_states(&sweep, &manifest, a.slurm);
    let active: Vec<usize> = states
        .iter()
        .filter(|s| {
            s.state == TaskState::Running
                || view
                    .latest(&jobs, s.index)
                    .is_some_and(|(_, st)| slurm::is_active(st))
        })
        .map(|s| s.index)
        .collect();
    let indices: Vec<usize> = if a.only_failed || a.local {
        states
            .iter()
            .filter(|s| s.state != TaskState::Done && !active.contains(&s.index))
            .map(|s| s.index)
            .collect()
    } else {
        if !active.is_empty() {
            bail!(
                "{} tasks of {} are still queued or running ({}); wait for them, or submit the others with --only-failed",
                active.len(),
                sweep.display(),
                slurm::array_spec(&active)
            );
        }
        states.iter().map(|s| s.index).collect()
    };
    if !active.is_empty() && (a.only_failed || a.local) {
        eprintln!(
            "leaving out {} tasks that are queued or running: {}",
            active.len(),
            slurm::array_spec(&active)
        );
    }
    if indices.is_empty() {
        eprintln!("nothing to submit: every task is complete or still running");
        print_counts(&states);
        return Ok(());
    }
    let exe = match &a.loci {
        Some(p) => p.clone(),
        None => std::env::current_exe().context("finding this loci binary")?,
    };
    let exe = exe
        .canonicalize()
        .with_context(|| format!("the loci binary {}", exe.display()))?;
    if a.local {
        return run_local(&sweep, &exe, &indices, a.jobs);
    }
    let options = SbatchOptions {
        partition: a.partition.clone(),
        time: a.time.clone(),
        cpus_per_task: a.cpus_per_task,
        mem: a.mem.clone(),
        max_parallel: a.max_parallel,
        job_name: a.job_name.clone(),
    };
    let script = slurm::render_sbatch(&sweep, &manifest.workdir, &exe, &indices, &options)?;
    let path = slurm::write_sbatch(&sweep, &script)?;
    if a.dry_run {
        print!("{script}");
        eprintln!(
            "wrote {} ({} tasks); not submitted (--dry-run): sbatch --parsable {}",
            path.display(),
            indices.len(),
            path.display()
        );
        return Ok(());
    }
    let job_id = slurm::sbatch(&path)?;
    slurm::record_job(
        &sweep,
        Submission {
            job_id: job_id.clone(),
            indices: indices.clone(),
            submitted_unix_s: unix_now_s(),
        },
    )?;
    println!("{job_id}");
    eprintln!(
        "submitted job {job_id}: {} tasks ({}), logs in {}/logs/; `loci sweep status {}` follows them",
        indices.len(),
        slurm::array_spec(&indices),
        sweep.display(),
        sweep.display()
    );
    Ok(())
}

/// Runs tasks as child processes of this binary, `jobs` at a time.
fn run_local(sweep: &Path, exe: &Path, indices: &[usize], jobs: usize) -> Result<()> {
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let threads = match std::env::var("RAYON_NUM_THREADS") {
        Ok(t) if !t.is_empty() => t,
        _ => {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            (cores / jobs).max(1).to_string()
        }
    };
    let logs = sweep.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let bar = loci_run::progress::bar(indices.len() as u64, "tasks");
    let mut queue = indices.iter().copied();
    let mut running: Vec<(usize, std::process::Child)> = Vec::new();
    let mut failed: Vec<(usize, String)> = Vec::new();
    loop {
        while running.len() < jobs {
            let Some(i) = queue.next() else { break };
            let log_path = logs.join(format!("task-{i}-local.log"));
            let log = std::fs::File::create(&log_path)
                .with_context(|| format!("creating {}", log_path.display()))?;
            let err = log
                .try_clone()
                .with_context(|| format!("{}", log_path.display()))?;
            let child = Command::new(exe)
                .args(["sweep", "task"])
                .arg(sweep)
                .args(["--index", &i.to_string()])
                .env("RAYON_NUM_THREADS", &threads)
                .env_remove("SLURM_ARRAY_TASK_ID")
                .env_remove("SLURM_ARRAY_JOB_ID")
                .env_remove("SLURM_JOB_ID")
                .stdin(Stdio::null())
                .stdout(log)
                .stderr(err)
                .spawn()
                .with_context(|| format!("starting {}", exe.display()))?;
            running.push((i, child));
        }
        if running.is_empty() {
            break;
        }
        let mut k = 0;
        while k < running.len() {
            match running[k].1.try_wait() {
                Ok(Some(status)) => {
                    let (i, _) = running.swap_remove(k);
                    bar.inc(1);
                    if !status.success() {
                        let why = format!(
                            "{status}; see {}",
                            logs.join(format!("task-{i}-local.log")).display()
                        );
                        bar.suspend(|| eprintln!("task {i} failed: {why}"));
                        failed.push((i, why));
                    }
                }
                Ok(None) => k += 1,
                Err(e) => bail!("waiting for task {}: {e}", running[k].0),
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    bar.finish_and_clear();
    if !failed.is_empty() {
        let ids: Vec<usize> = failed.iter().map(|f| f.0).collect();
        bail!(
            "{} of {} tasks failed ({}); `loci sweep status {}` shows why, `loci sweep submit {} --local --only-failed` reruns them",
            failed.len(),
            indices.len(),
            slurm::array_spec(&ids),
            sweep.display(),
            sweep.display()
        );
    }
    eprintln!("{} tasks complete in {}", indices.len(), sweep.display());
    Ok(())
}
