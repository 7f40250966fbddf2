//! The hand-off to Slurm: the job-array script, `sbatch`, and what `squeue`/`sacct` say.
//!
//! The commands are found on `PATH`; `$LOCI_SBATCH`, `$LOCI_SQUEUE` and `$LOCI_SACCT`
//! replace them (a wrapper that adds site options, or a path on a login node). Every call is
//! bounded by a timeout, so a hung controller cannot hang `loci sweep status`.

use crate::error::{SweepError, io};
use crate::state::Owner;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The job-array script's file name in a sweep folder.
pub const SBATCH_FILE: &str = "slurm.sbatch";
/// The submissions' record in a sweep folder.
pub const JOBS_FILE: &str = "jobs.json";
/// Longest wait for `squeue`/`sacct`/`sbatch`.
pub const COMMAND_TIMEOUT: Duration = Duration::from_secs(60);

/// `#SBATCH` options of a sweep's job array.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SbatchOptions {
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` (`HH:MM:SS`, `D-HH:MM:SS` or minutes, as Slurm takes it).
    pub time: Option<String>,
    /// `--cpus-per-task` (also the task's thread count).
    pub cpus_per_task: usize,
    /// `--mem` (e.g. `4G`).
    pub mem: Option<String>,
    /// `%N`: at most this many array tasks at once.
    pub max_parallel: Option<usize>,
    /// `--job-name`.
    pub job_name: String,
}

/// Checks an option value that goes into the script: no newline, quote or shell
/// metacharacter can reach it.
fn check_value(name: &str, v: &str) -> Result<(), SweepError> {
    let ok = !v.is_empty()
        && v.len() <= 200
        && v.bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.' | b':' | b','));
    if ok {
        Ok(())
    } else {
        Err(SweepError::BadPlan(format!(
            "--{name} {v:?}: only letters, digits and - _ . : , are allowed"
        )))
    }
}

/// Checks `--time`: `MM`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM` or `D-HH:MM:SS`.
pub fn check_time(v: &str) -> Result<(), SweepError> {
    let (days, rest) = match v.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, v),
    };
    let digits = |s: &str| !s.is_empty() && s.len() <= 4 && s.bytes().all(|b| b.is_ascii_digit());
    let parts: Vec<&str> = rest.split(':').collect();
    let ok = days.is_none_or(digits) && parts.len() <= 3 && parts.iter().all(|p| digits(p));
    if ok {
        Ok(())
    } else {
        Err(SweepError::BadPlan(format!(
            "--time {v:?}: expected HH:MM:SS (or MM, MM:SS, D-HH, D-HH:MM, D-HH:MM:SS)"
        )))
    }
}

/// Compresses sorted task indices into Slurm's array syntax: `0-3,7,9-12`.
pub fn array_spec(indices: &[usize]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let start = indices[i];
        let mut end = start;
        while i + 1 < indices.len() && indices[i + 1] == end + 1 {
            i += 1;
            end = indices[i];
        }
        out.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    out.join(",")
}

