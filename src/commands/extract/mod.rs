//! `loci extract`: VLM landmark extraction over a set of panoramas, resumable, with the
//! paper's runtime statistics (§Runtime Statistics) at the end.

mod ocr;

use anyhow::{Context, Result};
use clap::Args;
use loci_extractor_vlm::backend::BackendKind;
use loci_extractor_vlm::batch::{self, ExtractRecord, Progress};
use loci_extractor_vlm::client::{BackendConfig, VlmClient};
use loci_extractor_vlm::extract::ViewOptions;
use loci_extractor_vlm::prompt::{Prompt, Stage};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

/// The backend options shared by `extract` and `label`; flags override the config file.
#[derive(Args, Clone, Debug)]
pub struct BackendArgs {
    /// A backend config file (JSON object with the keys of the flags below, snake_case; see
    /// README). Flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Backend: `openai-compatible`, `gemini`, `ocr` (offline text reading through ONNX
    /// Runtime, no server: `loci extract` only, see the `--ocr-*` flags), or a config file
    /// (`FILE.json`, as `--config`).
    #[arg(long)]
    pub backend: Option<String>,
    /// Base URL (default: the backend's public API).
    #[arg(long)]
    pub base_url: Option<String>,
    /// Model name.
    #[arg(long)]
    pub model: Option<String>,
    /// Environment variable holding the API key (the key itself is never an option).
    #[arg(long)]
    pub api_key_env: Option<String>,
    /// Sampling temperature.
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub temperature: Option<f64>,
    /// Thinking level (`minimal`, `low`, `medium`, `high`).
    #[arg(long)]
    pub thinking: Option<String>,
    /// Do not send the answer schema as a constraint (for servers that reject it).
    #[arg(long)]
    pub no_json_schema: bool,
    /// Per-request timeout, seconds (default 120; at most 3600).
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub timeout_s: Option<f64>,
    /// Most requests in flight (default 4; 1–1024).
    #[arg(long)]
    pub max_in_flight: Option<usize>,
    /// Most requests started per minute (default: no limit; 0.001–1000000).
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub requests_per_minute: Option<f64>,
    /// Retries of a request after a transient failure (default 5; 0–100).
    #[arg(long)]
    pub max_retries: Option<u32>,
    /// First retry backoff, seconds (default 1; doubles, ±50 % jitter; 0–3600).
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub backoff_initial_s: Option<f64>,
    /// Times an invalid answer is sent back with its error (default 2; 0–100).
    #[arg(long)]
    pub max_answer_retries: Option<u32>,
    /// Price per million input tokens (cost estimate).
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub price_input_per_mtok: Option<f64>,
    /// Price per million output tokens.
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub price_output_per_mtok: Option<f64>,
}

impl BackendArgs {
    /// The config file merged with the flags.
    pub fn config(&self) -> Result<BackendConfig> {
        // `--backend FILE.json` names a config file, like `--config`.
        let (backend, config) = match &self.backend {
            Some(b) if b.ends_with(".json") || std::path::Path::new(b).is_file() => {
                if self.config.is_some() {
                    anyhow::bail!("--backend {b} is a config file and --config gives another");
                }
                (None, Some(PathBuf::from(b)))
            }
            _ => (self.backend.clone(), self.config.clone()),
        };
        let mut v = match &config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read backend config {}", p.display()))?;
                let v: serde_json::Value = serde_json::from_str(&text)
                    .with_context(|| format!("{}: not JSON", p.display()))?;
                if !v.is_object() {
                    anyhow::bail!("{}: expected a JSON object", p.display());
                }
                v
            }
            None => serde_json::json!({}),
        };
        let mut set = |k: &str, x: Option<serde_json::Value>| {
            if let Some(x) = x {
                v[k] = x;
            }
        };
        use serde_json::json;
        if let Some(b) = &backend {
            BackendKind::from_name(b).map_err(anyhow::Error::msg)?;
        }
        set("backend", backend.clone().map(|x| json!(x)));
        set("base_url", self.base_url.clone().map(|x| json!(x)));
        set("model", self.model.clone().map(|x| json!(x)));
        set("api_key_env", self.api_key_env.clone().map(|x| json!(x)));
        set("temperature", self.temperature.map(|x| json!(x)));
        set("thinking", self.thinking.clone().map(|x| json!(x)));
        set("json_schema", self.no_json_schema.then_some(json!(false)));
        set("timeout_s", self.timeout_s.map(|x| json!(x)));
        set("max_in_flight", self.max_in_flight.map(|x| json!(x)));
        set(
            "requests_per_minute",
            self.requests_per_minute.map(|x| json!(x)),
        );
        set("max_retries", self.max_retries.map(|x| json!(x)));
        set(
            "backoff_initial_s",
            self.backoff_initial_s.map(|x| json!(x)),
        );
        set(
            "max_answer_retries",
            self.max_answer_retries.map(|x| json!(x)),
        );
        set(
            "price_input_per_mtok",
            self.price_input_per_mtok.map(|x| json!(x)),
        );
        set(
            "price_output_per_mtok",
            self.price_output_per_mtok.map(|x| json!(x)),
        );
        if v.get("backend").is_none() {
            anyhow::bail!(
                "no backend: give --backend openai-compatible|gemini or `backend` in --config"
            );
        }
        if v.get("model").is_none() {
            anyhow::bail!("no model: give --model NAME or `model` in --config");
        }
        let what = config
            .as_ref()
            .map_or("the backend options".to_owned(), |p| {
                p.display().to_string()
            });
        serde_json::from_value(v).with_context(|| format!("{what}: bad backend config"))
    }
}

