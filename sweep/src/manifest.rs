//! The plan of a sweep: `SWEEP/manifest.json`.
//!
//! A task is one experiment over a contiguous range of its path set (`paths = [start, end)`,
//! positions in the path file, end exclusive). Tasks are numbered 0.. across experiments in
//! the order the experiments were given, so a Slurm array index is a task index.

use crate::error::{SweepError, io};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `format` of every manifest.
pub const MANIFEST_FORMAT: &str = "loci-sweep-manifest";
/// The manifest layout this build reads and writes.
pub const MANIFEST_VERSION: u32 = 1;
/// The manifest's file name in a sweep folder.
pub const MANIFEST_FILE: &str = "manifest.json";

/// One experiment of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentEntry {
    /// Unique id in the sweep (the script's file stem, or `<folder>-<stem>` where stems
    /// collide); names its task and result folders.
    pub id: String,
    /// The configuration's own `name`, when it has one.
    pub name: Option<String>,
    /// The experiment file it was resolved from (absolute).
    pub source: PathBuf,
    /// Hash of the resolved configuration (and of its fusion rule's script), 16 hex digits.
    pub config_hash: String,
    /// The resolved configuration, relative to the sweep folder.
    pub config_file: PathBuf,
    /// The experiment's path file as planned (as the configuration names it).
    pub paths_file: PathBuf,
    /// Hash of the path file's bytes, 16 hex digits.
    pub paths_hash: String,
    /// Number of paths in it.
    pub path_count: usize,
}

/// One task: an experiment over a range of its paths.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskEntry {
    /// Task index (the Slurm array index).
    pub index: usize,
    /// The experiment's id.
    pub experiment: String,
    /// The experiment's configuration hash (as in its [`ExperimentEntry`]).
    pub config_hash: String,
    /// Path positions `[start, end)` in the experiment's path file.
    pub paths: [usize; 2],
    /// The finished task's folder, relative to the sweep folder.
    pub output: PathBuf,
}

impl TaskEntry {
    /// Number of paths.
    pub fn path_count(&self) -> usize {
        self.paths[1].saturating_sub(self.paths[0])
    }

    /// `"<id> paths 10..20"`, for messages.
    pub fn describe(&self) -> String {
        format!(
            "task {} ({} paths {}..{})",
            self.index, self.experiment, self.paths[0], self.paths[1]
        )
    }
}

/// The plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// Always [`MANIFEST_VERSION`].
    pub version: u32,
    /// The framework version that planned it (tasks refuse another version).
    pub loci_version: String,
    /// The working directory the experiments were resolved in (their relative paths are
    /// relative to it; tasks run there).
    pub workdir: PathBuf,
    /// Paths per task asked for (the last task of an experiment may have fewer).
    pub paths_per_task: usize,
    /// The experiments, in the order given.
    pub experiments: Vec<ExperimentEntry>,
    /// The tasks, by index.
    pub tasks: Vec<TaskEntry>,
}

/// An experiment to plan, as the binary resolved it.
#[derive(Clone, Debug)]
pub struct PlannedExperiment {
    /// Unique id (see [`ExperimentEntry::id`]).
    pub id: String,
    /// The configuration's `name`.
    pub name: Option<String>,
    /// The experiment file (absolute).
    pub source: PathBuf,
    /// The resolved configuration, as pretty JSON (written to `experiments/<id>.json`).
    pub config_json: String,
    /// Its hash, 16 hex digits.
    pub config_hash: String,
    /// The path file.
    pub paths_file: PathBuf,
    /// Hash of the path file, 16 hex digits.
    pub paths_hash: String,
    /// Number of paths.
    pub path_count: usize,
}

/// A 64-bit hash as 16 lower-case hex digits (the form manifests store).
pub fn hex_hash(h: u64) -> String {
    format!("{h:016x}")
}

/// Whether `id` can name a folder: ASCII letters, digits, `-`, `_`, `.`, not starting with a
/// dot, at most 100 bytes.
pub fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 100
        && !id.starts_with('.')
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
}