/// Quotes a string for a POSIX shell (single quotes).
pub fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// The job-array script: one array task per index, `%N` throttling, one log per task and
/// attempt under `SWEEP/logs/`, run in the planning directory, requeued on preemption or
/// node failure (tasks are idempotent), each array task running
/// `loci sweep task SWEEP --index $SLURM_ARRAY_TASK_ID` with as many threads as CPUs.
pub fn render_sbatch(
    sweep_abs: &Path,
    workdir: &Path,
    loci_exe: &Path,
    indices: &[usize],
    o: &SbatchOptions,
) -> Result<String, SweepError> {
    if indices.is_empty() {
        return Err(SweepError::BadPlan("no task to submit".into()));
    }
    check_value("job-name", &o.job_name)?;
    if let Some(p) = &o.partition {
        check_value("partition", p)?;
    }
    if let Some(t) = &o.time {
        check_time(t)?;
    }
    if let Some(m) = &o.mem {
        check_value("mem", m)?;
    }
    if o.cpus_per_task == 0 {
        return Err(SweepError::BadPlan(
            "--cpus-per-task must be at least 1".into(),
        ));
    }
    // Slurm writes logs with `%` patterns and does not quote: a log path with a space or a
    // `%` would break, so the sweep folder must be a plain path.
    let plain = |p: &Path, what: &str| -> Result<String, SweepError> {
        let s = p.to_str().ok_or_else(|| {
            SweepError::BadPlan(format!("{what} {} is not valid UTF-8", p.display()))
        })?;
        if s.chars()
            .any(|c| c.is_whitespace() || c == '%' || c == '"' || c.is_control())
        {
            return Err(SweepError::BadPlan(format!(
                "{what} {s:?} contains whitespace, quotes or `%`, which #SBATCH lines cannot carry"
            )));
        }
        Ok(s.to_owned())
    };
    let sweep_s = plain(sweep_abs, "the sweep folder")?;
    let workdir_s = plain(workdir, "the working directory")?;
    let mut array = array_spec(indices);
    if let Some(n) = o.max_parallel {
        if n == 0 {
            return Err(SweepError::BadPlan(
                "--max-parallel must be at least 1".into(),
            ));
        }
        array.push_str(&format!("%{n}"));
    }
    let mut s = String::from("#!/bin/bash\n");
    s.push_str("# Written by `loci sweep submit --slurm`: one array task per sweep task.\n");
    s.push_str(&format!("#SBATCH --job-name={}\n", o.job_name));
    s.push_str(&format!("#SBATCH --array={array}\n"));
    s.push_str(&format!(
        "#SBATCH --output={sweep_s}/logs/task-%a-job-%A.log\n"
    ));
    s.push_str(&format!("#SBATCH --chdir={workdir_s}\n"));
    s.push_str("#SBATCH --ntasks=1\n");
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", o.cpus_per_task));
    if let Some(p) = &o.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(t) = &o.time {
        s.push_str(&format!("#SBATCH --time={t}\n"));
    }
    if let Some(m) = &o.mem {
        s.push_str(&format!("#SBATCH --mem={m}\n"));
    }
    s.push_str("#SBATCH --requeue\n");
    s.push_str("set -eu\n");
    s.push_str("export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"\n");
    s.push_str(&format!(
        "exec {} sweep task {} --index \"$SLURM_ARRAY_TASK_ID\"\n",
        shell_quote(&loci_exe.to_string_lossy()),
        shell_quote(&sweep_s)
    ));
    Ok(s)
}

/// One submission, as `SWEEP/jobs.json` records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Submission {
    /// The array job id `sbatch` printed.
    pub job_id: String,
    /// The task indices submitted.
    pub indices: Vec<usize>,
    /// Seconds since the Unix epoch.
    pub submitted_unix_s: u64,
}

/// Every submission of a sweep, oldest first (empty when none was recorded).
pub fn read_jobs(sweep: &Path) -> Result<Vec<Submission>, SweepError> {
    let p = sweep.join(JOBS_FILE);
    match std::fs::read_to_string(&p) {
        Ok(s) => serde_json::from_str(&s).map_err(|e| SweepError::BadFile {
            path: p,
            message: e.to_string(),
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(source) => Err(SweepError::Io { path: p, source }),
    }
}

/// Appends a submission to `SWEEP/jobs.json` (atomically).
pub fn record_job(sweep: &Path, s: Submission) -> Result<(), SweepError> {
    let mut all = read_jobs(sweep)?;
    all.push(s);
    let p = sweep.join(JOBS_FILE);
    loci_core::io::write_json_atomically(&p, &all).map_err(io(&p))
}

fn tool(var: &str, default: &str) -> String {
    std::env::var(var)
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| default.to_owned())
}

/// Runs a command with a timeout; returns its stdout, or the error naming the command and
/// its stderr.
fn run_bounded(program: &str, args: &[String]) -> Result<String, SweepError> {
    let line = std::iter::once(program.to_owned())
        .chain(args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    let mut child = Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| SweepError::SlurmMissing {
            command: program.to_owned(),
            source,
        })?;
    // Read both pipes on threads so a chatty command cannot block on a full pipe.
    let mut out_pipe = child.stdout.take();
    let mut err_pipe = child.stderr.take();
    let out_t = std::thread::spawn(move || {
        let mut s = Vec::new();
        if let Some(p) = out_pipe.as_mut() {
            let _ = std::io::Read::read_to_end(p, &mut s);
        }
        s
    });
    let err_t = std::thread::spawn(move || {
        let mut s = Vec::new();
        if let Some(p) = err_pipe.as_mut() {
            let _ = std::io::Read::read_to_end(p, &mut s);
        }
        s
    });
    let t0 = Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break s,
            Ok(None) if t0.elapsed() > COMMAND_TIMEOUT => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(SweepError::SlurmFailed {
                    command: line,
                    status: format!("no answer in {} s; killed", COMMAND_TIMEOUT.as_secs()),
                    stderr: String::new(),
                });
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(source) => {
                return Err(SweepError::SlurmMissing {
                    command: program.to_owned(),
                    source,
                });
            }
        }
    };
    let stdout = String::from_utf8_lossy(&out_t.join().unwrap_or_default()).into_owned();
    let stderr = String::from_utf8_lossy(&err_t.join().unwrap_or_default()).into_owned();
    if !status.success() {
        return Err(SweepError::SlurmFailed {
            command: line,
            status: status.to_string(),
            stderr: stderr.trim().to_owned(),
        });
    }
    Ok(stdout)
}

