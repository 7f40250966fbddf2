//! Task states from the files in the sweep folder: the completion marker, partial folders
//! and failure records.
//!
//! * **done**: `tasks/<id>/<s>-<e>/DONE.json` exists, names this task and its configuration
//!   hash, and every file it lists has the recorded size and hash (as `merge` checks them).
//! * **running**: a partial folder `.<s>-<e>.partial-<host>-<pid>` whose owner is alive (on
//!   this host: its process exists; elsewhere: Slurm says so — see [`crate::slurm`]).
//! * **failed**: a failure record `.<s>-<e>.failed.json` (the task returned an error), or a
//!   partial folder whose owner is gone (killed, preempted, out of memory, node lost).
//! * **pending**: none of these.

use crate::error::{SweepError, io};
use crate::manifest::TaskEntry;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The completion marker's file name.
pub const DONE_FILE: &str = "DONE.json";
/// The owner record inside a partial folder.
pub const OWNER_FILE: &str = "OWNER.json";

/// One output file of a finished task, as its marker records it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkedFile {
    /// File name inside the task folder.
    pub name: String,
    /// Size in bytes.
    pub bytes: u64,
    /// Stable hash of its bytes, 16 hex digits.
    pub hash: String,
}

/// `DONE.json`: written last into a task's partial folder, before the folder is renamed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DoneMarker {
    /// Task index.
    pub index: usize,
    /// Experiment id.
    pub experiment: String,
    /// The configuration hash the task ran.
    pub config_hash: String,
    /// Path positions `[start, end)`.
    pub paths: [usize; 2],
    /// The outputs.
    pub files: Vec<MarkedFile>,
    /// Wall time of the run, seconds.
    pub seconds: f64,
    /// Host that ran it.
    pub host: String,
    /// Slurm job id (`<array job>_<task>`), when it ran under Slurm.
    pub slurm_job: Option<String>,
}

/// Who holds a partial folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Owner {
    /// Host name.
    pub host: String,
    /// Process id on that host.
    pub pid: u32,
    /// Slurm job id (`<array job>_<task>`), when under Slurm.
    pub slurm_job: Option<String>,
}

/// `.<s>-<e>.failed.json`: the last failure of a task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailureRecord {
    /// Task index.
    pub index: usize,
    /// The error, as the task printed it.
    pub error: String,
    /// The task's exit code.
    pub exit_code: i32,
    /// Host and process.
    pub owner: Owner,
}

/// The state of a task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskState {
    /// Complete outputs with a valid marker.
    Done,
    /// Being run now.
    Running,
    /// Failed or killed; `submit --only-failed` reruns it.
    Failed,
    /// Not started (or queued in Slurm).
    Pending,
}

impl TaskState {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            TaskState::Done => "done",
            TaskState::Running => "running",
            TaskState::Failed => "failed",
            TaskState::Pending => "pending",
        }
    }
}

/// A task's state and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskStatus {
    /// Task index.
    pub index: usize,
    /// Experiment id.
    pub experiment: String,
    /// Path positions.
    pub paths: [usize; 2],
    /// The state.
    pub state: TaskState,
    /// What it is based on (a marker, a failure message, a Slurm state).
    pub detail: String,
    /// The partial folder's owner, when there is one.
    #[serde(skip)]
    pub owner: Option<Owner>,
}

/// This host's name (`/proc/sys/kernel/hostname`, `$HOSTNAME`, else `unknown`), made safe
/// for a file name.
pub fn host_name() -> String {
    let raw = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into());
    let s: String = raw
        .trim()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    if s.is_empty() { "unknown".into() } else { s }
}

/// The Slurm job id of this process (`$SLURM_ARRAY_JOB_ID_$SLURM_ARRAY_TASK_ID`, else
/// `$SLURM_JOB_ID`), when it runs under Slurm.
pub fn slurm_job_here() -> Option<String> {
    match (
        std::env::var("SLURM_ARRAY_JOB_ID"),
        std::env::var("SLURM_ARRAY_TASK_ID"),
    ) {
        (Ok(j), Ok(t)) => Some(format!("{j}_{t}")),
        _ => std::env::var("SLURM_JOB_ID").ok(),
    }
}

