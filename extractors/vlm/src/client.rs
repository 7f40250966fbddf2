//! The robust HTTP client (`reqwest` + `tokio`): a bounded number of requests in flight, a
//! requests-per-minute limit, a per-request timeout, and retries with exponential backoff
//! and jitter on 429 (honouring `Retry-After`), 5xx, timeouts, dropped connections and
//! unreadable bodies. Other 4xx answers fail at once. Errors carry the HTTP status and a
//! short excerpt of the body, never the API key.

use crate::backend::{BackendKind, ModelOptions, Usage, VlmRequest, read_response, request_body};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Everything about one backend: the API, the model, the limits, the prices. Read from a
/// JSON config file and/or command-line flags; unknown keys are errors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackendConfig {
    /// `openai-compatible` or `gemini`.
    pub backend: BackendKind,
    /// Base URL (default: the public API of the backend).
    #[serde(default)]
    pub base_url: Option<String>,
    /// Model name.
    pub model: String,
    /// Sampling temperature (none: the server's default).
    #[serde(default)]
    pub temperature: Option<f64>,
    /// Thinking level (`minimal`, `low`, `medium`, `high`).
    #[serde(default)]
    pub thinking: Option<String>,
    /// Send the answer schema as a constraint (default true).
    #[serde(default = "yes")]
    pub json_schema: bool,
    /// The environment variable holding the API key (none: no key is sent, e.g. a local
    /// vLLM server). The key itself never appears in a config.
    #[serde(default)]
    pub api_key_env: Option<String>,
    /// Per-request timeout, seconds (the paper's median extraction took 32.9 s).
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
    /// Most requests in flight at once.
    #[serde(default = "default_in_flight")]
    pub max_in_flight: usize,
    /// Most requests started per minute (none: no limit).
    #[serde(default)]
    pub requests_per_minute: Option<f64>,
    /// Retries of one request after a transient failure.
    #[serde(default = "default_retries")]
    pub max_retries: u32,
    /// First backoff, seconds; doubled per retry, with ±50 % jitter.
    #[serde(default = "default_backoff_s")]
    pub backoff_initial_s: f64,
    /// Longest backoff (and longest `Retry-After` honoured), seconds.
    #[serde(default = "default_backoff_max_s")]
    pub backoff_max_s: f64,
    /// Times a malformed or schema-violating answer is sent back with its error.
    #[serde(default = "default_answer_retries")]
    pub max_answer_retries: u32,
    /// Price of a million input tokens (for the cost estimate).
    #[serde(default)]
    pub price_input_per_mtok: Option<f64>,
    /// Price of a million output tokens.
    #[serde(default)]
    pub price_output_per_mtok: Option<f64>,
}

fn yes() -> bool {
    true
}
fn default_timeout_s() -> f64 {
    120.0
}
fn default_in_flight() -> usize {
    4
}
fn default_retries() -> u32 {
    5
}
fn default_backoff_s() -> f64 {
    1.0
}
fn default_backoff_max_s() -> f64 {
    60.0
}
fn default_answer_retries() -> u32 {
    2
}

impl BackendConfig {
    /// A config with every default, for `backend` and `model`.
    pub fn new(backend: BackendKind, model: &str) -> BackendConfig {
        BackendConfig {
            backend,
            base_url: None,
            model: model.to_owned(),
            temperature: None,
            thinking: None,
            json_schema: true,
            api_key_env: None,
            timeout_s: default_timeout_s(),
            max_in_flight: default_in_flight(),
            requests_per_minute: None,
            max_retries: default_retries(),
            backoff_initial_s: default_backoff_s(),
            backoff_max_s: default_backoff_max_s(),
            max_answer_retries: default_answer_retries(),
            price_input_per_mtok: None,
            price_output_per_mtok: None,
        }
    }

    /// The body options.
    pub fn model_options(&self) -> ModelOptions {
        ModelOptions {
            model: self.model.clone(),
            temperature: self.temperature,
            thinking: self.thinking.clone(),
            json_schema: self.json_schema,
        }
    }

    /// The estimated cost of `usage`, when both prices are configured.
    pub fn cost(&self, usage: Usage) -> Option<f64> {
        Some(
            self.price_input_per_mtok? * usage.input_tokens as f64 / 1e6
                + self.price_output_per_mtok? * usage.output_tokens as f64 / 1e6,
        )
    }
}

/// A config that cannot be used; raised before any request.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The key's environment variable is not set.
    #[error("the API key variable {0} named in the backend config is not set")]
    MissingKey(String),
    /// An option is out of range.
    #[error("backend config: {0}")]
    Bad(String),
}