/// Says what is missing when Slurm's tools find no configuration (no `SLURM_CONF`, no
/// `slurm.conf` in its default place, no configless server).
fn explain_missing_configuration(e: SweepError) -> SweepError {
    match e {
        SweepError::SlurmFailed {
            command,
            status,
            stderr,
        } if stderr.contains("Could not establish a configuration source")
            || stderr.contains("slurm.conf") =>
        {
            let hint = if std::env::var_os("SLURM_CONF").is_some() {
                "SLURM_CONF is set but Slurm cannot use it: check the file it names"
            } else {
                "Slurm found no configuration: SLURM_CONF is not set in this shell (for the local test cluster run `eval \"$(scripts/slurm-local.sh up)\"`, which exports it)"
            };
            SweepError::SlurmFailed {
                command,
                status,
                stderr: format!("{stderr} — {hint}"),
            }
        }
        e => e,
    }
}

/// Submits the script with `sbatch --parsable`; returns the array job id.
pub fn sbatch(script: &Path) -> Result<String, SweepError> {
    let program = tool("LOCI_SBATCH", "sbatch");
    let out = run_bounded(
        &program,
        &[
            "--parsable".to_owned(),
            script.to_string_lossy().into_owned(),
        ],
    )
    .map_err(explain_missing_configuration)?;
    // `--parsable` prints `jobid` or `jobid;cluster`.
    let id = out.trim().split(';').next().unwrap_or("").trim().to_owned();
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        return Err(SweepError::SlurmFailed {
            command: format!("{program} --parsable {}", script.display()),
            status: "exit 0".into(),
            stderr: format!("unexpected answer {:?} (expected a job id)", out.trim()),
        });
    }
    Ok(id)
}

/// What Slurm says about array tasks: task index → state (`PENDING`, `RUNNING`,
/// `COMPLETED`, `FAILED`, `CANCELLED`, `TIMEOUT`, `OUT_OF_MEMORY`, `PREEMPTED`, …).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SlurmView {
    /// `(array job id, task index) → state`, from `squeue` (live) and `sacct` (history).
    pub states: BTreeMap<(String, usize), String>,
    /// Whether `squeue` answered.
    pub squeue_ok: bool,
    /// Why `sacct` gave nothing, when it did not answer.
    pub sacct_note: Option<String>,
}

impl SlurmView {
    /// The most recent state Slurm reports for task `index` over `jobs` (newest job first).
    pub fn latest<'a>(
        &'a self,
        jobs: &'a [Submission],
        index: usize,
    ) -> Option<(&'a str, &'a str)> {
        jobs.iter().rev().find_map(|j| {
            self.states
                .get(&(j.job_id.clone(), index))
                .map(|s| (j.job_id.as_str(), s.as_str()))
        })
    }

    /// Whether Slurm reports the job that owns a partial folder as still pending or running
    /// (`None`: the owner names no job, or Slurm did not answer).
    pub fn owner_alive(&self, o: &Owner) -> Option<bool> {
        let job = o.slurm_job.as_ref()?;
        let (j, t) = job.split_once('_')?;
        let t: usize = t.parse().ok()?;
        if !self.squeue_ok {
            return None;
        }
        Some(
            self.states
                .get(&(j.to_owned(), t))
                .is_some_and(|s| is_active(s)),
        )
    }
}

