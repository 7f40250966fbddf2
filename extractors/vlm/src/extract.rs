//! One panorama through a VLM: four JPEG views, the extraction prompt, the answer validated
//! and, when invalid, sent back with its error up to `max_answer_retries` times.

use crate::answer::{Dropped, ExtractionAnswer};
use crate::backend::{EncodedImage, Feedback, Usage, VlmRequest};
use crate::client::VlmClient;
use crate::pinhole::{DEFAULT_VIEW_PX, Panorama, PanoramaError};
use crate::prompt::Prompt;
use loci_core::Annotation;

/// How views are rendered and encoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewOptions {
    /// Side of each view, px; `None`: 1024 for panoramas up to 4096 px wide, else 2048
    /// (docs/method.md: 1024 for VIGOR, 2048 for higher-resolution panoramas).
    pub side_px: Option<u32>,
    /// JPEG quality, 1–100.
    pub jpeg_quality: u8,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            side_px: None,
            jpeg_quality: 90,
        }
    }
}

impl ViewOptions {
    /// Smallest and largest view side, px (a 100000 px view would need 160 GB).
    pub const SIDE_PX: std::ops::RangeInclusive<u32> = 16..=8192;

    /// Checks the documented ranges: `side_px` 16–8192, `jpeg_quality` 1–100.
    ///
    /// # Errors
    /// The first value out of range.
    pub fn check(&self) -> Result<(), loci_core::ValueError> {
        if let Some(s) = self.side_px
            && !Self::SIDE_PX.contains(&s)
        {
            return Err(loci_core::ValueError::out_of_range(
                "view_px",
                s,
                "must be 16–8192 pixels",
            ));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(loci_core::ValueError::out_of_range(
                "jpeg_quality",
                self.jpeg_quality,
                "must be 1–100",
            ));
        }
        Ok(())
    }

    /// The side used for `pano`.
    pub fn side_for(&self, pano: &Panorama) -> u32 {
        self.side_px.unwrap_or(if pano.image().width() > 4096 {
            2 * DEFAULT_VIEW_PX
        } else {
            DEFAULT_VIEW_PX
        })
    }
}

/// The four views of `pano` as JPEG images, in yaw order 0°, 90°, 180°, 270°.
pub fn encode_views(
    pano: &Panorama,
    opts: &ViewOptions,
) -> Result<Vec<EncodedImage>, PanoramaError> {
    let side = opts.side_for(pano);
    pano.four_views(side)?
        .into_iter()
        .map(|v| {
            let mut bytes = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, opts.jpeg_quality)
                .encode_image(&v)
                .map_err(|e| PanoramaError::BadView(format!("JPEG encoding failed: {e}")))?;
            Ok(EncodedImage {
                mime: "image/jpeg",
                bytes,
            })
        })
        .collect()
}

/// What one extraction gave.
#[derive(Clone, Debug, Default)]
pub struct Extraction {
    /// The valid answer, when there is one.
    pub answer: Option<ExtractionAnswer>,
    /// Its annotations, pruned to the vocabulary.
    pub annotations: Vec<Annotation>,
    /// What pruning dropped.
    pub dropped: Dropped,
    /// Tokens over every call.
    pub usage: Usage,
    /// HTTP attempts over every call.
    pub http_attempts: u32,
    /// Answers asked for (1 + answers sent back).
    pub answer_attempts: u32,
    /// Why it failed, when it did.
    pub error: Option<String>,
}

/// The outcome of [`ask`]: a validated answer or why there is none, with the cost.
#[derive(Clone, Debug)]
pub struct Asked<T> {
    /// The validated answer.
    pub answer: Option<T>,
    /// Tokens over every call.
    pub usage: Usage,
    /// HTTP attempts over every call.
    pub http_attempts: u32,
    /// Answers asked for (1 + answers sent back).
    pub answer_attempts: u32,
    /// Why there is no answer.
    pub error: Option<String>,
}

/// Sends `req` and validates the answer with `parse`; an invalid answer is sent back with
/// its error, up to the client's `max_answer_retries` times. Never silently drops: the
/// outcome has an answer or an error.
pub async fn ask<T>(
    client: &VlmClient,
    mut req: VlmRequest,
    parse: impl Fn(&str) -> Result<T, crate::answer::AnswerError>,
) -> Asked<T> {
    let mut out = Asked {
        answer: None,
        usage: Usage::default(),
        http_attempts: 0,
        answer_attempts: 0,
        error: None,
    };
    let max = client.config().max_answer_retries + 1;
    loop {
        out.answer_attempts += 1;
        match client.call(&req).await {
            Err((e, attempts)) => {
                out.http_attempts += attempts;
                out.error = Some(client.redact(&e.to_string()));
                return out;
            }
            Ok(a) => {
                out.http_attempts += a.attempts;
                out.usage += a.usage;
                match parse(&a.text) {
                    Ok(answer) => {
                        out.answer = Some(answer);
                        out.error = None;
                        return out;
                    }
                    Err(error) => {
                        // Stored with the record: redacted (the error may quote the answer).
                        out.error = Some(client.redact(&format!(
                            "answer {} of {max} rejected: {error}",
                            out.answer_attempts
                        )));
                        if out.answer_attempts >= max {
                            return out;
                        }
                        req.feedback.push(Feedback {
                            answer: a.text,
                            error: error.message,
                        });
                    }
                }
            }
        }
    }
}

/// Asks the backend for the landmarks of `images`; validation errors are fed back.
pub async fn extract(client: &VlmClient, prompt: &Prompt, images: Vec<EncodedImage>) -> Extraction {
    let req = VlmRequest {
        prompt: prompt.render_extraction(),
        images,
        schema: prompt.schema().clone(),
        feedback: Vec::new(),
    };
    let asked = ask(client, req, ExtractionAnswer::parse).await;
    let mut out = Extraction {
        usage: asked.usage,
        http_attempts: asked.http_attempts,
        answer_attempts: asked.answer_attempts,
        error: asked.error,
        ..Default::default()
    };
    if let Some(answer) = asked.answer {
        let (annotations, dropped) = answer.annotations();
        out.annotations = annotations;
        out.dropped = dropped;
        out.answer = Some(answer);
    }
    out
}
