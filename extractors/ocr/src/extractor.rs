//! [`OcrExtractor`]: options, a panorama → its read text and annotations, and the
//! [`loci_core::Extractor`] implementation for live runs.

use crate::det::DetOptions;
use crate::engine::{Engine, EngineOptions, ModelFiles, OcrError, Timing};
use crate::seams::{TURNED_YAWS_DEG, keep_once};
use crate::text::{Lexicon, TextOptions, tags_of};
use loci_core::{Annotation, ComponentError, Confidence, Extractor, Panorama, TagBundle};
use loci_extractor_vlm::answer::BoundingBox;
use loci_extractor_vlm::extract::ViewOptions;
use loci_extractor_vlm::pinhole::{Panorama as PanoramaImage, VIEW_FOV_DEG, VIEW_YAWS_DEG};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Registry name.
pub const NAME: &str = loci_config::names::OCR;

/// Model name written into records.
pub const MODEL: &str = "PP-OCRv4";

/// Most ONNX Runtime threads per model an option may ask for.
pub const MAX_THREADS: usize = 256;

/// Version of the text → tag rules (part of every record's `prompt_version`).
pub const RULES_VERSION: &str = "ocr-v1";

/// Options of the OCR extractor. Strict (unknown keys are errors); every key has a default.
/// Each field's doc comment is its documentation line (`loci plugin list`, the plugin
/// schema, docs/ocr-extractor.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct OcrOptions {
    /// Folder of det.onnx, rec.onnx, cls.onnx (empty: pp-ocrv4 in the models folder,
    /// $LOCI_MODELS_DIR or the install root's models/).
    pub models_dir: PathBuf,
    /// libonnxruntime.so (empty: onnxruntime/libonnxruntime.so in the models folder).
    pub onnx_runtime: PathBuf,
    /// Panorama images for live runs: a VIGOR-named directory or a CSV path,lat,lon (empty:
    /// each panorama's image path).
    pub panoramas: PathBuf,
    /// Side of the four pinhole views, px (0: 1024, 2048 for panoramas wider than 4096).
    pub view_px: u32,
    /// Longer side of the detector input, px (a 1024 px view is scaled to it).
    pub det_side_px: u32,
    /// Binarisation threshold of the detection map (PP-OCRv4: 0.3).
    #[serde(serialize_with = "loci_config::f32_shortest")]
    pub det_threshold: f32,
    /// Least mean detection probability in a box (PP-OCRv4: 0.5).
    #[serde(serialize_with = "loci_config::f32_shortest")]
    pub box_threshold: f32,
    /// Growth of detected boxes (PP-OCRv4: 1.6).
    pub unclip_ratio: f64,
    /// Check each line's orientation and turn upside-down ones (PP-OCR's `use_cls`).
    pub use_orientation: bool,
    /// Least upside-down probability before a line is turned (PP-OCR: 0.9).
    #[serde(serialize_with = "loci_config::f32_shortest")]
    pub orientation_threshold: f32,
    /// Least recognition score (mean character probability) of a line that becomes an
    /// annotation; lower lines stay in the record's `texts`, marked not kept.
    #[serde(serialize_with = "loci_config::f32_shortest")]
    pub min_text_score: f32,
    /// Least letters of a name.
    pub min_name_chars: usize,
    /// Lines per recogniser batch.
    pub rec_batch_size: usize,
    /// Lexicon file, JSON `{"key=value": [words]}` (empty: the shipped
    /// extractors/ocr/lexicon.json).
    pub lexicon: PathBuf,
    /// ONNX Runtime threads per model (0: every core).
    pub threads: usize,
    /// Also read four views turned by 45° (the seams of the four views are their centres)
    /// and keep each text once, from the view where it is whole and most central: a sign on
    /// a seam is read whole; twice the views, about twice the reading time.
    pub seam_views: bool,
}

impl Default for OcrOptions {
    fn default() -> Self {
        let d = DetOptions::default();
        OcrOptions {
            models_dir: PathBuf::new(),
            onnx_runtime: PathBuf::new(),
            panoramas: PathBuf::new(),
            view_px: 0,
            det_side_px: 736,
            det_threshold: d.threshold,
            box_threshold: d.box_threshold,
            unclip_ratio: d.unclip_ratio,
            use_orientation: true,
            orientation_threshold: 0.9,
            min_text_score: 0.8,
            min_name_chars: 3,
            rec_batch_size: 8,
            lexicon: PathBuf::new(),
            threads: 0,
            seam_views: true,
        }
    }
}

fn non_empty(p: &Path) -> Option<&Path> {
    (!p.as_os_str().is_empty()).then_some(p)
}