/// `loci extract`.
#[derive(Args, Debug)]
pub struct ExtractArgs {
    /// Panoramas: a directory in the VIGOR naming (`<id>,<lat>,<lon>,.jpg`) or a CSV with a
    /// header and columns `path,lat,lon` (optional `id`).
    #[arg(long)]
    pub panoramas: PathBuf,
    #[command(flatten)]
    pub backend: BackendArgs,
    /// A prompt directory (`prompt.md` + `schema.json`; default: the shipped
    /// prompts/extraction/v1).
    #[arg(long)]
    pub prompt_dir: Option<PathBuf>,
    /// Side of each pinhole view, px (default: 1024, or 2048 for panoramas wider than 4096;
    /// 16–8192).
    #[arg(long)]
    pub view_px: Option<u32>,
    /// Retry panoramas whose record for this model and prompt failed.
    #[arg(long)]
    pub retry_failed: bool,
    /// The annotation file to append to (JSONL); its summary goes to `<file>.summary.json`.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub ocr: crate::flags::OcrArgs,
}

struct Bar {
    bar: indicatif::ProgressBar,
    done: AtomicUsize,
    failed: AtomicUsize,
    cfg: BackendConfig,
    input_tokens: AtomicU64,
    output_tokens: AtomicU64,
}

impl Progress for Bar {
    fn record(&self, r: &ExtractRecord, in_flight: usize) {
        if r.status == "done" {
            self.done.fetch_add(1, Ordering::Relaxed);
        } else {
            self.failed.fetch_add(1, Ordering::Relaxed);
            self.bar.println(format!(
                "failed: {}: {}",
                r.panorama_id,
                r.error.as_deref().unwrap_or("unknown error")
            ));
        }
        let usage = loci_extractor_vlm::backend::Usage {
            input_tokens: self
                .input_tokens
                .fetch_add(r.usage.input_tokens, Ordering::Relaxed)
                + r.usage.input_tokens,
            output_tokens: self
                .output_tokens
                .fetch_add(r.usage.output_tokens, Ordering::Relaxed)
                + r.usage.output_tokens,
        };
        let t = usage.input_tokens + usage.output_tokens;
        let cost = self
            .cfg
            .cost(usage)
            .map_or(String::new(), |c| format!(" · ${c:.2}"));
        self.bar.set_message(format!(
            "done {} · failed {} · in flight {in_flight} · {t} tokens{cost}",
            self.done.load(Ordering::Relaxed),
            self.failed.load(Ordering::Relaxed),
        ));
        self.bar.inc(1);
    }
}

