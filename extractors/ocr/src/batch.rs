//! Resumable batch reading: panoramas in, one JSONL record per panorama out — the records of
//! `loci extract` ([`loci_extractor_vlm::batch::ExtractRecord`]) with the read text added, so
//! that replay, `fit-sigma` and the statistics read OCR and VLM files alike.
//!
//! Invariants (those of the VLM batch): each record is one `write` of one line; a run first
//! cuts off a partial last line and skips every panorama with a record for the same model
//! and version; an unreadable, empty or non-2:1 image is a `failed` record naming the reason,
//! and the batch goes on.

use crate::extractor::{MODEL, NAME, OcrExtractor, ReadText};
use loci_extractor_vlm::batch::{
    self, BatchError, BatchSummary, ExtractRecord, PanoramaInput, Progress, quantile,
};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::Path;

/// Seconds per stage of one panorama.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageSeconds {
    /// Rendering the four views from the panorama.
    pub views_s: f64,
    /// Text detection.
    pub det_s: f64,
    /// Orientation.
    pub cls_s: f64,
    /// Recognition.
    pub rec_s: f64,
}

/// One output line: the common extraction record and what OCR adds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OcrRecord {
    /// The fields every extraction record has.
    #[serde(flatten)]
    pub base: ExtractRecord,
    /// Every line read (kept or not), with its view and box.
    #[serde(default)]
    pub texts: Vec<ReadText>,
    /// Seconds per stage.
    #[serde(default)]
    pub stage_s: StageSeconds,
}

/// OCR-specific statistics of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OcrRunStats {
    /// Lines read over the run.
    pub lines_read: usize,
    /// Lines that became annotations.
    pub lines_kept: usize,
    /// Median seconds per panorama of each stage.
    pub stage_median_s: StageSeconds,
}

/// Reads one panorama into its record.
pub fn read_one(x: &OcrExtractor, p: &PanoramaInput) -> OcrRecord {
    let mut r = OcrRecord {
        base: ExtractRecord::failed(p, NAME, MODEL, x.version()),
        texts: Vec::new(),
        stage_s: StageSeconds::default(),
    };
    let t = std::time::Instant::now();
    let pano = match loci_extractor_vlm::pinhole::Panorama::open(&p.path) {
        Ok(pano) => pano,
        Err(e) => {
            r.base.error = Some(e.to_string());
            return r;
        }
    };
    match x.read(&pano) {
        Ok(reading) => {
            r.base.latency_s = t.elapsed().as_secs_f64();
            let model_s = reading.timing.det_s + reading.timing.cls_s + reading.timing.rec_s;
            r.stage_s = StageSeconds {
                views_s: (r.base.latency_s - model_s).max(0.0),
                det_s: reading.timing.det_s,
                cls_s: reading.timing.cls_s,
                rec_s: reading.timing.rec_s,
            };
            r.base.status = "done".into();
            r.base.annotations = reading
                .to_annotations()
                .iter()
                .map(loci_core::WrittenAnnotation::from)
                .collect();
            r.texts = reading.texts;
        }
        Err(e) => {
            r.base.latency_s = t.elapsed().as_secs_f64();
            r.base.error = Some(e.to_string());
        }
    }
    r
}

/// Reads every panorama of `inputs` not in `skip`, appending one record each to `out`.
pub fn run_batch(
    x: &OcrExtractor,
    inputs: Vec<PanoramaInput>,
    skip: &HashSet<String>,
    out: &Path,
    progress: &dyn Progress,
) -> Result<(BatchSummary, OcrRunStats), BatchError> {
    let io = |source: std::io::Error| BatchError::Io {
        path: out.to_owned(),
        source,
    };
    let mut summary = BatchSummary {
        panoramas: inputs.len(),
        ..Default::default()
    };
    let (todo, skipped) = batch::to_do(inputs, skip);
    summary.skipped = skipped;
    let mut file = batch::open_for_append(out)?;
    let mut stats = OcrRunStats::default();
    let (mut latencies, mut stages) =
        (Vec::new(), [Vec::new(), Vec::new(), Vec::new(), Vec::new()]);
    for p in &todo {
        let record = read_one(x, p);
        batch::append_record(&mut file, out, &record, &|l| l)?;
        if record.base.status == "done" {
            summary.done += 1;
            latencies.push(record.base.latency_s);
            let s = record.stage_s;
            for (v, x) in stages
                .iter_mut()
                .zip([s.views_s, s.det_s, s.cls_s, s.rec_s])
            {
                v.push(x);
            }
            stats.lines_read += record.texts.len();
            stats.lines_kept += record.texts.iter().filter(|t| t.kept).count();
        } else {
            summary.failed += 1;
        }
        progress.record(&record.base, 0);
    }
    file.sync_all().map_err(io)?;
    summary.latency_median_s = quantile(&latencies, 0.5);
    summary.latency_p90_s = quantile(&latencies, 0.9);
    let m = |v: &[f64]| quantile(v, 0.5).unwrap_or(0.0);
    stats.stage_median_s = StageSeconds {
        views_s: m(&stages[0]),
        det_s: m(&stages[1]),
        cls_s: m(&stages[2]),
        rec_s: m(&stages[3]),
    };
    Ok((summary, stats))
}
