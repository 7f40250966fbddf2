//! A VLM server on loopback for the extraction tests: it speaks OpenAI-compatible Chat
//! Completions and Gemini `generateContent` well enough to check every request (path, key
//! in its header and nowhere else, four JPEG views, the answer schema, feedback after a
//! rejected answer) and injects faults by plan.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use http_body_util::{BodyExt, Full};
use hyper::body::{Bytes, Incoming};
use hyper::{Request, Response};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the server does with one request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// Answer properly.
    None,
    /// 429 with `Retry-After: s`.
    TooMany(u32),
    /// 429 with this `Retry-After` text (huge, infinite, negative, malformed).
    RetryAfterText(&'static str),
    /// 500.
    ServerError,
    /// 401 (not retryable).
    Unauthorized,
    /// Answer after this many seconds (past the client's timeout).
    Hang(f64),
    /// 200 with the JSON body cut in half.
    Truncated,
    /// 200 with a valid body whose answer violates the schema.
    SchemaViolation,
    /// Close the connection without answering.
    Drop,
    /// 200 with an HTML page.
    Html,
}

type Plan = dyn Fn(usize, u32) -> Fault + Send + Sync;
/// The answer for panorama `index` given the request's prompt text.
type Answer = dyn Fn(usize, &str) -> serde_json::Value + Send + Sync;

/// What the server saw.
#[derive(Default)]
pub struct Seen {
    /// Per panorama index: (arrival time, fault served).
    pub requests: HashMap<usize, Vec<(Instant, Fault)>>,
    /// Requests that broke a rule.
    pub violations: Vec<String>,
    /// Requests whose images it did not know.
    pub unknown: usize,
    /// Requests in all.
    pub total: usize,
}

pub struct State {
    api: Api,
    key: String,
    model: String,
    by_image: HashMap<String, usize>,
    /// Teacher requests (no images) are told apart by their prompt, numbered on arrival.
    by_prompt: Mutex<HashMap<String, usize>>,
    plan: Box<Plan>,
    answer: Box<Answer>,
    pub seen: Mutex<Seen>,
}

#[derive(Clone, Copy, PartialEq)]
pub enum Api {
    Openai,
    Gemini,
}

pub struct Server {
    pub addr: SocketAddr,
    pub state: Arc<State>,
    _thread: std::thread::JoinHandle<()>,
}

impl Server {
    /// Starts a server for `api` that knows the panoramas by the base64 of their four views
    /// joined with `|`.
    pub fn start(
        api: Api,
        key: &str,
        model: &str,
        by_image: HashMap<String, usize>,
        plan: Box<Plan>,
        answer: Box<Answer>,
    ) -> Server {
        let state = Arc::new(State {
            api,
            key: key.into(),
            model: model.into(),
            by_image,
            by_prompt: Mutex::new(HashMap::new()),
            plan,
            answer,
            seen: Mutex::new(Seen::default()),
        });
        let (tx, rx) = std::sync::mpsc::channel();
        let st = state.clone();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
                tx.send(listener.local_addr().unwrap()).unwrap();
                loop {
                    let Ok((stream, _)) = listener.accept().await else {
                        continue;
                    };
                    let st = st.clone();
                    tokio::spawn(async move {
                        let io = hyper_util::rt::TokioIo::new(stream);
                        let service = hyper::service::service_fn(move |r| handle(st.clone(), r));
                        let _ = hyper::server::conn::http1::Builder::new()
                            .serve_connection(io, service)
                            .await;
                    });
                }
            });
        });
        let addr = rx.recv_timeout(Duration::from_secs(10)).unwrap();
        Server {
            addr,
            state,
            _thread: thread,
        }
    }

    pub fn base_url(&self) -> String {
        match self.state.api {
            Api::Openai => format!("http://{}/v1", self.addr),
            Api::Gemini => format!("http://{}/v1beta", self.addr),
        }
    }
}