impl OcrOptions {
    /// Range checks; the error names the option.
    pub fn validate(&self) -> Result<(), OcrError> {
        let bad = |name: &'static str, message: String| Err(OcrError::Option { name, message });
        let unit = |v: f32| v.is_finite() && (0.0..=1.0).contains(&v);
        if self.view_px != 0 && !(64..=8192).contains(&self.view_px) {
            return bad(
                "view_px",
                format!("{} is outside 64–8192 (or 0)", self.view_px),
            );
        }
        if !(32..=4096).contains(&self.det_side_px) {
            return bad(
                "det_side_px",
                format!("{} is outside 32–4096", self.det_side_px),
            );
        }
        for (name, v) in [
            ("det_threshold", self.det_threshold),
            ("box_threshold", self.box_threshold),
            ("orientation_threshold", self.orientation_threshold),
            ("min_text_score", self.min_text_score),
        ] {
            if !unit(v) {
                return bad(name, format!("{v} is not in [0, 1]"));
            }
        }
        if !(self.unclip_ratio.is_finite() && (0.0..=10.0).contains(&self.unclip_ratio)) {
            return bad(
                "unclip_ratio",
                format!("{} is not in [0, 10]", self.unclip_ratio),
            );
        }
        if !(1..=256).contains(&self.rec_batch_size) {
            return bad(
                "rec_batch_size",
                format!("{} is outside 1–256", self.rec_batch_size),
            );
        }
        // ONNX Runtime crashes far above the core count (100000 threads segfaulted).
        if self.threads > MAX_THREADS {
            return bad(
                "threads",
                format!(
                    "{} is outside 0–{MAX_THREADS} (0: every core)",
                    self.threads
                ),
            );
        }
        if !(1..=64).contains(&self.min_name_chars) {
            return bad(
                "min_name_chars",
                format!("{} is outside 1–64", self.min_name_chars),
            );
        }
        Ok(())
    }

    fn engine_options(&self) -> EngineOptions {
        EngineOptions {
            det: DetOptions {
                threshold: self.det_threshold,
                box_threshold: self.box_threshold,
                unclip_ratio: self.unclip_ratio,
                ..DetOptions::default()
            },
            det_side_px: self.det_side_px,
            use_orientation: self.use_orientation,
            orientation_threshold: self.orientation_threshold,
            rec_batch_size: self.rec_batch_size,
        }
    }

    /// The options that change what is read, as canonical JSON (paths and threads left out).
    fn output_affecting(&self) -> String {
        let v = serde_json::json!({
            "view_px": self.view_px,
            "det_side_px": self.det_side_px,
            "det_threshold": self.det_threshold,
            "box_threshold": self.box_threshold,
            "unclip_ratio": self.unclip_ratio,
            "use_orientation": self.use_orientation,
            "orientation_threshold": self.orientation_threshold,
            "min_text_score": self.min_text_score,
            "min_name_chars": self.min_name_chars,
            "rec_batch_size": self.rec_batch_size,
            "seam_views": self.seam_views,
        });
        v.to_string()
    }
}

/// One line of read text as a record keeps it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReadText {
    /// The text as recognised.
    pub text: String,
    /// Recognition score (mean character probability).
    pub score: f32,
    /// Detection score of its box.
    pub det_score: f32,
    /// Its box in its view (the VLM's format: yaw 0/90/180/270 — or 45/135/225/315 for the
    /// seam views — 0–1000 scaled, (0, 0) top left).
    pub bounding_box: BoundingBox,
    /// Whether the orientation classifier turned it upside down.
    pub turned: bool,
    /// Whether it became an annotation (score at least `min_text_score` and tags found).
    pub kept: bool,
    /// The tags it gave (empty when not kept).
    pub tags: BTreeMap<String, String>,
}

/// What one panorama gave.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Reading {
    /// Every line read (each sign once), in view order, then top to bottom.
    pub texts: Vec<ReadText>,
    /// The kept lines' tags, one annotation each.
    pub annotations: Vec<BTreeMap<String, String>>,
    /// Their confidences (from the recognition score: ≥ 0.95 high, ≥ 0.85 medium, else low).
    pub confidences: Vec<Confidence>,
    /// Their bearings, degrees clockwise from north: the azimuth of the ray through the
    /// centre of the line's box in its view ([`bearing_of_box`]).
    pub bearings_deg: Vec<f64>,
    /// Seconds per stage.
    pub timing: Timing,
}

impl Reading {
    /// The kept lines as near annotations, each with its confidence and bearing (text is read
    /// where it stands); lines left with no vocabulary tag are dropped. What the extractor
    /// returns and what `loci extract --backend ocr` writes.
    pub fn to_annotations(&self) -> Vec<Annotation> {
        self.annotations
            .iter()
            .zip(&self.confidences)
            .zip(&self.bearings_deg)
            .map(|((tags, c), &b)| Annotation {
                bearing_deg: loci_core::normalize_bearing_deg(b),
                ..Annotation::near(TagBundle::pruned(tags.iter()), Some(*c))
            })
            .filter(|a| !a.tags.is_empty())
            .collect()
    }
}

