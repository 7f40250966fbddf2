//! The VLM teacher (paper §Approach C, Table II): for each panorama at a known position,
//! Set 1 (its annotations) and Set 2 (the distinct map bundles of its positive and
//! semi-positive patches) go to the teacher; its validated answer becomes correspondence
//! pairs in the matcher's pair format (positives from matches, hard and easy negatives from
//! the listed negatives), resumable like extraction.
//!
//! Two outputs: the pairs (JSONL, what `loci matcher train` reads) and a log with one record
//! per panorama (status, counts, usage, latency). A panorama's pairs are written in one
//! `write` before its log record; a panorama counts as done when either has it, so a kill
//! between the two neither loses nor duplicates pairs.

use crate::answer::TeacherAnswer;
use crate::backend::{Usage, VlmRequest};
use crate::batch::{BatchError, cut_partial_line, io, quantile};
use crate::client::VlmClient;
use crate::extract::ask;
use crate::prompt::Prompt;
use loci_core::TagBundle;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::io::Write;
use std::path::Path;
use std::sync::Arc;

/// One Set 2 entry: a distinct map bundle and the OSM elements carrying it.
#[derive(Clone, Debug, PartialEq)]
pub struct MapEntry {
    /// The tags.
    pub tags: TagBundle,
    /// `node/123`, `way/456`, … (for inspection).
    pub osm: Vec<String>,
}

/// One panorama to label.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelTask {
    /// Panorama id.
    pub panorama_id: String,
    /// Set 1: the panorama's annotations.
    pub set_1: Vec<TagBundle>,
    /// Set 2: nearby map bundles.
    pub set_2: Vec<MapEntry>,
}

/// One log line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LabelRecord {
    /// Panorama id.
    pub panorama_id: String,
    /// `done` or `failed`.
    pub status: String,
    /// Set sizes.
    pub set_1: usize,
    /// Set sizes.
    pub set_2: usize,
    /// Pairs written.
    pub positives: usize,
    /// Hard negatives written.
    pub hard_negatives: usize,
    /// Easy negatives written.
    pub easy_negatives: usize,
    /// Teacher model.
    pub model: String,
    /// Prompt version.
    pub prompt_version: String,
    /// Tokens.
    pub usage: Usage,
    /// Seconds.
    pub latency_s: f64,
    /// HTTP attempts.
    pub http_attempts: u32,
    /// Answers asked for.
    pub answer_attempts: u32,
    /// Why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

fn tag_map(b: &TagBundle) -> BTreeMap<String, String> {
    b.iter()
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// The pair lines of one answer (matcher pair format plus ids and the uniqueness score).
pub fn pairs_of(
    task: &LabelTask,
    answer: &TeacherAnswer,
    model: &str,
    prompt_version: &str,
) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    for m in &answer.matches {
        let Some(pano) = task.set_1.get(m.set_1_id - 1) else {
            continue;
        };
        let mut push = |j: usize, label: u8, difficulty: &str| {
            if let Some(e) = task.set_2.get(j - 1) {
                out.push(serde_json::json!({
                    "pano_tags": tag_map(pano),
                    "map_tags": tag_map(&e.tags),
                    "label": label,
                    "difficulty": difficulty,
                    "pano_id": task.panorama_id,
                    "set_1_id": m.set_1_id,
                    "set_2_id": j,
                    "uniqueness_score": m.uniqueness_score,
                    "map_osm": e.osm,
                    "teacher_model": model,
                    "prompt_version": prompt_version,
                }));
            }
        };
        for &j in &m.set_2_matches {
            push(j, 1, "positive");
        }
        for n in &m.negatives {
            push(n.set_2_id, 0, &n.difficulty);
        }
    }
    out
}

/// The panoramas already labelled by `model` with `prompt_version` (in the log — failed
/// ones only unless `retry_failed` — or with pairs in the pair file); partial last lines
/// of both files are cut off first.
pub fn resume_label(
    pairs: &Path,
    log: &Path,
    model: &str,
    prompt_version: &str,
    retry_failed: bool,
) -> Result<HashSet<String>, BatchError> {
    let mut done = HashSet::new();
    for (path, is_log) in [(log, true), (pairs, false)] {
        let format = if is_log {
            crate::batch::LABEL_LOG_RECORDS
        } else {
            crate::batch::PAIR_RECORDS
        };
        let (text, _) = cut_partial_line(path, format)?;
        for (n, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let v: serde_json::Value =
                serde_json::from_str(line).map_err(|e| BatchError::BadLine {
                    path: path.to_owned(),
                    line: n + 1,
                    message: format!("not a JSON record: {e}"),
                })?;
            let (m, pv, id) = if is_log {
                (&v["model"], &v["prompt_version"], &v["panorama_id"])
            } else {
                (&v["teacher_model"], &v["prompt_version"], &v["pano_id"])
            };
            if m.as_str() != Some(model) || pv.as_str() != Some(prompt_version) {
                continue;
            }
            if is_log && retry_failed && v["status"] == "failed" {
                continue;
            }
            if let Some(id) = id.as_str() {
                done.insert(id.to_owned());
            }
        }
    }
    Ok(done)
}