/// Whether process `pid` on this host is alive (Linux: `/proc/<pid>` exists and is not a
/// zombie).
pub fn process_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|s| s != "Z" && s != "X"),
        Err(_) => false,
    }
}

fn range_name(t: &TaskEntry) -> String {
    format!("{}-{}", t.paths[0], t.paths[1])
}

/// The folder of a finished task.
pub fn done_dir(sweep: &Path, t: &TaskEntry) -> PathBuf {
    sweep.join(&t.output)
}

/// The experiment's task folder (`tasks/<id>`), where partial folders and failure records
/// live beside the finished ones.
pub fn experiment_dir(sweep: &Path, t: &TaskEntry) -> PathBuf {
    sweep.join("tasks").join(&t.experiment)
}

/// The failure record of a task.
pub fn failure_file(sweep: &Path, t: &TaskEntry) -> PathBuf {
    experiment_dir(sweep, t).join(format!(".{}.failed.json", range_name(t)))
}

/// Every partial folder of a task, with its owner (None when unreadable).
pub fn partial_dirs(sweep: &Path, t: &TaskEntry) -> Vec<(PathBuf, Option<Owner>)> {
    let prefix = format!(".{}.partial-", range_name(t));
    let dir = experiment_dir(sweep, t);
    let Ok(rd) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut out: Vec<(PathBuf, Option<Owner>)> = rd
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| {
            let p = e.path();
            let owner = std::fs::read_to_string(p.join(OWNER_FILE))
                .ok()
                .and_then(|s| serde_json::from_str::<Owner>(&s).ok());
            (p, owner)
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// Reads and checks a finished task's marker: it must name this task and hash, and its
/// files must have the recorded sizes (with `verify_hashes`, also the recorded hashes).
pub fn read_done(
    sweep: &Path,
    t: &TaskEntry,
    verify_hashes: bool,
) -> Result<Option<DoneMarker>, SweepError> {
    let dir = done_dir(sweep, t);
    let path = dir.join(DONE_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(s) => s,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(SweepError::Io { path, source }),
    };
    let bad = |message: String| SweepError::BadFile {
        path: path.clone(),
        message,
    };
    let m: DoneMarker =
        serde_json::from_str(&text).map_err(|e| bad(format!("not a completion marker: {e}")))?;
    if m.index != t.index
        || m.experiment != t.experiment
        || m.config_hash != t.config_hash
        || m.paths != t.paths
    {
        return Err(bad(format!(
            "the marker is for task {} ({} paths {}..{}, hash {}), not {} (hash {})",
            m.index,
            m.experiment,
            m.paths[0],
            m.paths[1],
            m.config_hash,
            t.describe(),
            t.config_hash
        )));
    }
    for f in &m.files {
        let p = dir.join(&f.name);
        if f.name.contains('/') || f.name.starts_with('.') {
            return Err(bad(format!("bad file name {:?}", f.name)));
        }
        let meta = std::fs::metadata(&p).map_err(io(&p))?;
        if meta.len() != f.bytes {
            return Err(bad(format!(
                "{} has {} bytes, the marker says {}",
                f.name,
                meta.len(),
                f.bytes
            )));
        }
        if verify_hashes {
            let h = file_hash(&p)?;
            if h != f.hash {
                return Err(bad(format!(
                    "{} has hash {h}, the marker says {}",
                    f.name, f.hash
                )));
            }
        }
    }
    Ok(Some(m))
}

/// Stable hash of a file's bytes, 16 hex digits.
pub fn file_hash(path: &Path) -> Result<String, SweepError> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(io(path))?;
    let mut h = loci_core::hash::StableHash::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(io(path))?;
        if n == 0 {
            break;
        }
        h.bytes(&buf[..n]);
    }
    Ok(crate::manifest::hex_hash(h.finish()))
}

