//! The HTTP APIs: OpenAI-compatible Chat Completions (vLLM, llama.cpp server, Ollama's
//! OpenAI endpoint, OpenAI, …) and Google Gemini `generateContent`. This module only builds
//! request bodies and reads response bodies; [`crate::client`] sends them.
//!
//! Keys travel only in a header (`Authorization: Bearer …` or `x-goog-api-key`), never in a
//! URL or a body, so no error, log line or output record can contain one.

use base64::Engine;
use serde::{Deserialize, Serialize};

/// Which API a backend speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// `POST {base_url}/chat/completions`, images as `data:` URLs, `response_format` with a
    /// JSON schema when `json_schema` is on.
    OpenaiCompatible,
    /// `POST {base_url}/models/{model}:generateContent`, images as `inline_data`,
    /// `generationConfig.responseSchema`.
    Gemini,
}

impl BackendKind {
    /// `openai-compatible` or `gemini`.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::OpenaiCompatible => "openai-compatible",
            BackendKind::Gemini => "gemini",
        }
    }

    /// From its name; an unknown one lists the known.
    pub fn from_name(s: &str) -> Result<BackendKind, loci_core::ValueError> {
        match s {
            "openai-compatible" => Ok(BackendKind::OpenaiCompatible),
            "gemini" => Ok(BackendKind::Gemini),
            _ => Err(loci_core::ValueError::UnknownName {
                what: "backend",
                got: s.to_owned(),
                known: "openai-compatible, gemini".into(),
            }),
        }
    }

    /// The default base URL.
    pub fn default_base_url(self) -> &'static str {
        match self {
            BackendKind::OpenaiCompatible => "https://api.openai.com/v1",
            BackendKind::Gemini => "https://generativelanguage.googleapis.com/v1beta",
        }
    }
}

/// An image attached to a request.
#[derive(Clone, Debug)]
pub struct EncodedImage {
    /// `image/jpeg` or `image/png`.
    pub mime: &'static str,
    /// The file bytes.
    pub bytes: Vec<u8>,
}

impl EncodedImage {
    fn base64(&self) -> String {
        base64::engine::general_purpose::STANDARD.encode(&self.bytes)
    }
}

/// A model's earlier answer that failed validation, and why: sent back so it can correct it.
#[derive(Clone, Debug)]
pub struct Feedback {
    /// What the model answered.
    pub answer: String,
    /// The validation error.
    pub error: String,
}

/// One request: a prompt, its images, the answer schema, and the feedback of earlier tries.
#[derive(Clone, Debug)]
pub struct VlmRequest {
    /// The rendered prompt.
    pub prompt: String,
    /// Images, in order.
    pub images: Vec<EncodedImage>,
    /// The answer's JSON schema.
    pub schema: serde_json::Value,
    /// Earlier invalid answers, oldest first.
    pub feedback: Vec<Feedback>,
}

/// Tokens used by one call.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Usage {
    /// Prompt tokens (text and images).
    pub input_tokens: u64,
    /// Answer tokens (including thinking tokens where reported).
    pub output_tokens: u64,
}

impl std::ops::AddAssign for Usage {
    fn add_assign(&mut self, o: Usage) {
        // Counts from a server are untrusted: saturate rather than wrap.
        self.input_tokens = self.input_tokens.saturating_add(o.input_tokens);
        self.output_tokens = self.output_tokens.saturating_add(o.output_tokens);
    }
}

/// Model options that go into the request body.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelOptions {
    /// The model name.
    pub model: String,
    /// Sampling temperature (none: the server's default).
    #[serde(default)]
    pub temperature: Option<f64>,
    /// Thinking level (`minimal`, `low`, `medium`, `high`): OpenAI `reasoning_effort`,
    /// Gemini `thinkingConfig.thinkingLevel`; none: the model's default.
    #[serde(default)]
    pub thinking: Option<String>,
    /// Send the schema as a constraint (`response_format` / `responseSchema`); servers that
    /// reject it can turn it off and rely on the prompt and validation.
    #[serde(default = "yes")]
    pub json_schema: bool,
}

fn yes() -> bool {
    true
}

const FEEDBACK: &str = "Your previous answer was rejected: {error}\nAnswer again with one JSON object that follows the schema exactly, and nothing else.";