/// Why a request failed for good.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CallError {
    /// An HTTP error status (after retries when it was transient).
    #[error("HTTP {status} from {url}: {excerpt}")]
    Status {
        /// The status code.
        status: u16,
        /// The URL (no key in it).
        url: String,
        /// The start of the body.
        excerpt: String,
    },
    /// The body is not the API's JSON (HTML from a proxy, a truncated body, …).
    #[error("HTTP {status} from {url}: the body is not the API's JSON ({message}): {excerpt}")]
    Body {
        /// The status code.
        status: u16,
        /// The URL.
        url: String,
        /// What is wrong.
        message: String,
        /// The start of the body.
        excerpt: String,
    },
    /// No answer within the timeout.
    #[error("{url}: no answer within {timeout_s} s")]
    Timeout {
        /// The URL.
        url: String,
        /// The timeout.
        timeout_s: f64,
    },
    /// The connection failed or dropped.
    #[error("{url}: connection failed: {message}")]
    Connection {
        /// The URL.
        url: String,
        /// What happened.
        message: String,
    },
}

/// An answered call.
#[derive(Clone, Debug)]
pub struct Answered {
    /// The model's answer text.
    pub text: String,
    /// Its usage.
    pub usage: Usage,
    /// HTTP attempts it took.
    pub attempts: u32,
}

/// The client of one backend.
pub struct VlmClient {
    cfg: BackendConfig,
    http: reqwest::Client,
    key: Option<String>,
    base_url: String,
    permits: Arc<tokio::sync::Semaphore>,
    next_start: tokio::sync::Mutex<Instant>,
    in_flight: AtomicUsize,
}

/// Largest response body read, bytes: an answer is a few kB; an endless or huge body stops
/// here instead of filling memory.
pub const MAX_RESPONSE_BYTES: usize = 16 << 20;

/// Why a body was not read.
enum BodyRead {
    Transport(reqwest::Error),
    TimedOut,
    TooLarge,
}

/// The body of `resp`, at most [`MAX_RESPONSE_BYTES`], read within `within` (the timeout
/// covers the whole body, not only its start).
async fn read_body(mut resp: reqwest::Response, within: Duration) -> Result<String, BodyRead> {
    let read = async {
        let mut buf: Vec<u8> = Vec::new();
        while let Some(chunk) = resp.chunk().await.map_err(BodyRead::Transport)? {
            if buf.len().saturating_add(chunk.len()) > MAX_RESPONSE_BYTES {
                return Err(BodyRead::TooLarge);
            }
            buf.extend_from_slice(&chunk);
        }
        Ok(buf)
    };
    match tokio::time::timeout(within, read).await {
        Ok(Ok(bytes)) => Ok(String::from_utf8_lossy(&bytes).into_owned()),
        Ok(Err(e)) => Err(e),
        Err(_) => Err(BodyRead::TimedOut),
    }
}

/// Longest per-request timeout, backoff or `Retry-After` honoured, seconds (one hour).
pub const MAX_WAIT_S: f64 = 3600.0;
/// Most requests in flight at once.
pub const MAX_IN_FLIGHT: usize = 1024;
/// Most retries of one request, and most answers sent back.
pub const MAX_RETRIES: u32 = 100;