/// Makes experiment ids from their files: the file stem, and `<parent>-<stem>` for every
/// file whose stem another file shares; characters outside `[A-Za-z0-9._-]` become `_`.
/// Fails when two files still get the same id (name both).
pub fn experiment_ids(files: &[PathBuf]) -> Result<Vec<String>, SweepError> {
    let clean = |s: &str| -> String {
        s.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                    c
                } else {
                    '_'
                }
            })
            .collect::<String>()
            .trim_start_matches('.')
            .to_owned()
    };
    let stem = |p: &Path| clean(&p.file_stem().unwrap_or_default().to_string_lossy());
    let parent = |p: &Path| {
        clean(
            &p.parent()
                .and_then(|d| d.file_name())
                .unwrap_or_default()
                .to_string_lossy(),
        )
    };
    let stems: Vec<String> = files.iter().map(|p| stem(p)).collect();
    let mut ids = Vec::with_capacity(files.len());
    for (i, p) in files.iter().enumerate() {
        let shared = stems.iter().filter(|s| **s == stems[i]).count() > 1;
        let id = if shared {
            format!("{}-{}", parent(p), stems[i])
        } else {
            stems[i].clone()
        };
        if !valid_id(&id) {
            return Err(SweepError::BadPlan(format!(
                "{}: cannot make an experiment id from this file name (got {id:?})",
                p.display()
            )));
        }
        ids.push(id);
    }
    for (i, a) in ids.iter().enumerate() {
        if let Some(j) = ids[..i].iter().position(|b| b == a) {
            return Err(SweepError::BadPlan(format!(
                "{} and {} would both be experiment `{a}`; rename one of the files",
                files[j].display(),
                files[i].display()
            )));
        }
    }
    Ok(ids)
}

impl Manifest {
    /// Plans `experiments`: each experiment's paths cut into tasks of `paths_per_task`
    /// (the last may be shorter). An experiment without paths is refused, as is
    /// `paths_per_task = 0` or an id twice.
    pub fn plan(
        experiments: &[PlannedExperiment],
        paths_per_task: usize,
        workdir: PathBuf,
        loci_version: &str,
    ) -> Result<Manifest, SweepError> {
        if paths_per_task == 0 {
            return Err(SweepError::BadPlan(
                "--paths-per-task must be at least 1".into(),
            ));
        }
        if experiments.is_empty() {
            return Err(SweepError::BadPlan("no experiment to plan".into()));
        }
        let mut entries = Vec::with_capacity(experiments.len());
        let mut tasks = Vec::new();
        for (i, e) in experiments.iter().enumerate() {
            if !valid_id(&e.id) {
                return Err(SweepError::BadPlan(format!(
                    "experiment id {:?} cannot name a folder",
                    e.id
                )));
            }
            if experiments[..i].iter().any(|x| x.id == e.id) {
                return Err(SweepError::BadPlan(format!(
                    "experiment `{}` is given twice",
                    e.id
                )));
            }
            if e.path_count == 0 {
                return Err(SweepError::BadPlan(format!(
                    "experiment `{}`: its path file {} has no path",
                    e.id,
                    e.paths_file.display()
                )));
            }
            entries.push(ExperimentEntry {
                id: e.id.clone(),
                name: e.name.clone(),
                source: e.source.clone(),
                config_hash: e.config_hash.clone(),
                config_file: PathBuf::from("experiments").join(format!("{}.json", e.id)),
                paths_file: e.paths_file.clone(),
                paths_hash: e.paths_hash.clone(),
                path_count: e.path_count,
            });
            let mut start = 0;
            while start < e.path_count {
                let end = start.saturating_add(paths_per_task).min(e.path_count);
                tasks.push(TaskEntry {
                    index: tasks.len(),
                    experiment: e.id.clone(),
                    config_hash: e.config_hash.clone(),
                    paths: [start, end],
                    output: PathBuf::from("tasks")
                        .join(&e.id)
                        .join(format!("{start}-{end}")),
                });
                start = end;
            }
        }
        Ok(Manifest {
            format: MANIFEST_FORMAT.into(),
            version: MANIFEST_VERSION,
            loci_version: loci_version.into(),
            workdir,
            paths_per_task,
            experiments: entries,
            tasks,
        })
    }

