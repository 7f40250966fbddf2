//! Resumable batch extraction: panoramas in, one JSONL record per panorama out.
//!
//! Invariants: each record is written whole, as one `write` of one line, by one writer; a
//! run starts by cutting off a partial last line (what a killed run can leave) and skipping
//! every panorama that already has a record for the same model and prompt version, so a
//! kill -9 loses nothing answered and a rerun duplicates nothing. Failed records are final
//! too unless `retry_failed` is set (then a later done record supersedes them on reading).

use crate::answer::{DistantAnswer, LandmarkAnswer};
use crate::backend::Usage;
use crate::client::VlmClient;
use crate::extract::{ViewOptions, encode_views, extract};
use crate::pinhole::Panorama;
use crate::prompt::Prompt;
use loci_core::{Annotation, WrittenAnnotation};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

mod inputs;
pub use inputs::{PanoramaInput, list_panoramas};

/// Errors of a batch (per-panorama failures are records, not errors).
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A line of a panorama list or of an existing output is malformed.
    #[error("{}:{line}: {message}", path.display())]
    BadLine {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// No panoramas.
    #[error("{}: no panoramas found (a directory of `<id>,<lat>,<lon>,.jpg` files or a CSV `path,lat,lon`)", path.display())]
    Empty {
        /// The input.
        path: PathBuf,
    },
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> BatchError + '_ {
    move |source| BatchError::Io {
        path: path.to_owned(),
        source,
    }
}

/// One output line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExtractRecord {
    /// Panorama id.
    pub panorama_id: String,
    /// Latitude, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lat_deg: Option<f64>,
    /// Longitude, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lon_deg: Option<f64>,
    /// `done` or `failed`.
    pub status: String,
    /// The annotations, pruned to the vocabulary (empty when failed): plain tag objects, or
    /// with `range`/`bearing_deg` for far ones ([`WrittenAnnotation`]).
    pub annotations: Vec<WrittenAnnotation>,
    /// The answer's place type.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub location_type: Option<String>,
    /// The answer's landmarks as given (confidence, boxes, descriptions, unpruned tags).
    #[serde(default)]
    pub landmarks: Vec<LandmarkAnswer>,
    /// The answer's distant landmarks as given (`prompts/extraction/v2`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub distant_landmarks: Vec<DistantAnswer>,
    /// `key=value` tags dropped for being outside the vocabulary.
    #[serde(default)]
    pub dropped_tags: Vec<String>,
    /// Numbers the answer gave as strings, read as numbers (`path: "90" read as 90`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub normalised: Vec<String>,
    /// Backend kind.
    pub backend: String,
    /// Model name.
    pub model: String,
    /// Prompt version.
    pub prompt_version: String,
    /// Tokens used.
    pub usage: Usage,
    /// Seconds from the first request to the last answer.
    pub latency_s: f64,
    /// HTTP attempts.
    pub http_attempts: u32,
    /// Answers asked for.
    pub answer_attempts: u32,
    /// Why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The panorama image.
    pub image: PathBuf,
}

impl ExtractRecord {
    /// The record of `p` before its extraction: `failed`, no annotations, no error yet (the
    /// extraction fills it in).
    pub fn failed(p: &PanoramaInput, backend: &str, model: &str, version: &str) -> ExtractRecord {
        ExtractRecord {
            panorama_id: p.id.clone(),
            lat_deg: p.lat_deg,
            lon_deg: p.lon_deg,
            status: "failed".into(),
            annotations: Vec::new(),
            location_type: None,
            landmarks: Vec::new(),
            distant_landmarks: Vec::new(),
            dropped_tags: Vec::new(),
            normalised: Vec::new(),
            backend: backend.into(),
            model: model.into(),
            prompt_version: version.into(),
            usage: Usage::default(),
            latency_s: 0.0,
            http_attempts: 0,
            answer_attempts: 0,
            error: None,
            image: p.path.clone(),
        }
    }
}

/// Which records a JSONL output of ours holds, so that only such a file is appended to or has
/// a torn last line cut off: a file given by mistake as the output (a map, a path file, the
/// JSONL of another command) is refused and left as it was.
#[derive(Clone, Copy, Debug)]
pub struct RecordFormat {
    /// What the records are, for messages (`annotation records of loci extract`).
    pub what: &'static str,
    /// Keys every record has.
    pub required: &'static [&'static str],
    /// Keys a record may start with as we write it (a torn last line must start with
    /// `{"KEY"`, one of these).
    pub first_keys: &'static [&'static str],
}