/// The state of every task from the sweep folder alone. A partial folder owned by a live
/// process on this host is running; one owned by a process on another host is running
/// unless `remote_alive` says otherwise (Slurm knows; without it we cannot tell and say
/// so); one whose owner is gone is failed.
pub fn task_states(
    sweep: &Path,
    tasks: &[TaskEntry],
    remote_alive: &dyn Fn(&Owner) -> Option<bool>,
) -> Vec<TaskStatus> {
    let here = host_name();
    tasks
        .iter()
        .map(|t| {
            let status = |state: TaskState, detail: String, owner: Option<Owner>| TaskStatus {
                index: t.index,
                experiment: t.experiment.clone(),
                paths: t.paths,
                state,
                detail,
                owner,
            };
            // Hashes too, as `merge` checks them: a task `status` calls done must merge.
            match read_done(sweep, t, true) {
                Ok(Some(m)) => {
                    return status(
                        TaskState::Done,
                        format!("{:.1} s on {}", m.seconds, m.host),
                        None,
                    );
                }
                Ok(None) => {}
                Err(e) => return status(TaskState::Failed, format!("bad outputs: {e}"), None),
            }
            for (p, owner) in partial_dirs(sweep, t) {
                let name = p.file_name().unwrap_or_default().to_string_lossy().into_owned();
                let Some(o) = owner else {
                    // A folder without its owner record is being created or was abandoned
                    // at once; call it running only when it is fresh.
                    let fresh = std::fs::metadata(&p)
                        .and_then(|m| m.modified())
                        .ok()
                        .and_then(|t| t.elapsed().ok())
                        .is_some_and(|d| d.as_secs() < 60);
                    if fresh {
                        return status(TaskState::Running, format!("starting ({name})"), None);
                    }
                    continue;
                };
                let alive = if o.host == here {
                    Some(process_alive(o.pid))
                } else {
                    remote_alive(&o)
                };
                match alive {
                    Some(true) => {
                        let how = match &o.slurm_job {
                            Some(j) => format!("job {j} on {}", o.host),
                            None => format!("pid {} on {}", o.pid, o.host),
                        };
                        return status(TaskState::Running, how, Some(o));
                    }
                    None => {
                        return status(
                            TaskState::Running,
                            format!(
                                "partial outputs of pid {} on {} (another host; Slurm could not tell whether it still runs)",
                                o.pid, o.host
                            ),
                            Some(o),
                        );
                    }
                    Some(false) => {
                        let who = match &o.slurm_job {
                            Some(j) => format!("job {j}"),
                            None => format!("pid {} on {}", o.pid, o.host),
                        };
                        return status(
                            TaskState::Failed,
                            format!("interrupted: {who} ended without finishing (killed, preempted or out of memory)"),
                            Some(o),
                        );
                    }
                }
            }
            if let Ok(text) = std::fs::read_to_string(failure_file(sweep, t)) {
                let detail = match serde_json::from_str::<FailureRecord>(&text) {
                    Ok(r) => format!("exit {}: {}", r.exit_code, first_line(&r.error)),
                    Err(_) => "failed (unreadable failure record)".into(),
                };
                return status(TaskState::Failed, detail, None);
            }
            status(TaskState::Pending, String::new(), None)
        })
        .collect()
}

fn first_line(s: &str) -> String {
    let l = s.lines().next().unwrap_or("");
    if l.len() > 200 {
        let cut = (0..=200)
            .rev()
            .find(|&i| l.is_char_boundary(i))
            .unwrap_or(0);
        format!("{}…", &l[..cut])
    } else {
        l.to_owned()
    }
}

/// A claim on a task: the partial folder this process writes into.
pub struct Claim {
    /// The partial folder.
    pub dir: PathBuf,
    task: TaskEntry,
    sweep: PathBuf,
}