/// The documented range of every number of a backend config, checked before anything runs:
/// `timeout_s` in (0, 3600], `max_in_flight` 1–1024, `requests_per_minute` in [0.001,
/// 1000000], `max_retries` and `max_answer_retries` 0–100, `backoff_initial_s` and
/// `backoff_max_s` in [0, 3600] (a zero backoff only with few retries), prices finite ≥ 0.
fn check_ranges(cfg: &BackendConfig) -> Result<(), ConfigError> {
    let bad = |what: &str, value: String, rule: &str| {
        Err(ConfigError::Bad(format!("{what} = {value}: {rule}")))
    };
    if !(cfg.timeout_s.is_finite() && cfg.timeout_s > 0.0 && cfg.timeout_s <= MAX_WAIT_S) {
        return bad(
            "timeout_s",
            loci_core::error::number(cfg.timeout_s),
            "must be in (0, 3600] seconds",
        );
    }
    if !(1..=MAX_IN_FLIGHT).contains(&cfg.max_in_flight) {
        return bad(
            "max_in_flight",
            cfg.max_in_flight.to_string(),
            "must be 1–1024",
        );
    }
    if let Some(r) = cfg.requests_per_minute
        && !(r.is_finite() && (1e-3..=1e6).contains(&r))
    {
        return bad(
            "requests_per_minute",
            loci_core::error::number(r),
            "must be in [0.001, 1000000]",
        );
    }
    for (what, v) in [
        ("max_retries", cfg.max_retries),
        ("max_answer_retries", cfg.max_answer_retries),
    ] {
        if v > MAX_RETRIES {
            return bad(what, v.to_string(), "must be 0–100");
        }
    }
    for (what, v) in [
        ("backoff_initial_s", cfg.backoff_initial_s),
        ("backoff_max_s", cfg.backoff_max_s),
    ] {
        if !(v.is_finite() && (0.0..=MAX_WAIT_S).contains(&v)) {
            return bad(
                what,
                loci_core::error::number(v),
                "must be in [0, 3600] seconds",
            );
        }
    }
    if cfg.backoff_max_s == 0.0 && cfg.max_retries > 10 {
        return bad(
            "max_retries",
            cfg.max_retries.to_string(),
            "more than 10 retries need a backoff (backoff_max_s > 0)",
        );
    }
    for (what, v) in [
        ("price_input_per_mtok", cfg.price_input_per_mtok),
        ("price_output_per_mtok", cfg.price_output_per_mtok),
    ] {
        if let Some(p) = v
            && !(p.is_finite() && p >= 0.0)
        {
            return bad(
                what,
                loci_core::error::number(p),
                "must be a finite price >= 0",
            );
        }
    }
    Ok(())
}

/// Replaces `key` in every string value of `v` (not in object keys).
fn redact_strings(v: &mut serde_json::Value, key: &str) {
    match v {
        serde_json::Value::String(s) if s.contains(key) => *s = s.replace(key, "<redacted>"),
        serde_json::Value::Array(a) => a.iter_mut().for_each(|x| redact_strings(x, key)),
        serde_json::Value::Object(m) => m.values_mut().for_each(|x| redact_strings(x, key)),
        _ => {}
    }
}

/// The start of a body, at most 200 characters, one line, without `secret`.
fn excerpt(body: &str, secret: Option<&str>) -> String {
    // Redact the whole body first, so a key across the cut cannot leak in part.
    let body = match secret.filter(|k| !k.is_empty()) {
        Some(k) => body.replace(k, "<redacted>"),
        None => body.to_owned(),
    };
    let s: String = body.chars().take(200).collect();
    let s = s.split_whitespace().collect::<Vec<_>>().join(" ");
    if body.chars().count() > 200 {
        format!("{s}…")
    } else {
        s
    }
}

enum Outcome {
    Done(Answered),
    Retry(CallError, Option<Duration>),
    Fail(CallError),
}

impl VlmClient {
    /// Checks the config and reads the key from its environment variable (an unset variable
    /// is an error here, before any request).
    pub fn new(cfg: BackendConfig) -> Result<VlmClient, ConfigError> {
        let key = match &cfg.api_key_env {
            Some(var) => match std::env::var(var) {
                Ok(k) if !k.is_empty() => Some(k),
                _ => return Err(ConfigError::MissingKey(var.clone())),
            },
            None => None,
        };
        check_ranges(&cfg)?;
        let http = reqwest::Client::builder()
            .timeout(Duration::from_secs_f64(cfg.timeout_s))
            .connect_timeout(Duration::from_secs_f64(cfg.timeout_s.min(30.0)))
            .build()
            .map_err(|e| ConfigError::Bad(format!("cannot build the HTTP client: {e}")))?;
        let base_url = cfg
            .base_url
            .clone()
            .unwrap_or_else(|| cfg.backend.default_base_url().to_owned())
            .trim_end_matches('/')
            .to_owned();
        // A malformed URL is refused here, not retried per panorama.
        match reqwest::Url::parse(&base_url) {
            Ok(u) if matches!(u.scheme(), "http" | "https") && u.host().is_some() => {}
            _ => {
                return Err(ConfigError::Bad(format!(
                    "base_url = {base_url:?}: not an http:// or https:// URL with a host"
                )));
            }
        }
        Ok(VlmClient {
            permits: Arc::new(tokio::sync::Semaphore::new(cfg.max_in_flight)),
            cfg,
            http,
            key,
            base_url,
            next_start: tokio::sync::Mutex::new(Instant::now()),
            in_flight: AtomicUsize::new(0),
        })
    }

    /// The config.
    pub fn config(&self) -> &BackendConfig {
        &self.cfg
    }

    /// Requests on the wire now.
    pub fn in_flight(&self) -> usize {
        self.in_flight.load(Ordering::Relaxed)
    }

