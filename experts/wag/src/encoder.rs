//! Image encoders through ONNX Runtime: an ONNX file plus its JSON sidecar
//! `<model>.onnx.json`, which says how to feed it and read it.
//!
//! Sidecar keys (all required, nothing else allowed):
//! - `input_name`, `output_name`: the graph's input and output tensor names;
//! - `height_px`, `width_px`: the input size; images are resized to it (bilinear) and fed as
//!   `[N, 3, height_px, width_px]` float32, RGB;
//! - `mean`, `std`: per-channel RGB normalisation applied to values in [0, 1]:
//!   `x = (v / 255 − mean[c]) / std[c]`;
//! - `token_pooling`: `"none"` when the output is `[N, D]`, `"cls"` (token 0) or `"mean"` (all
//!   tokens) for ViT-style `[N, T, D]`.
//!
//! Outputs are L2-normalised. The model's content hash keys every cache made with it.

use loci_onnx::ort;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Largest input side a sidecar may ask for, pixels.
const MAX_INPUT_PX: usize = 4096;

/// How a `[N, T, D]` output becomes `[N, D]`.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum TokenPooling {
    /// The output is already `[N, D]`.
    None,
    /// Token 0 (a ViT's CLS token).
    Cls,
    /// The mean over all tokens.
    Mean,
}

/// The sidecar `<model>.onnx.json` (see the module docs).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Sidecar {
    /// Input tensor name.
    pub input_name: String,
    /// Output tensor name.
    pub output_name: String,
    /// Input height, pixels.
    pub height_px: usize,
    /// Input width, pixels.
    pub width_px: usize,
    /// RGB mean of values in [0, 1].
    pub mean: [f32; 3],
    /// RGB standard deviation of values in [0, 1].
    pub std: [f32; 3],
    /// Token pooling.
    pub token_pooling: TokenPooling,
}