    /// Reads `SWEEP/manifest.json` strictly and checks it was written by `loci_version`
    /// with this manifest layout.
    pub fn load(sweep: &Path, loci_version: &str) -> Result<Manifest, SweepError> {
        let path = sweep.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| {
            if source.kind() == std::io::ErrorKind::NotFound {
                SweepError::BadFile {
                    path: path.clone(),
                    message: "no manifest: plan the sweep first (`loci sweep plan EXPERIMENTS… -o SWEEP`)".into(),
                }
            } else {
                SweepError::Io {
                    path: path.clone(),
                    source,
                }
            }
        })?;
        // The format and versions first, so that another version's manifest is named as
        // such rather than as a schema error.
        let head: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| SweepError::BadFile {
                path: path.clone(),
                message: format!("not JSON: {e}"),
            })?;
        if head.get("format").and_then(|v| v.as_str()) != Some(MANIFEST_FORMAT) {
            return Err(SweepError::BadFile {
                path,
                message: format!("not a sweep manifest (`format` is not {MANIFEST_FORMAT:?})"),
            });
        }
        let planned = head
            .get("loci_version")
            .and_then(|v| v.as_str())
            .unwrap_or("?")
            .to_owned();
        let format_version = head
            .get("version")
            .and_then(|v| v.as_u64())
            .map_or(0, |v| u32::try_from(v).unwrap_or(u32::MAX));
        if planned != loci_version || format_version != MANIFEST_VERSION {
            return Err(SweepError::OtherVersion {
                path,
                planned,
                format_version,
                this: loci_version.into(),
            });
        }
        let m: Manifest = serde_json::from_str(&text).map_err(|e| SweepError::BadFile {
            path: path.clone(),
            message: e.to_string(),
        })?;
        m.check(&path)?;
        Ok(m)
    }

    /// Internal consistency: task indices 0.., tasks name known experiments with their
    /// hashes, ranges inside the path counts, outputs where the plan puts them.
    fn check(&self, path: &Path) -> Result<(), SweepError> {
        let bad = |message: String| SweepError::BadFile {
            path: path.to_owned(),
            message,
        };
        for e in &self.experiments {
            if !valid_id(&e.id) {
                return Err(bad(format!(
                    "experiment id {:?} cannot name a folder",
                    e.id
                )));
            }
        }
        for (i, t) in self.tasks.iter().enumerate() {
            if t.index != i {
                return Err(bad(format!("task {i} has index {}", t.index)));
            }
            let Some(e) = self.experiments.iter().find(|e| e.id == t.experiment) else {
                return Err(bad(format!(
                    "task {i} names unknown experiment `{}`",
                    t.experiment
                )));
            };
            if t.config_hash != e.config_hash
                || t.paths[0] >= t.paths[1]
                || t.paths[1] > e.path_count
            {
                return Err(bad(format!(
                    "task {i} does not fit experiment `{}` (hash {}, paths {}..{} of {})",
                    e.id, t.config_hash, t.paths[0], t.paths[1], e.path_count
                )));
            }
            let expect = PathBuf::from("tasks")
                .join(&e.id)
                .join(format!("{}-{}", t.paths[0], t.paths[1]));
            if t.output != expect {
                return Err(bad(format!(
                    "task {i}: output {} (expected {})",
                    t.output.display(),
                    expect.display()
                )));
            }
        }
        Ok(())
    }

    /// What differs between this plan and `other` (empty: the same plan).
    pub fn differences(&self, other: &Manifest) -> Vec<String> {
        let mut d = Vec::new();
        if self.paths_per_task != other.paths_per_task {
            d.push(format!(
                "paths per task {} (planned {})",
                other.paths_per_task, self.paths_per_task
            ));
        }
        if self.workdir != other.workdir {
            d.push(format!(
                "working directory {} (planned in {})",
                other.workdir.display(),
                self.workdir.display()
            ));
        }
        for e in &other.experiments {
            match self.experiments.iter().find(|x| x.id == e.id) {
                None => d.push(format!("new experiment `{}`", e.id)),
                Some(x) if x.config_hash != e.config_hash => d.push(format!(
                    "experiment `{}` changed (configuration hash {} → {})",
                    e.id, x.config_hash, e.config_hash
                )),
                Some(x) if x.paths_hash != e.paths_hash || x.path_count != e.path_count => d
                    .push(format!(
                        "experiment `{}`: its path file changed ({} paths, hash {} → {} paths, hash {})",
                        e.id, x.path_count, x.paths_hash, e.path_count, e.paths_hash
                    )),
                Some(_) => {}
            }
        }
        for x in &self.experiments {
            if !other.experiments.iter().any(|e| e.id == x.id) {
                d.push(format!("experiment `{}` missing", x.id));
            }
        }
        if d.is_empty()
            && self
                .experiments
                .iter()
                .map(|e| &e.id)
                .ne(other.experiments.iter().map(|e| &e.id))
        {
            d.push("experiments in another order".into());
        }
        d
    }

    /// The task with `index`.
    pub fn task(&self, sweep: &Path, index: usize) -> Result<&TaskEntry, SweepError> {
        self.tasks
            .get(index)
            .ok_or_else(|| SweepError::IndexOutOfRange {
                path: sweep.join(MANIFEST_FILE),
                index,
                count: self.tasks.len(),
            })
    }

    /// The experiment with `id`.
    pub fn experiment(&self, id: &str) -> Option<&ExperimentEntry> {
        self.experiments.iter().find(|e| e.id == id)
    }

    /// Writes the manifest and every experiment's configuration into `sweep` (atomically,
    /// configurations first, so a manifest on disk always has its configurations).
    pub fn save(&self, sweep: &Path, experiments: &[PlannedExperiment]) -> Result<(), SweepError> {
        let dir = sweep.join("experiments");
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        for e in experiments {
            let p = sweep.join("experiments").join(format!("{}.json", e.id));
            loci_core::io::write_atomically(&p, |w| {
                w.write_all(e.config_json.as_bytes())?;
                w.write_all(b"\n")
            })
            .map_err(io(&p))?;
        }
        for sub in ["tasks", "logs"] {
            let d = sweep.join(sub);
            std::fs::create_dir_all(&d).map_err(io(&d))?;
        }
        let p = sweep.join(MANIFEST_FILE);
        loci_core::io::write_json_atomically(&p, self).map_err(io(&p))
    }
}