/// Totals of a labelling run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LabelSummary {
    /// Panoramas labelled now.
    pub done: usize,
    /// Panoramas failed now.
    pub failed: usize,
    /// Skipped: already labelled.
    pub skipped: usize,
    /// Positive pairs written.
    pub positives: usize,
    /// Hard negatives written.
    pub hard_negatives: usize,
    /// Easy negatives written.
    pub easy_negatives: usize,
    /// Tokens.
    pub usage: Usage,
    /// Median seconds per panorama.
    pub latency_median_s: Option<f64>,
    /// 90th percentile.
    pub latency_p90_s: Option<f64>,
}

/// The teacher's question for `task`: Set 1, Set 2's tag sets, the answer schema.
fn teacher_request(prompt: &Prompt, task: &LabelTask) -> VlmRequest {
    VlmRequest {
        prompt: prompt.render_teacher(
            &task.set_1,
            &task
                .set_2
                .iter()
                .map(|e| e.tags.clone())
                .collect::<Vec<_>>(),
        ),
        images: Vec::new(),
        schema: prompt.schema().clone(),
        feedback: Vec::new(),
    }
}

/// The log record of `task` before its answer is counted (status `failed`, no pairs).
fn failed_record(
    task: &LabelTask,
    asked: &crate::extract::Asked<TeacherAnswer>,
    latency_s: f64,
    model: &str,
    prompt_version: &str,
) -> LabelRecord {
    LabelRecord {
        panorama_id: task.panorama_id.clone(),
        status: "failed".into(),
        set_1: task.set_1.len(),
        set_2: task.set_2.len(),
        positives: 0,
        hard_negatives: 0,
        easy_negatives: 0,
        model: model.to_owned(),
        prompt_version: prompt_version.into(),
        usage: asked.usage,
        latency_s,
        http_attempts: asked.http_attempts,
        answer_attempts: asked.answer_attempts,
        error: asked.error.clone(),
    }
}

/// Labels every task not in `skip`; appends pairs to `pairs` and records to `log`.
pub async fn run_label(
    client: Arc<VlmClient>,
    prompt: Arc<Prompt>,
    tasks: Vec<LabelTask>,
    skip: &HashSet<String>,
    pairs: &Path,
    log: &Path,
    progress: Arc<dyn Fn(&LabelRecord) + Send + Sync>,
) -> Result<LabelSummary, BatchError> {
    let open = |p: &Path| {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(p)
            .map_err(io(p))
    };
    let (mut pf, mut lf) = (open(pairs)?, open(log)?);
    let mut summary = LabelSummary::default();
    let todo: Vec<LabelTask> = tasks
        .into_iter()
        .filter(|t| {
            let s = skip.contains(&t.panorama_id);
            summary.skipped += usize::from(s);
            !s
        })
        .collect();
    let window = client.config().max_in_flight * 2;
    let mut queue = todo.into_iter();
    let mut set = tokio::task::JoinSet::new();
    let mut latencies = Vec::new();
    loop {
        while set.len() < window {
            let Some(task) = queue.next() else { break };
            let (client, prompt) = (client.clone(), prompt.clone());
            set.spawn(async move {
                let req = teacher_request(&prompt, &task);
                let (n1, n2) = (task.set_1.len(), task.set_2.len());
                let t = std::time::Instant::now();
                let asked = ask(&client, req, |text| TeacherAnswer::parse(text, n1, n2)).await;
                (task, asked, t.elapsed().as_secs_f64(), prompt)
            });
        }
        let Some(joined) = set.join_next().await else {
            break;
        };
        let (task, asked, latency_s, prompt) = joined.map_err(|e| BatchError::Io {
            path: log.to_owned(),
            source: std::io::Error::other(format!("a labelling task failed: {e}")),
        })?;
        let cfg = client.config();
        let mut rec = failed_record(&task, &asked, latency_s, &cfg.model, prompt.version());
        if let Some(a) = &asked.answer {
            let lines = pairs_of(&task, a, &cfg.model, prompt.version());
            for l in &lines {
                match l["difficulty"].as_str() {
                    Some("positive") => rec.positives += 1,
                    Some("hard") => rec.hard_negatives += 1,
                    _ => rec.easy_negatives += 1,
                }
            }
            let mut text = String::new();
            for l in &lines {
                text.push_str(&client.redact_line(l.to_string()));
                text.push('\n');
            }
            pf.write_all(text.as_bytes()).map_err(io(pairs))?;
            pf.flush().map_err(io(pairs))?;
            rec.status = "done".into();
            latencies.push(latency_s);
        }
        let line = client.redact_line(serde_json::to_string(&rec).unwrap_or_default()) + "\n";
        lf.write_all(line.as_bytes()).map_err(io(log))?;
        lf.flush().map_err(io(log))?;
        if rec.status == "done" {
            summary.done += 1;
        } else {
            summary.failed += 1;
        }
        summary.positives += rec.positives;
        summary.hard_negatives += rec.hard_negatives;
        summary.easy_negatives += rec.easy_negatives;
        summary.usage += rec.usage;
        progress(&rec);
    }
    summary.latency_median_s = quantile(&latencies, 0.5);
    summary.latency_p90_s = quantile(&latencies, 0.9);
    Ok(summary)
}