/// The URL path (after the base URL) and the JSON body of a request.
pub fn request_body(
    kind: BackendKind,
    opts: &ModelOptions,
    req: &VlmRequest,
) -> (String, serde_json::Value) {
    use serde_json::json;
    match kind {
        BackendKind::OpenaiCompatible => {
            let mut content = vec![json!({"type": "text", "text": req.prompt})];
            for img in &req.images {
                content.push(json!({
                    "type": "image_url",
                    "image_url": {"url": format!("data:{};base64,{}", img.mime, img.base64())}
                }));
            }
            let mut messages = vec![json!({"role": "user", "content": content})];
            for f in &req.feedback {
                messages.push(json!({"role": "assistant", "content": f.answer}));
                messages.push(
                    json!({"role": "user", "content": FEEDBACK.replace("{error}", &f.error)}),
                );
            }
            let mut body = json!({"model": opts.model, "messages": messages});
            if let Some(t) = opts.temperature {
                body["temperature"] = json!(t);
            }
            if let Some(t) = &opts.thinking {
                body["reasoning_effort"] = json!(t);
            }
            if opts.json_schema {
                body["response_format"] = json!({
                    "type": "json_schema",
                    "json_schema": {"name": "answer", "schema": req.schema}
                });
            }
            ("/chat/completions".into(), body)
        }
        BackendKind::Gemini => {
            let mut parts = vec![json!({"text": req.prompt})];
            for img in &req.images {
                parts.push(json!({"inline_data": {"mime_type": img.mime, "data": img.base64()}}));
            }
            let mut contents = vec![json!({"role": "user", "parts": parts})];
            for f in &req.feedback {
                contents.push(json!({"role": "model", "parts": [{"text": f.answer}]}));
                contents.push(json!({"role": "user", "parts": [{"text": FEEDBACK.replace("{error}", &f.error)}]}));
            }
            let mut config = json!({"responseMimeType": "application/json"});
            if let Some(t) = opts.temperature {
                config["temperature"] = json!(t);
            }
            if let Some(t) = &opts.thinking {
                config["thinkingConfig"] = json!({"thinkingLevel": t});
            }
            if opts.json_schema {
                config["responseSchema"] = gemini_schema(&req.schema);
            }
            (
                format!("/models/{}:generateContent", opts.model),
                json!({"contents": contents, "generationConfig": config}),
            )
        }
    }
}

/// A JSON schema in Gemini's OpenAPI subset: upper-case `type`, `enum` only on strings, no
/// keywords it does not know.
pub fn gemini_schema(v: &serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    let Value::Object(m) = v else {
        return v.clone();
    };
    let ty = m.get("type").and_then(Value::as_str).unwrap_or("");
    let mut out = serde_json::Map::new();
    for (k, x) in m {
        match k.as_str() {
            "type" => {
                out.insert(k.clone(), Value::String(ty.to_ascii_uppercase()));
            }
            "properties" => {
                if let Value::Object(props) = x {
                    let p: serde_json::Map<String, Value> = props
                        .iter()
                        .map(|(name, s)| (name.clone(), gemini_schema(s)))
                        .collect();
                    out.insert(k.clone(), Value::Object(p));
                }
            }
            "items" => {
                out.insert(k.clone(), gemini_schema(x));
            }
            "enum" if ty == "string" => {
                out.insert(k.clone(), x.clone());
            }
            "required" | "description" | "minimum" | "maximum" | "minItems" | "maxItems"
            | "nullable" | "format" => {
                out.insert(k.clone(), x.clone());
            }
            _ => {}
        }
    }
    Value::Object(out)
}

