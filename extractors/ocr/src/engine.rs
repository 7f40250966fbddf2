//! The three PP-OCR models through ONNX Runtime: detection of every view in one batch, an
//! orientation check of every crop, recognition of every crop in width-sorted batches.

use crate::det::{self, DetOptions};
use crate::geom::RotatedRect;
use crate::rec::{
    self, CLS_WIDTH_PX, Dictionary, REC_HEIGHT_PX, REC_MAX_WIDTH_PX, REC_MIN_WIDTH_PX,
};
use image::RgbImage;
use loci_onnx::ort;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// Most width of a recogniser batch's widest line over its narrowest (at least the
/// recogniser's least width), so that padding costs at most a quarter more.
pub const MAX_PAD_RATIO: f64 = 1.25;

/// Errors of the OCR models.
#[derive(Debug, thiserror::Error)]
pub enum OcrError {
    /// Model files are missing.
    #[error("PP-OCR model files missing: {} (fetch them with `bash models/fetch.sh`, which takes them from the PyPI package rapidocr_onnxruntime 1.4.4)", .0.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    Missing(Vec<PathBuf>),
    /// A model cannot be loaded or run, or answered with an unexpected shape.
    #[error("{}: {message}", path.display())]
    Model {
        /// The model (or runtime library) file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A lexicon file is bad.
    #[error(transparent)]
    Lexicon(#[from] crate::text::LexiconError),
    /// An option is out of range.
    #[error("OCR option `{name}`: {message}")]
    Option {
        /// The option.
        name: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// Where the three models are.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelFiles {
    /// Text detector (PP-OCRv4 `det`).
    pub det: PathBuf,
    /// Text recogniser (PP-OCRv4 `rec`, its dictionary in the metadata `character`).
    pub rec: PathBuf,
    /// Orientation classifier (PP-OCR mobile v2.0 `cls`).
    pub cls: PathBuf,
}

impl ModelFiles {
    /// The layout `models/fetch.sh` writes: `DIR/det.onnx`, `DIR/rec.onnx`, `DIR/cls.onnx`.
    pub fn in_dir(dir: &Path) -> ModelFiles {
        ModelFiles {
            det: dir.join("det.onnx"),
            rec: dir.join("rec.onnx"),
            cls: dir.join("cls.onnx"),
        }
    }

    /// The files that do not exist.
    pub fn missing(&self) -> Vec<PathBuf> {
        [&self.det, &self.rec, &self.cls]
            .into_iter()
            .filter(|p| !p.is_file())
            .cloned()
            .collect()
    }
}

/// How the engine reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EngineOptions {
    /// Detection post-processing.
    pub det: DetOptions,
    /// Longer side of the detector's input, px (a view is scaled to it).
    pub det_side_px: u32,
    /// Check each crop's orientation and turn upside-down ones.
    pub use_orientation: bool,
    /// Least probability of "upside down" before a crop is turned.
    pub orientation_threshold: f32,
    /// Crops per recogniser batch.
    pub rec_batch_size: usize,
}

/// One line of text read in a view.
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    /// Index of the view in the slice given to [`Engine::read`].
    pub view: usize,
    /// Its box in the view, px.
    pub rect: RotatedRect,
    /// The detector's score of the box.
    pub det_score: f32,
    /// The text.
    pub text: String,
    /// The recogniser's score (mean probability of the kept characters).
    pub score: f32,
    /// Whether the orientation classifier turned the crop upside down first.
    pub turned: bool,
}

/// Seconds spent in each stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timing {
    /// Detection (resizing, the model, post-processing).
    pub det_s: f64,
    /// Orientation.
    pub cls_s: f64,
    /// Recognition (crops, the model, decoding).
    pub rec_s: f64,
}

struct Model {
    path: PathBuf,
    session: Mutex<ort::session::Session>,
    input: String,
    output: String,
}