/// The records of `loci extract` (VLM and OCR: [`ExtractRecord`]).
pub const EXTRACT_RECORDS: RecordFormat = RecordFormat {
    what: "annotation records of loci extract",
    required: &["panorama_id", "status"],
    first_keys: &["panorama_id"],
};

/// The log of `loci label` (`<pairs>.log.jsonl`, one [`crate::label::LabelRecord`] per
/// panorama).
pub const LABEL_LOG_RECORDS: RecordFormat = RecordFormat {
    what: "label log records of loci label",
    required: &["panorama_id", "status"],
    first_keys: &["panorama_id"],
};

/// The pair file of `loci label` (the matcher's pair format).
pub const PAIR_RECORDS: RecordFormat = RecordFormat {
    what: "matcher pairs of loci label",
    required: &["pano_tags", "map_tags", "label"],
    first_keys: &[
        "difficulty",
        "label",
        "map_osm",
        "map_tags",
        "pano_id",
        "pano_tags",
        "prompt_version",
        "set_1_id",
        "set_2_id",
        "teacher_model",
        "uniqueness_score",
    ],
};

/// Reads a JSONL file of `format` that a killed run may have left with a partial last line,
/// cuts that line off on disk, and returns the whole lines and the number of bytes cut (a
/// missing file is empty). A file that is not recognisably of `format` is refused untouched.
pub fn cut_partial_line(path: &Path, format: RecordFormat) -> Result<(String, u64), BatchError> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((String::new(), 0)),
        Err(e) => return Err(io(path)(e)),
    };
    let whole = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    check_records_file(path, &bytes, whole, format)?;
    if whole < bytes.len() {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io(path))?;
        f.set_len(whole as u64).map_err(io(path))?;
        f.sync_all().map_err(io(path))?;
    }
    Ok((
        String::from_utf8_lossy(&bytes[..whole]).into_owned(),
        (bytes.len() - whole) as u64,
    ))
}

/// Refuses to touch a file that is not a JSONL file of `format`: every whole line (up to
/// `whole`) must be a JSON object with the format's keys, and a last line without its newline
/// must be either such a record or the start of one as we write it (`{"KEY"…` with a first
/// key of the format) — so that appending to (or cutting the tail of) a map, a path file as
/// `json.dump` writes it, another command's JSONL or any other file given by mistake as the
/// output is an error naming it, and the file is left as it was.
fn check_records_file(
    path: &Path,
    bytes: &[u8],
    whole: usize,
    format: RecordFormat,
) -> Result<(), BatchError> {
    let refuse = |line: usize, what: String| BatchError::BadLine {
        path: path.to_owned(),
        line,
        message: format!(
            "{what}: this is not a file of {}; refusing to append to it (choose another output)",
            format.what
        ),
    };
    let Ok(text) = std::str::from_utf8(&bytes[..whole]) else {
        let line = bytes[..whole]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            .max(1);
        return Err(refuse(line, "not UTF-8 text".into()));
    };
    let missing_key = |v: &serde_json::Value| format.required.iter().find(|k| v.get(**k).is_none());
    for (n, line) in text.lines().enumerate() {
        let line = line.trim_start_matches('\u{feff}');
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<serde_json::Value>(line) {
            Ok(v) if v.is_object() => {
                if let Some(k) = missing_key(&v) {
                    return Err(refuse(n + 1, format!("a record without `{k}`")));
                }
            }
            Ok(_) => return Err(refuse(n + 1, "a line that is not a JSON object".into())),
            Err(e) => return Err(refuse(n + 1, format!("not JSON ({e})"))),
        }
    }
    let line = text.lines().count() + 1;
    let Ok(tail) = std::str::from_utf8(&bytes[whole..]) else {
        return Err(refuse(line, "a last line that is not UTF-8 text".into()));
    };
    let tail = tail.trim_start_matches('\u{feff}').trim_start();
    if tail.is_empty() {
        return Ok(());
    }
    match serde_json::from_str::<serde_json::Value>(tail) {
        // A whole JSON document without its newline: ours only if it is one of our records.
        Ok(v) => match missing_key(&v) {
            Some(k) if v.is_object() => Err(refuse(line, format!("a last record without `{k}`"))),
            Some(_) => Err(refuse(line, "a last line that is not a JSON object".into())),
            None => Ok(()),
        },
        Err(_) => {
            let ours = format.first_keys.iter().any(|k| {
                let start = format!("{{\"{k}\"");
                start.starts_with(tail) || tail.starts_with(&start)
            });
            if ours {
                Ok(())
            } else {
                Err(refuse(
                    line,
                    "a last line that is not the start of one of its records".into(),
                ))
            }
        }
    }
}