/// What a response body says: the answer text and the usage, or why it cannot be read.
pub(crate) fn read_response(
    kind: BackendKind,
    body: &serde_json::Value,
) -> Result<(String, Usage), String> {
    let num = |v: Option<&serde_json::Value>| v.and_then(serde_json::Value::as_u64).unwrap_or(0);
    match kind {
        BackendKind::OpenaiCompatible => {
            let msg = &body["choices"][0]["message"];
            let text = msg["content"]
                .as_str()
                .ok_or_else(|| "no choices[0].message.content in the response".to_string())?;
            let u = &body["usage"];
            Ok((
                text.to_owned(),
                Usage {
                    input_tokens: num(u.get("prompt_tokens")),
                    output_tokens: num(u.get("completion_tokens")),
                },
            ))
        }
        BackendKind::Gemini => {
            let parts = body["candidates"][0]["content"]["parts"]
                .as_array()
                .ok_or_else(|| {
                    let reason = body["candidates"][0]["finishReason"]
                        .as_str()
                        .or_else(|| body["promptFeedback"]["blockReason"].as_str())
                        .unwrap_or("no candidates");
                    format!("no candidates[0].content.parts in the response ({reason})")
                })?;
            let text: String = parts
                .iter()
                .filter(|p| p["thought"].as_bool() != Some(true))
                .filter_map(|p| p["text"].as_str())
                .collect();
            let u = &body["usageMetadata"];
            Ok((
                text,
                Usage {
                    input_tokens: num(u.get("promptTokenCount")),
                    output_tokens: num(u.get("candidatesTokenCount"))
                        + num(u.get("thoughtsTokenCount")),
                },
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req() -> VlmRequest {
        VlmRequest {
            prompt: "find landmarks".into(),
            images: vec![EncodedImage {
                mime: "image/jpeg",
                bytes: vec![1, 2, 3],
            }],
            schema: serde_json::json!({"type": "object", "properties": {"yaw": {"type": "integer", "enum": [0, 90]}, "c": {"type": "string", "enum": ["a"]}}, "required": ["yaw"], "additionalProperties": false}),
            feedback: vec![Feedback {
                answer: "{}".into(),
                error: "missing field `landmarks`".into(),
            }],
        }
    }

    #[test]
    fn openai_bodies_carry_images_schema_and_feedback() {
        let opts = ModelOptions {
            model: "m".into(),
            temperature: Some(0.0),
            thinking: Some("low".into()),
            json_schema: true,
        };
        let (path, b) = request_body(BackendKind::OpenaiCompatible, &opts, &req());
        assert_eq!(path, "/chat/completions");
        assert_eq!(
            b["messages"][0]["content"][1]["image_url"]["url"],
            "data:image/jpeg;base64,AQID"
        );
        assert_eq!(
            b["response_format"]["json_schema"]["schema"]["required"][0],
            "yaw"
        );
        assert_eq!(b["messages"][1]["role"], "assistant");
        assert!(
            b["messages"][2]["content"]
                .as_str()
                .unwrap_or("")
                .contains("missing field `landmarks`")
        );
        assert_eq!(b["reasoning_effort"], "low");
    }

    #[test]
    fn gemini_bodies_use_inline_data_and_its_schema_subset() {
        let opts = ModelOptions {
            model: "gemini-x".into(),
            json_schema: true,
            ..Default::default()
        };
        let (path, b) = request_body(BackendKind::Gemini, &opts, &req());
        assert_eq!(path, "/models/gemini-x:generateContent");
        assert_eq!(b["contents"][0]["parts"][1]["inline_data"]["data"], "AQID");
        let s = &b["generationConfig"]["responseSchema"];
        assert_eq!(s["type"], "OBJECT");
        assert_eq!(s["properties"]["yaw"]["type"], "INTEGER");
        assert!(s["properties"]["yaw"].get("enum").is_none());
        assert_eq!(s["properties"]["c"]["enum"][0], "a");
        assert!(s.get("additionalProperties").is_none());
        assert_eq!(b["contents"][1]["role"], "model");
    }

    #[test]
    fn responses_give_text_and_usage() {
        let o = serde_json::json!({"choices": [{"message": {"content": "{\"a\":1}"}}], "usage": {"prompt_tokens": 10, "completion_tokens": 3}});
        let (t, u) = read_response(BackendKind::OpenaiCompatible, &o).unwrap_or_default();
        assert_eq!(
            (t.as_str(), u.input_tokens, u.output_tokens),
            ("{\"a\":1}", 10, 3)
        );
        let g = serde_json::json!({"candidates": [{"content": {"parts": [{"text": "hm", "thought": true}, {"text": "{}"}]}}], "usageMetadata": {"promptTokenCount": 7, "candidatesTokenCount": 2, "thoughtsTokenCount": 5}});
        let (t, u) = read_response(BackendKind::Gemini, &g).unwrap_or_default();
        assert_eq!((t.as_str(), u.output_tokens), ("{}", 7));
        let blocked = serde_json::json!({"promptFeedback": {"blockReason": "SAFETY"}});
        let e = read_response(BackendKind::Gemini, &blocked)
            .err()
            .unwrap_or_default();
        assert!(e.contains("SAFETY"), "{e}");
    }
}