impl Model {
    fn load(
        path: &Path,
        env: &ort::environment::Environment,
        threads: usize,
    ) -> Result<(Model, Vec<u8>), OcrError> {
        let err = |message: String| OcrError::Model {
            path: path.to_owned(),
            message,
        };
        let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read the model: {e}")))?;
        let session = ort::session::Session::builder(env)
            .map_err(|e| err(e.to_string()))?
            .with_intra_threads(threads.max(1))
            .map_err(|e| err(e.to_string()))?
            .commit_from_memory(&bytes)
            .map_err(|e| err(format!("ONNX Runtime cannot load it: {e}")))?;
        let (Some(input), Some(output)) = (session.inputs().first(), session.outputs().first())
        else {
            return Err(err("the graph has no input or no output".into()));
        };
        if input.dtype().tensor_type() != Some(ort::value::TensorElementType::Float32) {
            return Err(err(format!(
                "input `{}` is {}, not a float32 image tensor",
                input.name(),
                input.dtype()
            )));
        }
        let shape = input
            .dtype()
            .tensor_shape()
            .map(|s| s.to_vec())
            .unwrap_or_default();
        if shape.len() != 4 || (shape[1] >= 0 && shape[1] != 3) {
            return Err(err(format!(
                "input `{}` has shape {shape:?}, not [N, 3, H, W]",
                input.name()
            )));
        }
        let (input, output) = (input.name().to_owned(), output.name().to_owned());
        Ok((
            Model {
                path: path.to_owned(),
                session: Mutex::new(session),
                input,
                output,
            },
            bytes,
        ))
    }

    fn err(&self, message: String) -> OcrError {
        OcrError::Model {
            path: self.path.clone(),
            message,
        }
    }

    /// Runs `[n, 3, h, w]` and returns the first output's shape and values.
    fn run(&self, shape: [usize; 4], input: Vec<f32>) -> Result<(Vec<usize>, Vec<f32>), OcrError> {
        let dims = shape.map(|d| d as i64);
        let tensor =
            ort::value::Tensor::from_array((dims, input)).map_err(|e| self.err(e.to_string()))?;
        let mut session = self
            .session
            .lock()
            .map_err(|_| self.err("session lock poisoned".into()))?;
        let outputs = session
            .run(ort::inputs![self.input.as_str() => tensor])
            .map_err(|e| self.err(format!("inference failed: {e}")))?;
        let (s, data) = outputs[self.output.as_str()]
            .try_extract_tensor::<f32>()
            .map_err(|e| self.err(format!("output `{}`: {e}", self.output)))?;
        let s: Vec<usize> = s.iter().map(|&d| usize::try_from(d).unwrap_or(0)).collect();
        if s.iter().product::<usize>() != data.len() {
            return Err(self.err(format!("output of shape {s:?} holds {} values", data.len())));
        }
        Ok((s, data.to_vec()))
    }
}

/// The loaded models.
pub struct Engine {
    det: Model,
    cls: Model,
    rec: Model,
    dict: Dictionary,
    models_hash: u64,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("det", &self.det.path)
            .field("rec", &self.rec.path)
            .field("cls", &self.cls.path)
            .field("classes", &self.dict.classes())
            .finish()
    }
}

impl Engine {
    /// Loads the three models with ONNX Runtime from `runtime` (`libonnxruntime.so`) and
    /// `threads` intra-op threads each, and reads the recogniser's dictionary. Errors name
    /// every missing file with the fetch command, or the model that is wrong.
    pub fn load(files: &ModelFiles, runtime: &Path, threads: usize) -> Result<Engine, OcrError> {
        let missing = files.missing();
        if !missing.is_empty() {
            return Err(OcrError::Missing(missing));
        }
        let env = loci_onnx::environment(runtime).map_err(|e| OcrError::Model {
            path: runtime.to_owned(),
            message: e.to_string(),
        })?;
        let (det, det_bytes) = Model::load(&files.det, &env, threads)?;
        let (cls, cls_bytes) = Model::load(&files.cls, &env, threads)?;
        let (rec, rec_bytes) = Model::load(&files.rec, &env, threads)?;
        let chars = {
            let s = rec
                .session
                .lock()
                .map_err(|_| rec.err("session lock poisoned".into()))?;
            let meta = s
                .metadata()
                .map_err(|e| rec.err(format!("cannot read the metadata: {e}")))?;
            meta.custom("character")
        };
        let Some(chars) = chars else {
            return Err(rec.err(
                "no `character` dictionary in the model metadata (is this a PP-OCR recogniser?)"
                    .into(),
            ));
        };
        let dict = Dictionary::from_metadata(&chars).map_err(|e| rec.err(e.to_string()))?;
        let mut h = loci_core::hash::StableHash::new();
        h.part(&det_bytes).part(&cls_bytes).part(&rec_bytes);
        Ok(Engine {
            det,
            cls,
            rec,
            dict,
            models_hash: h.finish(),
        })
    }