/// What an existing output says before a run.
#[derive(Clone, Debug, Default)]
pub struct Resume {
    /// Panorama ids to skip.
    pub skip: HashSet<String>,
    /// Bytes of a partial last line that were cut off.
    pub cut_bytes: u64,
    /// Records already in the file.
    pub records: usize,
}

/// Reads an existing output (cutting off a partial last line) and lists the panoramas that
/// have a record for `model` and `prompt_version` (done ones, and failed ones unless
/// `retry_failed`).
pub fn resume(
    out: &Path,
    model: &str,
    prompt_version: &str,
    retry_failed: bool,
) -> Result<Resume, BatchError> {
    let mut r = Resume::default();
    let (text, cut) = cut_partial_line(out, EXTRACT_RECORDS)?;
    r.cut_bytes = cut;
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| BatchError::BadLine {
            path: out.to_owned(),
            line: n + 1,
            message: format!("not a JSON record: {e}"),
        })?;
        r.records += 1;
        let same = v["model"].as_str() == Some(model)
            && v["prompt_version"].as_str() == Some(prompt_version);
        let status = v["status"].as_str().unwrap_or("");
        if same
            && (status == "done" || (status == "failed" && !retry_failed))
            && let Some(id) = v["panorama_id"].as_str()
        {
            r.skip.insert(id.to_owned());
        }
    }
    Ok(r)
}

/// Receives the progress of a batch (called from the writer, in record order).
pub trait Progress: Send + Sync {
    /// A record was written; `in_flight` requests are on the wire.
    fn record(&self, record: &ExtractRecord, in_flight: usize);
}

/// Latency and token statistics of a run (paper §Runtime Statistics).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BatchSummary {
    /// Panoramas listed.
    pub panoramas: usize,
    /// Skipped: already in the output.
    pub skipped: usize,
    /// Done in this run.
    pub done: usize,
    /// Failed in this run.
    pub failed: usize,
    /// Tokens of this run.
    pub usage: Usage,
    /// Estimated cost, when prices are configured.
    pub cost: Option<f64>,
    /// Median seconds per panorama (answered ones).
    pub latency_median_s: Option<f64>,
    /// 90th percentile.
    pub latency_p90_s: Option<f64>,
    /// Median tokens (input + output) per answered panorama.
    pub tokens_per_panorama_median: Option<f64>,
    /// Mean tokens per answered panorama.
    pub tokens_per_panorama_mean: Option<f64>,
    /// Vocabulary-dropped tags, by key, over this run.
    pub dropped_keys: BTreeMap<String, usize>,
}

/// Statistics of every record of an output for one model and prompt version — the paper's
/// runtime statistics over the whole annotation set, however many runs it took.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FileStatistics {
    /// Done records.
    pub done: usize,
    /// Failed records.
    pub failed: usize,
    /// Tokens over all records.
    pub usage: Usage,
    /// Median seconds per answered panorama.
    pub latency_median_s: Option<f64>,
    /// 90th percentile.
    pub latency_p90_s: Option<f64>,
    /// Median tokens (input + output) per answered panorama.
    pub tokens_per_panorama_median: Option<f64>,
    /// Mean tokens per answered panorama.
    pub tokens_per_panorama_mean: Option<f64>,
    /// Mean annotations per answered panorama.
    pub annotations_per_panorama_mean: Option<f64>,
}