/// The OCR extractor: models, lexicon and options, loaded once.
pub struct OcrExtractor {
    engine: Engine,
    options: OcrOptions,
    lexicon: Lexicon,
    version: String,
    images: HashMap<String, PathBuf>,
}

impl std::fmt::Debug for OcrExtractor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OcrExtractor")
            .field("engine", &self.engine)
            .field("version", &self.version)
            .finish()
    }
}

/// The models folder (`loci_core::install::models_dir`: `$LOCI_MODELS_DIR`, else the
/// install root's `models/`).
pub fn default_models_dir() -> PathBuf {
    loci_core::install::models_dir()
}

/// The confidence of a recognition score.
pub fn confidence_of(score: f32) -> Confidence {
    if score >= 0.95 {
        Confidence::High
    } else if score >= 0.85 {
        Confidence::Medium
    } else {
        Confidence::Low
    }
}

impl OcrExtractor {
    /// Validates `options`, loads the lexicon and the models (`models` is the models folder
    /// the empty `models_dir` and `onnx_runtime` resolve against) and lists the panoramas.
    pub fn new(options: OcrOptions, models: &Path) -> Result<OcrExtractor, OcrError> {
        options.validate()?;
        let (lexicon, lexicon_text) = match non_empty(&options.lexicon) {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| crate::text::LexiconError {
                    source_name: p.display().to_string(),
                    message: format!("cannot read it: {e}"),
                })?;
                (Lexicon::parse(&text, &p.display().to_string())?, text)
            }
            None => (Lexicon::shipped()?, crate::text::DEFAULT_LEXICON.to_owned()),
        };
        let dir = non_empty(&options.models_dir)
            .map_or_else(|| models.join("pp-ocrv4"), Path::to_path_buf);
        let runtime = non_empty(&options.onnx_runtime).map_or_else(
            || models.join("onnxruntime/libonnxruntime.so"),
            Path::to_path_buf,
        );
        let threads = if options.threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            options.threads
        };
        let files = ModelFiles::in_dir(&dir);
        let mut missing = files.missing();
        if !runtime.is_file() {
            missing.push(runtime.clone());
        }
        if !missing.is_empty() {
            return Err(OcrError::Missing(missing));
        }
        let engine = Engine::load(&files, &runtime, threads)?;
        let mut h = loci_core::hash::StableHash::new();
        h.part(&engine.models_hash().to_le_bytes())
            .part(options.output_affecting().as_bytes())
            .part(lexicon_text.as_bytes());
        let version = format!("{RULES_VERSION}+{:016x}", h.finish());
        let images = match non_empty(&options.panoramas) {
            Some(p) => loci_extractor_vlm::batch::list_panoramas(p)
                .map_err(|e| OcrError::Option {
                    name: "panoramas",
                    message: e.to_string(),
                })?
                .into_iter()
                .map(|p| (p.id, p.path))
                .collect(),
            None => HashMap::new(),
        };
        Ok(OcrExtractor {
            engine,
            options,
            lexicon,
            version,
            images,
        })
    }

    /// The record version: the rules' version and a hash of the models, the lexicon and the
    /// options that change what is read.
    pub fn version(&self) -> &str {
        &self.version
    }

    /// The options.
    pub fn options(&self) -> &OcrOptions {
        &self.options
    }

    /// The lexicon in use.
    pub fn lexicon(&self) -> &Lexicon {
        &self.lexicon
    }

    /// Reads a panorama: four pinhole views (yaw 0°, 90°, 180°, 270°) — and with
    /// `seam_views` four more at 45°, 135°, 225°, 315°, each text kept once
    /// ([`crate::seams::keep_once`]) — every line of text, and the tags of the lines that
    /// pass the threshold.
    pub fn read(&self, pano: &PanoramaImage) -> Result<Reading, ReadError> {
        let side = ViewOptions {
            side_px: (self.options.view_px != 0).then_some(self.options.view_px),
            ..ViewOptions::default()
        }
        .side_for(pano);
        let image_error =
            |e: loci_extractor_vlm::pinhole::PanoramaError| ReadError::Image(e.to_string());
        let mut views = pano.four_views(side).map_err(image_error)?;
        let mut yaws: Vec<f64> = VIEW_YAWS_DEG.to_vec();
        if self.options.seam_views {
            let turned: Vec<_> = std::thread::scope(|s| {
                let handles: Vec<_> = TURNED_YAWS_DEG
                    .iter()
                    .map(|&y| s.spawn(move || pano.view(y, VIEW_FOV_DEG, side)))
                    .collect();
                handles
                    .into_iter()
                    .zip(TURNED_YAWS_DEG)
                    .map(|(h, y)| {
                        h.join()
                            .unwrap_or_else(|_| pano.view(y, VIEW_FOV_DEG, side))
                    })
                    .collect()
            });
            for v in turned {
                views.push(v.map_err(image_error)?);
            }
            yaws.extend(TURNED_YAWS_DEG);
        }
        let (mut lines, timing) = self
            .engine
            .read(&views, &self.options.engine_options())
            .map_err(ReadError::Ocr)?;
        if self.options.seam_views {
            lines = keep_once(lines, &yaws, side);
        }
        let text_opts = TextOptions {
            min_name_chars: self.options.min_name_chars,
        };
        let mut out = Reading {
            timing,
            ..Reading::default()
        };
        for l in lines {
            let tags = if l.score >= self.options.min_text_score {
                tags_of(&l.text, &self.lexicon, &text_opts)
            } else {
                BTreeMap::new()
            };
            let kept = !tags.is_empty();
            let (w, h) = views.get(l.view).map_or((1.0, 1.0), |v| {
                (f64::from(v.width()), f64::from(v.height()))
            });
            let [x0, y0, x1, y1] = l.rect.bounds();
            if kept {
                out.annotations.push(tags.clone());
                out.confidences.push(confidence_of(l.score));
                let yaw = yaws.get(l.view).copied().unwrap_or(0.0);
                out.bearings_deg
                    .push(bearing_of_box(yaw, w, h, [x0, y0, x1, y1]));
            }
            let s = |v: f64, d: f64| ((v / d).clamp(0.0, 1.0) * 1000.0).round();
            out.texts.push(ReadText {
                text: l.text,
                score: l.score,
                det_score: l.det_score,
                bounding_box: BoundingBox {
                    yaw_angle: yaws.get(l.view).copied().unwrap_or(0.0) as i64,
                    ymin: s(y0, h),
                    xmin: s(x0, w),
                    ymax: s(y1, h),
                    xmax: s(x1, w),
                },
                turned: l.turned,
                kept,
                tags,
            });
        }
        Ok(out)
    }

    /// Reads a panorama file (JPEG or PNG, 2:1).
    pub fn read_file(&self, path: &Path) -> Result<Reading, ReadError> {
        let pano = PanoramaImage::open(path).map_err(|e| ReadError::Image(e.to_string()))?;
        self.read(&pano)
    }
}