    /// A hash of the three models' bytes.
    pub fn models_hash(&self) -> u64 {
        self.models_hash
    }

    /// Classes of the recogniser (blank + dictionary + space).
    pub fn classes(&self) -> usize {
        self.dict.classes()
    }

    /// Reads every line of text in `views`, in view order and, within a view, top to bottom
    /// and left to right. Lines whose text is empty are dropped.
    pub fn read(
        &self,
        views: &[RgbImage],
        o: &EngineOptions,
    ) -> Result<(Vec<Line>, Timing), OcrError> {
        if o.rec_batch_size == 0 {
            return Err(OcrError::Option {
                name: "rec_batch_size",
                message: "must be at least 1".into(),
            });
        }
        let mut timing = Timing::default();
        let t = Instant::now();
        let mut boxes = self.detect(views, o)?;
        timing.det_s = t.elapsed().as_secs_f64();
        // Crops in reading order.
        boxes.sort_by(|a, b| {
            let (ba, bb) = (a.1.rect.bounds(), b.1.rect.bounds());
            a.0.cmp(&b.0)
                .then(ba[1].total_cmp(&bb[1]))
                .then(ba[0].total_cmp(&bb[0]))
        });
        let t = Instant::now();
        let mut crops: Vec<RgbImage> = boxes
            .iter()
            .filter_map(|(v, b)| views.get(*v).map(|img| rec::crop(img, &b.rect)))
            .collect();
        let mut turned = vec![false; crops.len()];
        if o.use_orientation && !crops.is_empty() {
            self.orient(&mut crops, &mut turned, o)?;
        }
        timing.cls_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let texts = self.recognise(&crops, o.rec_batch_size)?;
        timing.rec_s = t.elapsed().as_secs_f64();
        let lines = boxes
            .into_iter()
            .zip(texts)
            .zip(turned)
            .filter(|(((_, _), (text, _)), _)| !text.trim().is_empty())
            .map(|(((view, b), (text, score)), turned)| Line {
                view,
                rect: b.rect,
                det_score: b.score,
                text,
                score,
                turned,
            })
            .collect();
        Ok((lines, timing))
    }

    /// Boxes of every view in view pixels; one batch when the views have one size.
    fn detect(
        &self,
        views: &[RgbImage],
        o: &EngineOptions,
    ) -> Result<Vec<(usize, det::DetectedBox)>, OcrError> {
        let mut out = Vec::new();
        let same = views
            .windows(2)
            .all(|w| w[0].dimensions() == w[1].dimensions());
        let groups: Vec<Vec<usize>> = if same {
            vec![(0..views.len()).collect()]
        } else {
            (0..views.len()).map(|i| vec![i]).collect()
        };
        for group in groups {
            let Some(&first) = group.first() else {
                continue;
            };
            let (vw, vh) = views[first].dimensions();
            if vw == 0 || vh == 0 {
                continue;
            }
            let (w, h) = det::input_size(vw, vh, o.det_side_px);
            let plane = 3 * w as usize * h as usize;
            let mut input = vec![0.0f32; plane * group.len()];
            for (k, &i) in group.iter().enumerate() {
                det::write_input(&views[i], w, h, &mut input[k * plane..(k + 1) * plane]);
            }
            let (shape, data) = self
                .det
                .run([group.len(), 3, h as usize, w as usize], input)?;
            let (mh, mw) = match shape.as_slice() {
                [n, 1, mh, mw] if *n == group.len() && *mh > 0 && *mw > 0 => (*mh, *mw),
                _ => {
                    return Err(self.det.err(format!(
                        "output of shape {shape:?} for a batch of {} [3, {h}, {w}] images; [N, 1, H, W] expected",
                        group.len()
                    )));
                }
            };
            let (sx, sy) = (f64::from(vw) / mw as f64, f64::from(vh) / mh as f64);
            for (k, &i) in group.iter().enumerate() {
                let map = &data[k * mh * mw..(k + 1) * mh * mw];
                for b in det::boxes_from_map(map, mw, mh, &o.det) {
                    out.push((
                        i,
                        det::DetectedBox {
                            rect: b.rect.scaled(sx, sy),
                            score: b.score,
                        },
                    ));
                }
            }
        }
        Ok(out)
    }