/// [`FileStatistics`] of `out` for `model` and `prompt_version` (the last record of each
/// panorama counts).
pub fn file_statistics(
    out: &Path,
    model: &str,
    prompt_version: &str,
) -> Result<FileStatistics, BatchError> {
    let text = std::fs::read_to_string(out).map_err(io(out))?;
    let mut last: BTreeMap<String, ExtractRecord> = BTreeMap::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let r: ExtractRecord = serde_json::from_str(line).map_err(|e| BatchError::BadLine {
            path: out.to_owned(),
            line: n + 1,
            message: format!("not an extraction record: {e}"),
        })?;
        if r.model == model && r.prompt_version == prompt_version {
            last.insert(r.panorama_id.clone(), r);
        }
    }
    let mut s = FileStatistics::default();
    let (mut lat, mut tok, mut anns) = (Vec::new(), Vec::new(), 0usize);
    for r in last.values() {
        s.usage += r.usage;
        if r.status == "done" {
            s.done += 1;
            lat.push(r.latency_s);
            tok.push((r.usage.input_tokens + r.usage.output_tokens) as f64);
            anns += r.annotations.len();
        } else {
            s.failed += 1;
        }
    }
    s.latency_median_s = quantile(&lat, 0.5);
    s.latency_p90_s = quantile(&lat, 0.9);
    s.tokens_per_panorama_median = quantile(&tok, 0.5);
    s.tokens_per_panorama_mean =
        (!tok.is_empty()).then(|| tok.iter().sum::<f64>() / tok.len() as f64);
    s.annotations_per_panorama_mean = (s.done > 0).then(|| anns as f64 / s.done as f64);
    Ok(s)
}

/// The q-quantile (nearest rank) of `v`.
pub fn quantile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let i = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    Some(s[i])
}

/// The panoramas of `inputs` not in `skip`, and how many were skipped.
pub fn to_do(inputs: Vec<PanoramaInput>, skip: &HashSet<String>) -> (Vec<PanoramaInput>, usize) {
    let n = inputs.len();
    let todo: Vec<PanoramaInput> = inputs
        .into_iter()
        .filter(|p| !skip.contains(&p.id))
        .collect();
    let skipped = n - todo.len();
    (todo, skipped)
}

/// Opens `out` for appending records (created when missing).
pub fn open_for_append(out: &Path) -> Result<std::fs::File, BatchError> {
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out)
        .map_err(io(out))
}

/// Appends `record` to `file` (the output `out`) as one line in one `write`, flushed, after
/// `redact` (the VLM client's `redact_line`; the identity where there is no secret).
pub fn append_record(
    file: &mut std::fs::File,
    out: &Path,
    record: &impl Serialize,
    redact: &dyn Fn(String) -> String,
) -> Result<(), BatchError> {
    let line = serde_json::to_string(record).map_err(|e| io(out)(std::io::Error::other(e)))?;
    let mut line = redact(line);
    line.push('\n');
    file.write_all(line.as_bytes()).map_err(io(out))?;
    file.flush().map_err(io(out))
}

/// The image of a panorama for a live extractor: its own path, else the file of its id in
/// `images` (from a panorama directory); the error says how to give one.
pub fn image_of<'a>(
    panorama: &'a loci_core::Panorama,
    images: &'a std::collections::HashMap<String, PathBuf>,
    how: &str,
) -> Result<&'a PathBuf, String> {
    panorama
        .image_path
        .as_ref()
        .or_else(|| images.get(&panorama.id))
        .ok_or_else(|| {
            format!(
                "panorama {}: no image (give the run's pictures, `--panorama-dir` / `panoramas`, or {how})",
                panorama.id
            )
        })
}

/// Extracts every panorama of `inputs` not in `skip`, appending to `out`.
pub async fn run_batch(
    client: Arc<VlmClient>,
    prompt: Arc<Prompt>,
    inputs: Vec<PanoramaInput>,
    skip: &HashSet<String>,
    out: &Path,
    views: ViewOptions,
    progress: Arc<dyn Progress>,
) -> Result<BatchSummary, BatchError> {
    let mut summary = BatchSummary {
        panoramas: inputs.len(),
        ..Default::default()
    };
    let (todo, skipped) = to_do(inputs, skip);
    summary.skipped = skipped;
    let mut file = open_for_append(out)?;
    // Views are rendered just ahead of the requests: at most twice the in-flight limit of
    // panoramas are between reading and writing.
    let window = client.config().max_in_flight * 2;
    let mut tasks = tokio::task::JoinSet::new();
    let mut queue = todo.into_iter();
    let (mut latencies, mut tokens) = (Vec::new(), Vec::new());
    loop {
        while tasks.len() < window {
            let Some(p) = queue.next() else { break };
            let (client, prompt) = (client.clone(), prompt.clone());
            tasks.spawn(one(client, prompt, p, views));
        }
        let Some(joined) = tasks.join_next().await else {
            break;
        };
        let record = match joined {
            Ok(r) => r,
            // A task that panicked: nothing to write for it is worse than stopping.
            Err(e) => {
                return Err(BatchError::Io {
                    path: out.to_owned(),
                    source: std::io::Error::other(format!("an extraction task failed: {e}")),
                });
            }
        };
        append_record(&mut file, out, &record, &|l| client.redact_line(l))?;
        if record.status == "done" {
            summary.done += 1;
            latencies.push(record.latency_s);
            tokens.push((record.usage.input_tokens + record.usage.output_tokens) as f64);
        } else {
            summary.failed += 1;
        }
        summary.usage += record.usage;
        for t in &record.dropped_tags {
            let k = t.split('=').next().unwrap_or("").to_owned();
            *summary.dropped_keys.entry(k).or_default() += 1;
        }
        progress.record(&record, client.in_flight());
    }
    file.sync_all().map_err(io(out))?;
    summary.cost = client.config().cost(summary.usage);
    summary.latency_median_s = quantile(&latencies, 0.5);
    summary.latency_p90_s = quantile(&latencies, 0.9);
    summary.tokens_per_panorama_median = quantile(&tokens, 0.5);
    summary.tokens_per_panorama_mean =
        (!tokens.is_empty()).then(|| tokens.iter().sum::<f64>() / tokens.len() as f64);
    Ok(summary)
}