/// The bearing of box `[x0, y0, x1, y1]` (view pixels) in the `w × h` pinhole view at
/// `yaw_deg` ([`VIEW_FOV_DEG`]), degrees clockwise from north: the mean of the azimuths of
/// its left and right edges at its middle row (a pinhole view stretches azimuth towards its
/// edges, so the box's pixel centre would pull a wide sign outwards). Text on a sign is read
/// where it stands, so a near annotation from OCR knows its direction.
pub fn bearing_of_box(yaw_deg: f64, w: f64, h: f64, b: [f64; 4]) -> f64 {
    // The views are square; the row is scaled to the same side.
    let cy = (b[1] + b[3]) / 2.0 * w / h.max(1.0);
    match loci_extractor_vlm::pinhole::Pinhole::new(yaw_deg, VIEW_FOV_DEG, w.max(1.0) as u32) {
        Ok(view) => {
            let left = view.direction_of(b[0], cy).0;
            let right = view.direction_of(b[2], cy).0;
            // Both within one 90° view: their difference, wrapped, is below 180°.
            let span = (right - left).rem_euclid(360.0);
            (left + span / 2.0).rem_euclid(360.0)
        }
        Err(_) => yaw_deg,
    }
}

/// Why a panorama could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The image is unreadable or not a panorama.
    #[error("{0}")]
    Image(String),
    /// The models failed.
    #[error(transparent)]
    Ocr(OcrError),
}

impl Extractor for OcrExtractor {
    fn name(&self) -> &str {
        NAME
    }

    /// Errors (stopping a run) when the panorama has no image or it cannot be read: a silent
    /// empty answer would make the run odometry-only without anyone noticing.
    fn extract(&self, panorama: &Panorama) -> Result<Vec<Annotation>, ComponentError> {
        let path = loci_extractor_vlm::batch::image_of(
            panorama,
            &self.images,
            "the extractor's own `panoramas` option",
        )
        .map_err(|m| ComponentError::new(NAME, m))?;
        let r = self
            .read_file(path)
            .map_err(|e| ComponentError::new(NAME, format!("panorama {}: {e}", panorama.id)))?;
        Ok(r.to_annotations())
    }
}