/// Whether a Slurm state means the task may still run (queued, running, being requeued).
pub fn is_active(state: &str) -> bool {
    matches!(
        state.split_whitespace().next().unwrap_or(""),
        "PENDING"
            | "RUNNING"
            | "CONFIGURING"
            | "COMPLETING"
            | "REQUEUED"
            | "RESIZING"
            | "SUSPENDED"
    )
}

/// Parses `<job>_<index>|STATE` lines (`squeue -r -o %i|%T`, `sacct -P -o JobID,State`);
/// array ranges (`12_[3-5%2]`) and step lines (`12_3.batch`) are expanded or skipped.
pub fn parse_states(text: &str, into: &mut BTreeMap<(String, usize), String>) {
    for line in text.lines() {
        let Some((id, state)) = line.trim().split_once('|') else {
            continue;
        };
        let Some((job, rest)) = id.split_once('_') else {
            continue;
        };
        if rest.contains('.') || job.is_empty() || !job.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let state = state.trim().to_owned();
        let indices: Vec<usize> = if let Some(inner) = rest.strip_prefix('[') {
            let inner = inner.trim_end_matches(']');
            let inner = inner.split('%').next().unwrap_or("");
            let mut v = Vec::new();
            for part in inner.split(',') {
                match part.split_once('-') {
                    Some((a, b)) => {
                        if let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) {
                            // Bounded: an array can never be larger than a sweep.
                            if b >= a && b - a <= 1_000_000 {
                                v.extend(a..=b);
                            }
                        }
                    }
                    None => v.extend(part.parse::<usize>().ok()),
                }
            }
            v
        } else {
            rest.parse::<usize>().ok().into_iter().collect()
        };
        for i in indices {
            into.insert((job.to_owned(), i), state.clone());
        }
    }
}

/// Asks `squeue` (live tasks) and `sacct` (finished ones, where accounting is on) about the
/// recorded jobs. Errors are not fatal: the view says what answered.
pub fn query(jobs: &[Submission]) -> SlurmView {
    let mut view = SlurmView::default();
    if jobs.is_empty() {
        return view;
    }
    let ids = jobs
        .iter()
        .map(|j| j.job_id.as_str())
        .collect::<Vec<_>>()
        .join(",");
    // History first, so live states overwrite it.
    match run_bounded(
        &tool("LOCI_SACCT", "sacct"),
        &[
            "-n".into(),
            "-P".into(),
            "-X".into(),
            "-j".into(),
            ids.clone(),
            "-o".into(),
            "JobID,State".into(),
        ],
    ) {
        Ok(out) => parse_states(&out, &mut view.states),
        Err(e) => view.sacct_note = Some(e.to_string()),
    }
    // Every live job, filtered here: `squeue -j` fails outright once one of the ids has
    // left the controller's memory.
    if let Ok(out) = run_bounded(
        &tool("LOCI_SQUEUE", "squeue"),
        &["-h".into(), "-r".into(), "-o".into(), "%i|%T".into()],
    ) {
        view.squeue_ok = true;
        // squeue lists only live tasks: drop stale live states of the recorded jobs that
        // sacct may have reported, then add the live ones.
        let mut live = BTreeMap::new();
        parse_states(&out, &mut live);
        live.retain(|(j, _), _| jobs.iter().any(|s| &s.job_id == j));
        view.states
            .retain(|k, s| !is_active(s) || live.contains_key(k));
        view.states.extend(live);
    }
    view
}

/// Writes the job-array script to `SWEEP/slurm.sbatch` (atomically) and returns its path.
pub fn write_sbatch(sweep: &Path, script: &str) -> Result<PathBuf, SweepError> {
    let p = sweep.join(SBATCH_FILE);
    loci_core::io::write_atomically(&p, |w| w.write_all(script.as_bytes())).map_err(io(&p))?;
    Ok(p)
}
