//! `loci extract --backend ocr`: the offline OCR extractor over a set of panoramas, with the
//! VLM path's resumable records and statistics (latency and annotations per panorama).

use super::{ExtractArgs, write_json_atomically};
use anyhow::{Result, bail};
use loci_extractor_ocr::batch::{self as ocr_batch};
use loci_extractor_ocr::extractor::MODEL;
use loci_extractor_ocr::{NAME, OcrExtractor};
use loci_extractor_vlm::batch::{self, ExtractRecord, Progress};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Bar {
    bar: indicatif::ProgressBar,
    done: AtomicUsize,
    failed: AtomicUsize,
    annotations: AtomicUsize,
}

impl Progress for Bar {
    fn record(&self, r: &ExtractRecord, _in_flight: usize) {
        if r.status == "done" {
            self.done.fetch_add(1, Ordering::Relaxed);
            self.annotations
                .fetch_add(r.annotations.len(), Ordering::Relaxed);
        } else {
            self.failed.fetch_add(1, Ordering::Relaxed);
            self.bar.println(format!(
                "failed: {}: {}",
                r.panorama_id,
                r.error.as_deref().unwrap_or("unknown error")
            ));
        }
        self.bar.set_message(format!(
            "done {} · failed {} · {} annotations · last {:.2} s",
            self.done.load(Ordering::Relaxed),
            self.failed.load(Ordering::Relaxed),
            self.annotations.load(Ordering::Relaxed),
            r.latency_s
        ));
        self.bar.inc(1);
    }
}

pub fn run(a: ExtractArgs) -> Result<()> {
    // Flags of the VLM backends mean nothing here: refuse them rather than ignore them.
    let b = &a.backend;
    let vlm_only = [
        ("--config", b.config.is_some()),
        ("--base-url", b.base_url.is_some()),
        ("--model", b.model.is_some()),
        ("--api-key-env", b.api_key_env.is_some()),
        ("--temperature", b.temperature.is_some()),
        ("--thinking", b.thinking.is_some()),
        ("--no-json-schema", b.no_json_schema),
        ("--timeout-s", b.timeout_s.is_some()),
        ("--max-in-flight", b.max_in_flight.is_some()),
        ("--requests-per-minute", b.requests_per_minute.is_some()),
        ("--max-retries", b.max_retries.is_some()),
        ("--backoff-initial-s", b.backoff_initial_s.is_some()),
        ("--max-answer-retries", b.max_answer_retries.is_some()),
        ("--price-input-per-mtok", b.price_input_per_mtok.is_some()),
        ("--price-output-per-mtok", b.price_output_per_mtok.is_some()),
        ("--prompt-dir", a.prompt_dir.is_some()),
    ];
    let given: Vec<&str> = vlm_only
        .iter()
        .filter(|(_, set)| *set)
        .map(|(f, _)| *f)
        .collect();
    if !given.is_empty() {
        bail!(
            "--backend ocr reads text offline; {} {} VLM flags (the OCR extractor takes --view-px and the --ocr-* flags)",
            given.join(", "),
            if given.len() == 1 { "is a" } else { "are" }
        );
    }
    let options = a.ocr.options(None, a.view_px);
    let inputs = batch::list_panoramas(&a.panoramas)?;
    // Every check that can fail does so before the first panorama.
    let x = OcrExtractor::new(options, &loci_registry::models::models_dir())?;
    let (resume, todo) =
        super::resume_and_report(&a.output, &inputs, MODEL, x.version(), a.retry_failed)?;
    let bar = loci_run::progress::status_bar(todo as u64, "extract");
    let progress = Bar {
        bar: bar.clone(),
        done: AtomicUsize::new(0),
        failed: AtomicUsize::new(0),
        annotations: AtomicUsize::new(0),
    };
    let (summary, stats) = ocr_batch::run_batch(&x, inputs, &resume.skip, &a.output, &progress)?;
    bar.finish_and_clear();
    let file = batch::file_statistics(&a.output, MODEL, x.version())?;
    let path = PathBuf::from(format!("{}.summary.json", a.output.display()));
    let json = serde_json::json!({
        "backend": NAME,
        "model": MODEL,
        "prompt_version": x.version(),
        "options": x.options(),
        "output": a.output,
        "this_run": summary,
        "ocr": stats,
        "file": file,
    });
    write_json_atomically(&path, &json)?;
    let f = |x: Option<f64>| x.map_or("–".into(), |v| format!("{v:.2}"));
    let s = stats.stage_median_s;
    eprintln!(
        "extract: this run {} done, {} failed, {} skipped; {} lines read, {} became annotations; median s per panorama: views {:.3}, detection {:.3}, orientation {:.3}, recognition {:.3}",
        summary.done,
        summary.failed,
        summary.skipped,
        stats.lines_read,
        stats.lines_kept,
        s.views_s,
        s.det_s,
        s.cls_s,
        s.rec_s
    );
    eprintln!(
        "extract: {} holds {} done and {} failed for {MODEL} / {}; latency per panorama median {} s, p90 {} s; annotations per panorama {}",
        a.output.display(),
        file.done,
        file.failed,
        x.version(),
        f(file.latency_median_s),
        f(file.latency_p90_s),
        f(file.annotations_per_panorama_mean),
    );
    eprintln!("extract: summary in {}", path.display());
    super::fail_if_all_failed(summary.done, summary.failed, &a.output)
}