/// Errors of loading or running an encoder; every one names the model (or sidecar) file.
#[derive(Debug, thiserror::Error)]
pub enum EncoderError {
    /// The sidecar is missing or unreadable.
    #[error("{}: {message}", path.display())]
    Sidecar {
        /// The sidecar path.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The model does not match its sidecar, or ONNX Runtime failed.
    #[error("{}: {message}", path.display())]
    Model {
        /// The model path.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// The sidecar path of a model: `<model>.json` (so `sat.onnx` → `sat.onnx.json`).
pub fn sidecar_path(model: &Path) -> PathBuf {
    let mut s = model.as_os_str().to_owned();
    s.push(".json");
    PathBuf::from(s)
}

impl Sidecar {
    /// Reads and validates a sidecar.
    pub fn read(path: &Path) -> Result<Sidecar, EncoderError> {
        let err = |message: String| EncoderError::Sidecar {
            path: path.to_owned(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| {
            err(format!(
                "cannot read the encoder's sidecar ({e}); it must hold input_name, output_name, height_px, width_px, mean, std and token_pooling"
            ))
        })?;
        let s: Sidecar = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
        for (k, v) in [("height_px", s.height_px), ("width_px", s.width_px)] {
            if !(1..=MAX_INPUT_PX).contains(&v) {
                return Err(err(format!("{k} = {v} is outside 1..={MAX_INPUT_PX}")));
            }
        }
        if s.std.iter().any(|v| !(v.is_finite() && *v > 0.0))
            || s.mean.iter().any(|v| !v.is_finite())
        {
            return Err(err(format!(
                "mean {:?} must be finite and std {:?} finite and positive",
                s.mean, s.std
            )));
        }
        Ok(s)
    }
}

/// An ONNX image encoder (see the module docs).
pub struct ImageEncoder {
    session: Mutex<ort::session::Session>,
    sidecar: Sidecar,
    model: PathBuf,
    model_hash: u64,
    dim: usize,
}

impl std::fmt::Debug for ImageEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImageEncoder")
            .field("model", &self.model)
            .field("dim", &self.dim)
            .finish()
    }
}

fn dims(t: &ort::value::ValueType) -> Option<Vec<i64>> {
    t.tensor_shape().map(|s| s.to_vec())
}

/// Checks that the graph has the sidecar's input, float32 `[N, 3, H, W]` with H, W as the
/// sidecar says (or dynamic).
fn check_input(session: &ort::session::Session, sidecar: &Sidecar) -> Result<(), String> {
    let input = session
        .inputs()
        .iter()
        .find(|o| o.name() == sidecar.input_name)
        .ok_or_else(|| {
            format!(
                "the sidecar's input_name `{}` is not an input of the graph (inputs: {})",
                sidecar.input_name,
                session
                    .inputs()
                    .iter()
                    .map(|o| o.name().to_owned())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?;
    if input.dtype().tensor_type() != Some(ort::value::TensorElementType::Float32) {
        return Err(format!(
            "input `{}` is {}, not a float32 tensor",
            sidecar.input_name,
            input.dtype()
        ));
    }
    let shape = dims(input.dtype()).unwrap_or_default();
    let want = [-1, 3, sidecar.height_px as i64, sidecar.width_px as i64];
    let fits = shape.len() == 4
        && shape
            .iter()
            .zip(want)
            .enumerate()
            .all(|(i, (&d, w))| d < 0 || (i == 0) || d == w);
    if !fits {
        return Err(format!(
            "input `{}` has shape {shape:?}; the sidecar says [N, 3, {}, {}]",
            sidecar.input_name, sidecar.height_px, sidecar.width_px
        ));
    }
    Ok(())
}

impl ImageEncoder {
    /// Loads the model and its sidecar with ONNX Runtime from `runtime`, `threads` intra-op
    /// threads, and checks that the sidecar matches the graph: the input exists, is float32
    /// `[N, 3, H, W]` with H, W as the sidecar says (or dynamic); the output exists with the
    /// rank the pooling needs.
    pub fn load(
        model: &Path,
        runtime: &Path,
        threads: usize,
    ) -> Result<ImageEncoder, EncoderError> {
        let sidecar = Sidecar::read(&sidecar_path(model))?;
        let merr = |message: String| EncoderError::Model {
            path: model.to_owned(),
            message,
        };
        let bytes =
            std::fs::read(model).map_err(|e| merr(format!("cannot read the model: {e}")))?;
        let model_hash = loci_core::hash::stable_hash(&bytes);
        let env = loci_onnx::environment(runtime).map_err(|e| EncoderError::Model {
            path: runtime.to_owned(),
            message: e.to_string(),
        })?;
        let session = ort::session::Session::builder(&env)
            .map_err(|e| merr(e.to_string()))?
            .with_intra_threads(threads.max(1))
            .map_err(|e| merr(e.to_string()))?
            .commit_from_memory(&bytes)
            .map_err(|e| merr(format!("ONNX Runtime cannot load it: {e}")))?;
        check_input(&session, &sidecar).map_err(merr)?;
        let output = session
            .outputs()
            .iter()
            .find(|o| o.name() == sidecar.output_name)
            .ok_or_else(|| {
                merr(format!(
                    "the sidecar's output_name `{}` is not an output of the graph (outputs: {})",
                    sidecar.output_name,
                    session
                        .outputs()
                        .iter()
                        .map(|o| o.name().to_owned())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
        let out_shape = dims(output.dtype()).unwrap_or_default();
        let rank = if sidecar.token_pooling == TokenPooling::None {
            2
        } else {
            3
        };
        if out_shape.len() != rank {
            return Err(merr(format!(
                "output `{}` has shape {out_shape:?} (rank {}); token_pooling `{:?}` needs rank {rank}",
                sidecar.output_name,
                out_shape.len(),
                sidecar.token_pooling
            )));
        }
        let mut enc = ImageEncoder {
            session: Mutex::new(session),
            sidecar,
            model: model.to_owned(),
            model_hash,
            dim: usize::try_from(out_shape[rank - 1]).unwrap_or(0),
        };
        if enc.dim == 0 {
            // A dynamic embedding size: one blank image tells it.
            let blank = vec![0u8; 3 * enc.sidecar.height_px * enc.sidecar.width_px];
            enc.dim = enc.run(&[&blank])?.1;
        }
        Ok(enc)
    }

    /// The sidecar.
    pub fn sidecar(&self) -> &Sidecar {
        &self.sidecar
    }

    /// Embedding dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The model file.
    pub fn model(&self) -> &Path {
        &self.model
    }

    /// Content hash of the model file (FNV-1a of its bytes).
    pub fn model_hash(&self) -> u64 {
        self.model_hash
    }

    /// Encodes images already at the input size (`3 · height_px · width_px` RGB bytes each),
    /// appending `N · dim` L2-normalised values to `out`.
    pub fn encode(&self, images: &[&[u8]], out: &mut Vec<f32>) -> Result<(), EncoderError> {
        if images.is_empty() {
            return Ok(());
        }
        let (values, dim) = self.run(images)?;
        if dim != self.dim {
            return Err(self.err(format!("output dimension {dim}, {} at load", self.dim)));
        }
        out.extend_from_slice(&values);
        Ok(())
    }

    /// Resizes a picture (a panorama) to the input size, bilinear, and encodes it.
    pub fn encode_picture(&self, picture: &image::RgbImage) -> Result<Vec<f32>, EncoderError> {
        let resized = image::imageops::resize(
            picture,
            self.sidecar.width_px as u32,
            self.sidecar.height_px as u32,
            image::imageops::FilterType::Triangle,
        );
        let mut out = Vec::with_capacity(self.dim);
        self.encode(&[resized.as_raw()], &mut out)?;
        Ok(out)
    }

    fn err(&self, message: String) -> EncoderError {
        EncoderError::Model {
            path: self.model.clone(),
            message,
        }
    }

    fn run(&self, images: &[&[u8]]) -> Result<(Vec<f32>, usize), EncoderError> {
        let (h, w) = (self.sidecar.height_px, self.sidecar.width_px);
        let plane = h * w;
        let n = images.len();
        let mut input = vec![0.0f32; n * 3 * plane];
        for (i, img) in images.iter().enumerate() {
            if img.len() != 3 * plane {
                return Err(self.err(format!(
                    "image {i} has {} bytes, {} expected ({w}×{h} RGB)",
                    img.len(),
                    3 * plane
                )));
            }
            for c in 0..3 {
                let (m, s) = (self.sidecar.mean[c], self.sidecar.std[c]);
                let dst = &mut input[(i * 3 + c) * plane..(i * 3 + c + 1) * plane];
                for (d, px) in dst.iter_mut().zip(img.chunks_exact(3)) {
                    *d = (f32::from(px[c]) / 255.0 - m) / s;
                }
            }
        }
        let tensor = ort::value::Tensor::from_array(([n as i64, 3, h as i64, w as i64], input))
            .map_err(|e| self.err(e.to_string()))?;
        let mut session = self
            .session
            .lock()
            .map_err(|_| self.err("session lock poisoned".into()))?;
        let outputs = session
            .run(ort::inputs![self.sidecar.input_name.as_str() => tensor])
            .map_err(|e| self.err(format!("inference failed: {e}")))?;
        let (shape, data) = outputs[self.sidecar.output_name.as_str()]
            .try_extract_tensor::<f32>()
            .map_err(|e| self.err(format!("output `{}`: {e}", self.sidecar.output_name)))?;
        let shape: Vec<usize> = shape
            .iter()
            .map(|&d| usize::try_from(d).unwrap_or(0))
            .collect();
        let (tokens, dim) = match (self.sidecar.token_pooling, shape.as_slice()) {
            (TokenPooling::None, [b, d]) if *b == n => (1, *d),
            (TokenPooling::Cls | TokenPooling::Mean, [b, t, d]) if *b == n && *t > 0 => (*t, *d),
            _ => {
                return Err(self.err(format!(
                    "output `{}` has shape {shape:?} for a batch of {n}",
                    self.sidecar.output_name
                )));
            }
        };
        if dim == 0 || data.len() != n * tokens * dim {
            return Err(self.err(format!(
                "output holds {} values for shape {shape:?}",
                data.len()
            )));
        }
        let mut out = vec![0.0f32; n * dim];
        for (i, o) in out.chunks_exact_mut(dim).enumerate() {
            let item = &data[i * tokens * dim..(i + 1) * tokens * dim];
            match self.sidecar.token_pooling {
                TokenPooling::None | TokenPooling::Cls => o.copy_from_slice(&item[..dim]),
                TokenPooling::Mean => {
                    for t in item.chunks_exact(dim) {
                        for (a, b) in o.iter_mut().zip(t) {
                            *a += b;
                        }
                    }
                    let k = tokens as f32;
                    o.iter_mut().for_each(|a| *a /= k);
                }
            }
            let norm = o.iter().map(|v| v * v).sum::<f32>().sqrt();
            if !(norm.is_finite() && norm > 0.0) {
                return Err(self.err(format!(
                    "embedding {i} has norm {norm} (not finite or zero)"
                )));
            }
            o.iter_mut().for_each(|v| *v /= norm);
        }
        Ok((out, dim))
    }
}