    /// A JSON line to log or store with the key removed from its string values (object
    /// keys, the format's field names, are kept): unchanged unless it holds the key.
    pub fn redact_line(&self, line: String) -> String {
        let Some(k) = self.key.as_deref().filter(|k| !k.is_empty()) else {
            return line;
        };
        let escaped = serde_json::to_string(k).unwrap_or_default();
        let escaped = escaped.trim_matches('"');
        if !line.contains(k) && !line.contains(escaped) {
            return line;
        }
        match serde_json::from_str::<serde_json::Value>(&line) {
            Ok(mut v) => {
                redact_strings(&mut v, k);
                v.to_string()
            }
            Err(_) => self.redact(&line),
        }
    }

    /// Removes the key from a text (for anything derived from a response that is logged or
    /// stored; never from what is parsed).
    pub fn redact(&self, text: &str) -> String {
        match &self.key {
            Some(k) if !k.is_empty() => text.replace(k.as_str(), "<redacted>"),
            _ => text.to_owned(),
        }
    }

    async fn wait_for_rate_slot(&self) {
        let Some(rpm) = self.cfg.requests_per_minute else {
            return;
        };
        let interval = Duration::from_secs_f64(60.0 / rpm);
        let start = {
            let mut next = self.next_start.lock().await;
            let now = Instant::now();
            let start = (*next).max(now);
            *next = start + interval;
            start
        };
        tokio::time::sleep_until(start.into()).await;
    }

    fn backoff(&self, retry: u32) -> Duration {
        let base = self.cfg.backoff_initial_s * 2f64.powi(retry as i32);
        let jitter: f64 = rand::random_range(0.5..1.5);
        Duration::from_secs_f64((base * jitter).min(self.cfg.backoff_max_s).max(0.0))
    }

    /// Sends `req`, retrying transient failures; returns the answer text and usage.
    pub async fn call(&self, req: &VlmRequest) -> Result<Answered, (CallError, u32)> {
        let (path, body) = request_body(self.cfg.backend, &self.cfg.model_options(), req);
        let url = format!("{}{path}", self.base_url);
        let body = serde_json::to_vec(&body).unwrap_or_default();
        let mut attempt = 0;
        loop {
            attempt += 1;
            let outcome = {
                let _permit = self.permits.acquire().await;
                self.wait_for_rate_slot().await;
                self.in_flight.fetch_add(1, Ordering::Relaxed);
                let o = self.attempt(&url, &body).await;
                self.in_flight.fetch_sub(1, Ordering::Relaxed);
                o
            };
            match outcome {
                Outcome::Done(mut a) => {
                    a.attempts = attempt;
                    return Ok(a);
                }
                Outcome::Fail(e) => return Err((e, attempt)),
                Outcome::Retry(e, after) => {
                    if attempt > self.cfg.max_retries {
                        return Err((e, attempt));
                    }
                    let wait = after
                        .map(|d| d.min(Duration::from_secs_f64(self.cfg.backoff_max_s)))
                        .unwrap_or_else(|| self.backoff(attempt - 1));
                    tokio::time::sleep(wait).await;
                }
            }
        }
    }