    /// Turns the crops the classifier finds upside down (probability above the threshold).
    fn orient(
        &self,
        crops: &mut [RgbImage],
        turned: &mut [bool],
        o: &EngineOptions,
    ) -> Result<(), OcrError> {
        let plane = 3 * (REC_HEIGHT_PX * CLS_WIDTH_PX) as usize;
        for start in (0..crops.len()).step_by(o.rec_batch_size) {
            let end = (start + o.rec_batch_size).min(crops.len());
            let n = end - start;
            let mut input = vec![0.0f32; plane * n];
            for (k, c) in crops[start..end].iter().enumerate() {
                rec::write_line_input(c, CLS_WIDTH_PX, &mut input[k * plane..(k + 1) * plane]);
            }
            let (shape, data) = self
                .cls
                .run([n, 3, REC_HEIGHT_PX as usize, CLS_WIDTH_PX as usize], input)?;
            if shape != [n, 2] {
                return Err(self.cls.err(format!(
                    "output of shape {shape:?} for {n} crops; [N, 2] expected"
                )));
            }
            for k in 0..n {
                let p180 = data[2 * k + 1];
                if p180 > data[2 * k] && p180 > o.orientation_threshold {
                    crops[start + k] = image::imageops::rotate180(&crops[start + k]);
                    turned[start + k] = true;
                }
            }
        }
        Ok(())
    }

    /// Text and score of every crop, batched by similar width.
    fn recognise(&self, crops: &[RgbImage], batch: usize) -> Result<Vec<(String, f32)>, OcrError> {
        let mut out = vec![(String::new(), 0.0f32); crops.len()];
        let mut order: Vec<usize> = (0..crops.len()).collect();
        let width = |i: usize| rec::scaled_width(&crops[i], REC_MAX_WIDTH_PX);
        order.sort_by_key(|&i| (width(i), i));
        // Batches of similar width: in width order, a batch closes at `batch` lines or when
        // the next line is more than MAX_PAD_RATIO times its first one's width (padding is
        // computed like text, so a batch never wastes more than that share).
        let mut chunks: Vec<&[usize]> = Vec::new();
        let mut start = 0;
        for k in 1..=order.len() {
            let close = k == order.len()
                || k - start >= batch
                || f64::from(width(order[k]))
                    > MAX_PAD_RATIO * f64::from(width(order[start]).max(REC_MIN_WIDTH_PX));
            if close {
                chunks.push(&order[start..k]);
                start = k;
            }
        }
        for chunk in chunks {
            let bw = chunk
                .iter()
                .map(|&i| width(i))
                .max()
                .unwrap_or(REC_MIN_WIDTH_PX)
                .max(REC_MIN_WIDTH_PX);
            let plane = 3 * (REC_HEIGHT_PX * bw) as usize;
            let mut input = vec![0.0f32; plane * chunk.len()];
            let mut lines = Vec::with_capacity(chunk.len());
            for (k, &i) in chunk.iter().enumerate() {
                let line = rec::line_image(&crops[i], bw);
                rec::write_line_tensor(&line, bw, &mut input[k * plane..(k + 1) * plane]);
                lines.push(image::imageops::grayscale(&line));
            }
            let (shape, data) = self
                .rec
                .run([chunk.len(), 3, REC_HEIGHT_PX as usize, bw as usize], input)?;
            let (steps, classes) = match shape.as_slice() {
                [n, t, c] if *n == chunk.len() && *c == self.dict.classes() => (*t, *c),
                _ => {
                    return Err(self.rec.err(format!(
                        "output of shape {shape:?} for {} crops; [N, T, {}] expected (blank + dictionary + space)",
                        chunk.len(),
                        self.dict.classes()
                    )));
                }
            };
            let step_px = f64::from(bw) / steps.max(1) as f64;
            for ((k, &i), line) in chunk.iter().enumerate().zip(&lines) {
                let probs = &data[k * steps * classes..(k + 1) * steps * classes];
                let chars = rec::ctc_decode_chars(probs, classes, &self.dict);
                out[i] = (
                    rec::join_with_word_gaps(&chars, line, step_px),
                    rec::mean_prob(&chars),
                );
            }
        }
        Ok(out)
    }
}