async fn one(
    client: Arc<VlmClient>,
    prompt: Arc<Prompt>,
    p: PanoramaInput,
    views: ViewOptions,
) -> ExtractRecord {
    let cfg = client.config();
    let mut record = ExtractRecord::failed(&p, cfg.backend.name(), &cfg.model, prompt.version());
    let path = p.path.clone();
    let images = tokio::task::spawn_blocking(move || {
        Panorama::open(&path).and_then(|pano| encode_views(&pano, &views))
    })
    .await;
    let images = match images {
        Ok(Ok(i)) => i,
        Ok(Err(e)) => {
            record.error = Some(e.to_string());
            return record;
        }
        Err(e) => {
            record.error = Some(format!("rendering the views failed: {e}"));
            return record;
        }
    };
    let t = std::time::Instant::now();
    let x = extract(&client, &prompt, images).await;
    record.latency_s = t.elapsed().as_secs_f64();
    record.usage = x.usage;
    record.http_attempts = x.http_attempts;
    record.answer_attempts = x.answer_attempts;
    record.error = x.error;
    if let Some(a) = x.answer {
        record.status = "done".into();
        record.location_type = Some(a.location_type.clone());
        record.normalised = a.normalised.clone();
        record.annotations = x
            .annotations
            .iter()
            .map(|a| {
                // Near annotations keep the paper's plain form (confidence in `landmarks`).
                let a = if a.is_near() {
                    Annotation::near(a.tags.clone(), None)
                } else {
                    a.clone()
                };
                WrittenAnnotation::from(&a)
            })
            .collect();
        record.landmarks = a.landmarks;
        record.distant_landmarks = a.distant_landmarks;
        record.dropped_tags = x.dropped.tags;
    }
    record
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vigor_names_and_csv_lists_are_read() {
        let dir = std::env::temp_dir().join(format!("loci-batch-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_default();
        for f in ["abc,60.17,24.94,.jpg", "other.png", "notes.txt"] {
            std::fs::write(dir.join(f), b"x").unwrap_or_default();
        }
        let l = list_panoramas(&dir).unwrap_or_default();
        assert_eq!(l.len(), 2);
        assert_eq!(
            (l[0].id.as_str(), l[0].lat_deg, l[0].lon_deg),
            ("abc", Some(60.17), Some(24.94))
        );
        assert_eq!((l[1].id.as_str(), l[1].lat_deg), ("other", None));
        let csv = dir.join("list.csv");
        std::fs::write(&csv, "path,lat,lon\nother.png,1.5,2.5\n").unwrap_or_default();
        let l = list_panoramas(&csv).unwrap_or_default();
        assert_eq!((l[0].id.as_str(), l[0].lat_deg), ("other", Some(1.5)));
        assert_eq!(l[0].path, dir.join("other.png"));
        std::fs::write(&csv, "path,lat,lon\nother.png,north,2.5\n").unwrap_or_default();
        let e = list_panoramas(&csv)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("list.csv:2") && e.contains("\"north\""), "{e}");
        // A partial last line is cut off; records of other prompt versions do not count.
        let out = dir.join("out.jsonl");
        std::fs::write(
            &out,
            "{\"panorama_id\":\"a\",\"status\":\"done\",\"model\":\"m\",\"prompt_version\":\"p\"}\n{\"panorama_id\":\"b\",\"status\":\"failed\",\"model\":\"m\",\"prompt_version\":\"p\"}\n{\"panorama_id\":\"c\",\"status\":\"done\",\"model\":\"m\",\"prompt_version\":\"q\"}\n{\"panorama_id\":\"d\",\"sta",
        )
        .unwrap_or_default();
        let r = resume(&out, "m", "p", false).unwrap_or_default();
        assert_eq!(r.cut_bytes, 23);
        assert_eq!(r.records, 3);
        let mut skip: Vec<_> = r.skip.into_iter().collect();
        skip.sort();
        assert_eq!(skip, vec!["a", "b"]);
        assert!(
            std::fs::read_to_string(&out)
                .unwrap_or_default()
                .ends_with("\"q\"}\n")
        );
        let r = resume(&out, "m", "p", true).unwrap_or_default();
        assert_eq!(r.skip.len(), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_file_that_is_not_a_record_file_is_never_cut_or_appended_to() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        for (name, bytes) in [
            ("map.lmap", b"LMAP\x00\x01\x02binary\xff\xfe".to_vec()),
            ("notes.txt", b"line one\nline two\npartial".to_vec()),
            ("array.json", b"[1, 2, 3]\n".to_vec()),
            (
                "tail.jsonl",
                b"{\"panorama_id\": \"a\", \"status\": \"done\"}\nGARBAGE".to_vec(),
            ),
            // Issue 28 item 7: a path file as `json.dump` writes it (no final newline) is a
            // whole JSON document, not a torn record; other JSONL is not ours either.
            (
                "paths.json",
                b"{\"frame\": {\"origin\": [60.1, 24.9]}, \"paths\": []}".to_vec(),
            ),
            ("other.jsonl", b"{\"id\": 1}\n{\"id\": 2}\n".to_vec()),
            (
                "pairs.jsonl",
                b"{\"pano_tags\": {}, \"map_tags\": {}, \"label\": 1}\n".to_vec(),
            ),
            ("torn-other.jsonl", b"{\"id\": 1}\n{\"id\": ".to_vec()),
        ] {
            let p = dir.path().join(name);
            std::fs::write(&p, &bytes).unwrap_or_else(|e| panic!("{e}"));
            let e = cut_partial_line(&p, EXTRACT_RECORDS)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(
                e.contains("refusing to append") && e.contains(name),
                "{name}: {e}"
            );
            assert_eq!(
                std::fs::read(&p).unwrap_or_default(),
                bytes,
                "{name} was modified"
            );
        }
        // A killed run's partial record is still cut (torn anywhere, even inside its first
        // key), and one that lost only its newline too.
        let done = "{\"panorama_id\":\"a\",\"status\":\"done\"}\n";
        for tail in [
            "{\"panorama_id\":\"b\",\"sta",
            "{\"pano",
            "{",
            done.trim_end(),
        ] {
            let p = dir.path().join("ok.jsonl");
            std::fs::write(&p, format!("{done}{tail}")).unwrap_or_else(|e| panic!("{e}"));
            let (text, cut) =
                cut_partial_line(&p, EXTRACT_RECORDS).unwrap_or_else(|e| panic!("{tail}: {e}"));
            assert_eq!((text.as_str(), cut), (done, tail.len() as u64));
        }
        // The pair file's own format is its own.
        let p = dir.path().join("pairs.jsonl");
        let pair = "{\"difficulty\":\"positive\",\"label\":1,\"map_tags\":{},\"pano_tags\":{}}\n";
        std::fs::write(&p, format!("{pair}{{\"difficulty\":\"ha"))
            .unwrap_or_else(|e| panic!("{e}"));
        let (text, _) = cut_partial_line(&p, PAIR_RECORDS).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(text, pair);
    }

    #[test]
    fn quantiles_are_nearest_rank() {
        let v = [5.0, 1.0, 3.0, 2.0, 4.0, 6.0, 7.0, 8.0, 9.0, 10.0];
        assert_eq!(quantile(&v, 0.5), Some(5.0));
        assert_eq!(quantile(&v, 0.9), Some(9.0));
        assert_eq!(quantile(&[], 0.5), None);
    }
}