impl Claim {
    /// Removes every earlier partial folder of `t` (an interrupted attempt is redone from
    /// scratch) and creates this process's own, with its owner record.
    pub fn start(sweep: &Path, t: &TaskEntry) -> Result<Claim, SweepError> {
        let parent = experiment_dir(sweep, t);
        std::fs::create_dir_all(&parent).map_err(io(&parent))?;
        for (p, _) in partial_dirs(sweep, t) {
            std::fs::remove_dir_all(&p).map_err(io(&p))?;
        }
        let owner = Owner {
            host: host_name(),
            pid: std::process::id(),
            slurm_job: slurm_job_here(),
        };
        let dir = parent.join(format!(
            ".{}.partial-{}-{}",
            range_name(t),
            owner.host,
            owner.pid
        ));
        std::fs::create_dir(&dir).map_err(io(&dir))?;
        let p = dir.join(OWNER_FILE);
        loci_core::io::write_json_atomically(&p, &owner).map_err(io(&p))?;
        Ok(Claim {
            dir,
            task: t.clone(),
            sweep: sweep.to_owned(),
        })
    }

    /// Writes the marker over the outputs in the partial folder, then renames the folder to
    /// the task's finished folder (replacing an invalid one) and removes the task's failure
    /// record. `outputs` are file names inside the partial folder.
    pub fn finish(self, outputs: &[&str], seconds: f64) -> Result<PathBuf, SweepError> {
        let mut files = Vec::with_capacity(outputs.len());
        for name in outputs {
            let p = self.dir.join(name);
            let bytes = std::fs::metadata(&p).map_err(io(&p))?.len();
            files.push(MarkedFile {
                name: (*name).to_owned(),
                bytes,
                hash: file_hash(&p)?,
            });
        }
        let owner = Owner {
            host: host_name(),
            pid: std::process::id(),
            slurm_job: slurm_job_here(),
        };
        let marker = DoneMarker {
            index: self.task.index,
            experiment: self.task.experiment.clone(),
            config_hash: self.task.config_hash.clone(),
            paths: self.task.paths,
            files,
            seconds,
            host: owner.host,
            slurm_job: owner.slurm_job,
        };
        let owner_file = self.dir.join(OWNER_FILE);
        std::fs::remove_file(&owner_file).map_err(io(&owner_file))?;
        let p = self.dir.join(DONE_FILE);
        loci_core::io::write_json_atomically(&p, &marker).map_err(io(&p))?;
        let target = done_dir(&self.sweep, &self.task);
        if target.exists() {
            // Only an invalid finished folder can be here (a valid one is skipped before a
            // claim): set it aside first, so the rename below is the one state change.
            let aside = self.dir.with_extension("replaced");
            std::fs::rename(&target, &aside).map_err(io(&target))?;
            std::fs::remove_dir_all(&aside).map_err(io(&aside))?;
        }
        std::fs::rename(&self.dir, &target).map_err(io(&target))?;
        let f = failure_file(&self.sweep, &self.task);
        match std::fs::remove_file(&f) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(SweepError::Io { path: f, source }),
        }
        Ok(target)
    }

    /// Records a failure: the partial folder is removed and the failure record written.
    pub fn fail(self, error: &str, exit_code: i32) -> Result<(), SweepError> {
        let _ = std::fs::remove_dir_all(&self.dir);
        write_failure(&self.sweep, &self.task, error, exit_code)
    }
}

/// Writes a task's failure record (atomically).
pub fn write_failure(
    sweep: &Path,
    t: &TaskEntry,
    error: &str,
    exit_code: i32,
) -> Result<(), SweepError> {
    let f = failure_file(sweep, t);
    if let Some(d) = f.parent() {
        std::fs::create_dir_all(d).map_err(io(d))?;
    }
    let record = FailureRecord {
        index: t.index,
        error: error.to_owned(),
        exit_code,
        owner: Owner {
            host: host_name(),
            pid: std::process::id(),
            slurm_job: slurm_job_here(),
        },
    };
    loci_core::io::write_json_atomically(&f, &record).map_err(io(&f))
}