    async fn attempt(&self, url: &str, body: &[u8]) -> Outcome {
        let mut rb = self
            .http
            .post(url)
            .header("content-type", "application/json")
            .body(body.to_vec());
        if let Some(k) = &self.key {
            rb = match self.cfg.backend {
                BackendKind::OpenaiCompatible => rb.bearer_auth(k),
                BackendKind::Gemini => rb.header("x-goog-api-key", k),
            };
        }
        let clean_url = url.to_owned();
        let resp = match rb.send().await {
            Ok(r) => r,
            Err(e) => return Outcome::Retry(self.transport_error(&clean_url, &e), None),
        };
        let status = resp.status();
        let retry_after = resp
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|s| s.trim().parse::<f64>().ok())
            .filter(|s| s.is_finite() && *s >= 0.0)
            // Capped before it becomes a Duration (1e20 s would panic there).
            .map(|s| Duration::from_secs_f64(s.min(self.cfg.backoff_max_s)));
        let text = match read_body(resp, Duration::from_secs_f64(self.cfg.timeout_s)).await {
            Ok(t) => t,
            Err(BodyRead::Transport(e)) => {
                return Outcome::Retry(self.transport_error(&clean_url, &e), None);
            }
            Err(BodyRead::TimedOut) => {
                return Outcome::Retry(
                    CallError::Timeout {
                        url: clean_url,
                        timeout_s: self.cfg.timeout_s,
                    },
                    None,
                );
            }
            // A body this large is not an answer; asking again would read it again.
            Err(BodyRead::TooLarge) => {
                return Outcome::Fail(CallError::Body {
                    status: status.as_u16(),
                    url: clean_url,
                    message: format!(
                        "the body is larger than {} MiB (MAX_RESPONSE_BYTES)",
                        MAX_RESPONSE_BYTES >> 20
                    ),
                    excerpt: String::new(),
                });
            }
        };
        let key = self.key.as_deref();
        if !status.is_success() {
            let e = CallError::Status {
                status: status.as_u16(),
                url: clean_url,
                excerpt: excerpt(&text, key),
            };
            return if status.as_u16() == 429 {
                Outcome::Retry(e, retry_after)
            } else if status.is_server_error() || status.as_u16() == 408 {
                Outcome::Retry(e, None)
            } else {
                Outcome::Fail(e)
            };
        }
        let parsed: Result<serde_json::Value, String> =
            serde_json::from_str(&text).map_err(|e| e.to_string());
        match parsed.and_then(|v| read_response(self.cfg.backend, &v)) {
            // The answer is parsed as the model wrote it; what is logged or stored from it is
            // redacted (`redact`, `redact_line`).
            Ok((text, usage)) => Outcome::Done(Answered {
                text,
                usage,
                attempts: 0,
            }),
            Err(message) => Outcome::Retry(
                CallError::Body {
                    status: status.as_u16(),
                    url: clean_url,
                    message,
                    excerpt: excerpt(&text, key),
                },
                None,
            ),
        }
    }

    fn transport_error(&self, url: &str, e: &reqwest::Error) -> CallError {
        if e.is_timeout() {
            CallError::Timeout {
                url: url.to_owned(),
                timeout_s: self.cfg.timeout_s,
            }
        } else {
            // The message of a reqwest error names the URL, never a header.
            let mut message = e.to_string();
            let mut src = std::error::Error::source(e);
            while let Some(s) = src {
                message.push_str(": ");
                message.push_str(&s.to_string());
                src = s.source();
            }
            CallError::Connection {
                url: url.to_owned(),
                message: self.redact(&message),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_key_variable_fails_before_any_request() {
        let mut cfg = BackendConfig::new(BackendKind::Gemini, "m");
        cfg.api_key_env = Some("LOCI_TEST_SURELY_UNSET_KEY_VAR".into());
        let e = VlmClient::new(cfg)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("LOCI_TEST_SURELY_UNSET_KEY_VAR") && e.contains("not set"),
            "{e}"
        );
    }

    /// Issue 28 item 9: a server that streams an endless chunked body is cut off at
    /// [`MAX_RESPONSE_BYTES`] (not buffered whole), as a failure that is not retried.
    #[tokio::test]
    async fn an_endless_body_is_cut_off_at_the_cap() {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        tokio::spawn(async move {
            let (mut sock, _) = listener.accept().await.unwrap();
            let mut req = vec![0u8; 65536];
            let _ = sock.read(&mut req).await;
            let head = "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ntransfer-encoding: chunked\r\n\r\n";
            if sock.write_all(head.as_bytes()).await.is_err() {
                return;
            }
            let chunk = format!("{:x}\r\n{}\r\n", 65536, "x".repeat(65536));
            while sock.write_all(chunk.as_bytes()).await.is_ok() {}
        });
        let mut cfg = BackendConfig::new(BackendKind::OpenaiCompatible, "m");
        cfg.base_url = Some(format!("http://{addr}/v1"));
        cfg.max_retries = 0;
        let client = VlmClient::new(cfg).unwrap();
        let req = VlmRequest {
            prompt: "p".into(),
            images: Vec::new(),
            schema: serde_json::json!({}),
            feedback: Vec::new(),
        };
        let (e, attempts) = client.call(&req).await.err().unwrap();
        assert_eq!(attempts, 1);
        let e = e.to_string();
        assert!(e.contains("larger than 16 MiB"), "{e}");
    }

    #[test]
    fn excerpts_are_short_one_line_and_without_the_key() {
        let body = format!(
            "<html>\n<body>bad key sk-123 {}</body></html>",
            "x".repeat(300)
        );
        let e = excerpt(&body, Some("sk-123"));
        assert!(e.starts_with("<html> <body>bad key <redacted>"), "{e}");
        assert!(e.ends_with('…') && e.chars().count() <= 201);
        let cfg: Result<BackendConfig, _> =
            serde_json::from_str(r#"{"backend": "gemini", "model": "m", "max_in_fligth": 2}"#);
        assert!(
            cfg.err()
                .map(|e| e.to_string())
                .unwrap_or_default()
                .contains("max_in_fligth")
        );
    }
}