/// Writes `value` as pretty JSON to `path` atomically (temporary file, fsync, rename).
pub fn write_json_atomically(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    loci_core::io::write_json_atomically(path, value)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

pub fn run(a: ExtractArgs) -> Result<()> {
    loci_core::io::refuse_output_over_inputs(&a.output, &[("--panoramas", &a.panoramas)])?;
    if a.backend.backend.as_deref() == Some(loci_extractor_ocr::NAME) {
        return ocr::run(a);
    }
    let cfg = a.backend.config()?;
    let views = ViewOptions {
        side_px: a.view_px,
        ..ViewOptions::default()
    };
    views.check().context("--view-px")?;
    let prompt = match &a.prompt_dir {
        Some(d) => Prompt::load(Stage::Extraction, d)?,
        None => Prompt::extraction(),
    };
    let inputs = batch::list_panoramas(&a.panoramas)?;
    // Every check that can fail does so before the first request.
    let client = Arc::new(VlmClient::new(cfg.clone())?);
    let (resume, todo) = resume_and_report(
        &a.output,
        &inputs,
        &cfg.model,
        prompt.version(),
        a.retry_failed,
    )?;
    let bar = loci_run::progress::status_bar(todo as u64, "extract");
    let progress = Arc::new(Bar {
        bar: bar.clone(),
        done: AtomicUsize::new(0),
        failed: AtomicUsize::new(0),
        cfg: cfg.clone(),
        input_tokens: AtomicU64::new(0),
        output_tokens: AtomicU64::new(0),
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let summary = runtime.block_on(batch::run_batch(
        client,
        Arc::new(prompt.clone()),
        inputs,
        &resume.skip,
        &a.output,
        views,
        progress,
    ))?;
    bar.finish_and_clear();
    let stats = batch::file_statistics(&a.output, &cfg.model, prompt.version())?;
    let path = PathBuf::from(format!("{}.summary.json", a.output.display()));
    let json = serde_json::json!({
        "backend": cfg.backend.name(),
        "model": cfg.model,
        "prompt_version": prompt.version(),
        "output": a.output,
        "this_run": summary,
        "file": stats,
        "file_cost": cfg.cost(stats.usage),
    });
    write_json_atomically(&path, &json)?;
    let f = |x: Option<f64>| x.map_or("–".into(), |v| format!("{v:.2}"));
    eprintln!(
        "extract: this run {} done, {} failed, {} skipped; {} input + {} output tokens{}",
        summary.done,
        summary.failed,
        summary.skipped,
        summary.usage.input_tokens,
        summary.usage.output_tokens,
        summary
            .cost
            .map_or(String::new(), |c| format!(", about ${c:.2}"))
    );
    eprintln!(
        "extract: {} holds {} done and {} failed for this model and prompt; latency per panorama median {} s, p90 {} s; tokens per panorama median {}, mean {}; annotations per panorama {}",
        a.output.display(),
        stats.done,
        stats.failed,
        f(stats.latency_median_s),
        f(stats.latency_p90_s),
        f(stats.tokens_per_panorama_median),
        f(stats.tokens_per_panorama_mean),
        f(stats.annotations_per_panorama_mean),
    );
    if !summary.dropped_keys.is_empty() {
        let d: Vec<String> = summary
            .dropped_keys
            .iter()
            .map(|(k, n)| format!("{k} ×{n}"))
            .collect();
        eprintln!(
            "extract: tags outside the vocabulary dropped: {}",
            d.join(", ")
        );
    }
    eprintln!("extract: summary in {}", path.display());
    fail_if_all_failed(summary.done, summary.failed, &a.output)
}

/// Reads what `output` already holds for `model` and `version` (cutting off a killed run's
/// partial last line, and saying so) and says how many of `inputs` are left to do.
pub fn resume_and_report(
    output: &Path,
    inputs: &[batch::PanoramaInput],
    model: &str,
    version: &str,
    retry_failed: bool,
) -> Result<(batch::Resume, usize)> {
    let resume = batch::resume(output, model, version, retry_failed)?;
    if resume.cut_bytes > 0 {
        eprintln!(
            "{}: cut off a partial last line ({} bytes) left by an interrupted run",
            output.display(),
            resume.cut_bytes
        );
    }
    let todo = inputs
        .iter()
        .filter(|p| !resume.skip.contains(&p.id))
        .count();
    eprintln!(
        "extract: {} panoramas, {} already in {} for {model} / {version}, {todo} to do",
        inputs.len(),
        inputs.len() - todo,
        output.display(),
    );
    Ok((resume, todo))
}

/// A run in which every panorama it tried failed exits 1 (its failed records stay written, so
/// `--retry-failed` can try them again): a script must not mistake it for a success.
pub fn fail_if_all_failed(done: usize, failed: usize, output: &Path) -> Result<()> {
    if done == 0 && failed > 0 {
        anyhow::bail!(
            "every one of the {failed} panoramas tried in this run failed (their records, with the reasons, are in {}; rerun with --retry-failed once fixed)",
            output.display()
        );
    }
    Ok(())
}