fn response(status: u16, content_type: &str, body: String) -> Response<Full<Bytes>> {
    let mut r = Response::new(Full::new(Bytes::from(body)));
    *r.status_mut() = hyper::StatusCode::from_u16(status).unwrap();
    r.headers_mut()
        .insert("content-type", content_type.parse().unwrap());
    r
}

/// The API body that carries `answer` (a JSON value serialised as the answer text).
fn wrap(api: Api, answer_text: &str) -> String {
    match api {
        Api::Openai => serde_json::json!({
            "choices": [{"message": {"role": "assistant", "content": answer_text}}],
            "usage": {"prompt_tokens": 1200, "completion_tokens": 150}
        }),
        Api::Gemini => serde_json::json!({
            "candidates": [{"content": {"parts": [{"text": answer_text}]}}],
            "usageMetadata": {"promptTokenCount": 1100, "candidatesTokenCount": 120, "thoughtsTokenCount": 30}
        }),
    }
    .to_string()
}

async fn handle(
    st: Arc<State>,
    req: Request<Incoming>,
) -> Result<Response<Full<Bytes>>, std::io::Error> {
    let (parts, body) = req.into_parts();
    let bytes = body
        .collect()
        .await
        .map_err(std::io::Error::other)?
        .to_bytes();
    let text = String::from_utf8_lossy(&bytes).into_owned();
    let mut problems = Vec::new();
    let path = parts.uri.path().to_owned();
    if parts.uri.to_string().contains(&st.key) {
        problems.push("the key is in the URL".to_string());
    }
    if text.contains(&st.key) {
        problems.push("the key is in the body".to_string());
    }
    let header = |n: &str| {
        parts
            .headers
            .get(n)
            .and_then(|v| v.to_str().ok())
            .map(str::to_owned)
    };
    let body: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    let prompt = match st.api {
        Api::Openai => body["messages"][0]["content"][0]["text"].as_str(),
        Api::Gemini => body["contents"][0]["parts"][0]["text"].as_str(),
    }
    .unwrap_or("")
    .to_owned();
    let teacher = prompt.contains("# Set 1 (panorama)");
    let (images, has_feedback, schema_ok) = match st.api {
        Api::Openai => {
            if path != "/v1/chat/completions" {
                problems.push(format!("path {path}"));
            }
            if header("authorization") != Some(format!("Bearer {}", st.key)) {
                problems.push("no Bearer key".into());
            }
            if body["model"] != st.model.as_str() {
                problems.push(format!("model {}", body["model"]));
            }
            let content = body["messages"][0]["content"]
                .as_array()
                .cloned()
                .unwrap_or_default();
            let images: Vec<String> = content
                .iter()
                .filter(|c| c["type"] == "image_url")
                .filter_map(|c| c["image_url"]["url"].as_str())
                .map(|u| {
                    u.strip_prefix("data:image/jpeg;base64,")
                        .unwrap_or("")
                        .to_owned()
                })
                .collect();
            let feedback = body["messages"].as_array().is_some_and(|m| m.len() == 3)
                && body["messages"][2]["content"]
                    .as_str()
                    .is_some_and(|c| c.contains("rejected"));
            let schema = &body["response_format"]["json_schema"]["schema"];
            let required = if teacher {
                schema["required"][0] == "matches"
            } else {
                schema["required"][1] == "landmarks"
            };
            (images, feedback, required)
        }
        Api::Gemini => {
            let want = format!("/v1beta/models/{}:generateContent", st.model);
            if path != want {
                problems.push(format!("path {path}, expected {want}"));
            }
            if header("x-goog-api-key").as_deref() != Some(st.key.as_str()) {
                problems.push("no x-goog-api-key".into());
            }
            if header("authorization").is_some() {
                problems.push("an authorization header".into());
            }
            let parts_ = body["contents"][0]["parts"]
                .as_array()
                .cloned()
                .unwrap_or_default();
            let images: Vec<String> = parts_
                .iter()
                .filter(|p| p["inline_data"]["mime_type"] == "image/jpeg")
                .filter_map(|p| p["inline_data"]["data"].as_str())
                .map(str::to_owned)
                .collect();
            let feedback = body["contents"].as_array().is_some_and(|m| m.len() == 3)
                && body["contents"][1]["role"] == "model";
            let schema = &body["generationConfig"]["responseSchema"];
            (
                images,
                feedback,
                schema["type"] == "OBJECT"
                    && body["generationConfig"]["responseMimeType"] == "application/json",
            )
        }
    };
    let expected_images = if teacher { 0 } else { 4 };
    if images.len() != expected_images {
        problems.push(format!(
            "{} images, expected {expected_images}",
            images.len()
        ));
    }
    if !schema_ok {
        problems.push("no answer schema".into());
    }
    let index = if teacher {
        let mut m = st.by_prompt.lock().unwrap();
        let next = m.len();
        Some(*m.entry(prompt.clone()).or_insert(next))
    } else {
        st.by_image.get(&images.join("|")).copied()
    };
    let (fault, attempt) = {
        let mut seen = st.seen.lock().unwrap();
        seen.total += 1;
        let Some(index) = index else {
            seen.unknown += 1;
            seen.violations
                .push(format!("unknown panorama image; {problems:?}"));
            return Ok(response(
                400,
                "application/json",
                "{\"error\": \"unknown image\"}".into(),
            ));
        };
        let list = seen.requests.entry(index).or_default();
        let attempt = list.len() as u32;
        let previous = list.last().map(|x| x.1);
        let fault = (st.plan)(index, attempt);
        list.push((Instant::now(), fault));
        // (Teacher prompts of two panoramas with the same sets are one index here, so a
        // missing feedback is only checked for extraction.)
        if previous == Some(Fault::SchemaViolation) && !has_feedback && !teacher {
            problems.push(format!(
                "panorama {index}: no feedback after a rejected answer"
            ));
        }
        if previous != Some(Fault::SchemaViolation) && has_feedback {
            problems.push(format!(
                "panorama {index}: feedback without a rejected answer"
            ));
        }
        for p in problems {
            seen.violations.push(format!("panorama {index}: {p}"));
        }
        (fault, attempt)
    };
    let _ = attempt;
    let answer = (st.answer)(index.unwrap_or(0), &prompt).to_string();
    Ok(match fault {
        Fault::None => response(200, "application/json", wrap(st.api, &answer)),
        Fault::TooMany(s) => {
            let mut r = response(
                429,
                "application/json",
                "{\"error\": \"rate limited\"}".into(),
            );
            r.headers_mut()
                .insert("retry-after", s.to_string().parse().unwrap());
            r
        }
        Fault::RetryAfterText(text) => {
            let mut r = response(
                429,
                "application/json",
                "{\"error\": \"rate limited\"}".into(),
            );
            r.headers_mut().insert("retry-after", text.parse().unwrap());
            r
        }
        Fault::ServerError => response(
            500,
            "application/json",
            "{\"error\": \"overloaded\"}".into(),
        ),
        Fault::Unauthorized => response(
            401,
            "application/json",
            format!("{{\"error\": \"bad key {}\"}}", st.key),
        ),
        Fault::Hang(s) => {
            tokio::time::sleep(Duration::from_secs_f64(s)).await;
            response(200, "application/json", wrap(st.api, &answer))
        }
        Fault::Truncated => {
            let w = wrap(st.api, &answer);
            response(200, "application/json", w[..w.len() / 2].to_owned())
        }
        Fault::SchemaViolation => {
            // Valid JSON, but neither schema's object.
            response(200, "application/json", wrap(st.api, "{\"answer\": []}"))
        }
        Fault::Drop => return Err(std::io::Error::other("dropping the connection")),
        Fault::Html => response(
            200,
            "text/html",
            "<html><head><title>502 Bad Gateway</title></head><body>nginx</body></html>".into(),
        ),
    })
}
