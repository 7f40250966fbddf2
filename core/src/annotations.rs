//! The annotation file format: what an extractor saw in each panorama, one JSON object per
//! line (JSONL), written by VLM extraction runs and replayed by `loci run`.
//!
//! ```json
//! {"panorama_id": "pano-0042", "lat_deg": 60.1702, "lon_deg": 24.9411, "status": "done",
//!  "annotations": [
//!    {"tags": {"amenity": "cafe", "name": "Kahvila Sävy"}, "confidence": "high"},
//!    {"highway": "residential", "name": "Annankatu"}],
//!  "model": "gemini-3-flash", "prompt_version": "extraction-v1+3f2a9c1e"}
//! ```
//!
//! * `panorama_id` (required): matches the panorama ids of the path file (trajectory rows'
//!   `id` column) or the ids an extraction run was given.
//! * `lat_deg`, `lon_deg` (optional): where the panorama was taken; used by `loci fit-sigma`.
//! * `status` (optional, default `"done"`): `"done"` (also read as `"ok"`) or `"failed"`;
//!   failed records carry no annotations and never replace a done record of the same panorama.
//! * `annotations` (default empty): each either a plain tag object `{key: value, …}` (what
//!   `loci extract` writes) or `{"tags": {key: value, …}, "confidence": "high|medium|low",
//!   "bearing_deg": 123.4, "range": "near|far", …}`. `bearing_deg` (optional) is the azimuth
//!   at which the landmark is seen, degrees clockwise from north (wrapped to [0, 360)); `range`
//!   (optional, default `"near"`) says whether it stands in the observer's patch (`near`, what
//!   the MSM expert uses) or is seen from afar (`far`, what the `bearing` expert uses; a far
//!   annotation must carry `bearing_deg`).
//! * Any other field (model, prompt version, token usage, latency, ids) is allowed and kept.
//!
//! Tags are pruned to the 108-key vocabulary on reading; an annotation left with no tag is
//! dropped and counted, never an error. When a panorama has several `ok` records, the last
//! one wins (a rerun supersedes an earlier answer).

use crate::tags::TagBundle;
use crate::traits::{Annotation, Confidence, SightRange, normalize_bearing_deg};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// The `model` field `loci simulate` writes into each record: annotations made by the VLM
/// simulator from the true poses. A run that replays them counts its observations as
/// simulated (`summary.json`'s `evaluation`).
pub const SIMULATED_MODEL: &str = "loci-simulated";

/// Outcome of extracting one panorama.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RecordStatus {
    /// The extractor answered.
    #[default]
    #[serde(rename = "done", alias = "ok")]
    Ok,
    /// The extractor failed for good (after retries).
    Failed,
}

/// One annotation as stored: raw tags, before pruning. Reads both forms of the module docs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StoredAnnotation {
    /// `key: value` tags as the extractor wrote them.
    pub tags: BTreeMap<String, String>,
    /// Confidence, when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<Confidence>,
    /// Bearing at which it is seen, degrees clockwise from north in [0, 360), when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bearing_deg: Option<f32>,
    /// Near (default; not written) or far.
    #[serde(default, skip_serializing_if = "is_near")]
    pub range: SightRange,
    /// Other fields (bounding boxes, descriptions), kept as they are.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl<'de> Deserialize<'de> for StoredAnnotation {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut m = serde_json::Map::<String, serde_json::Value>::deserialize(d)?;
        if let Some(serde_json::Value::Object(_)) = m.get("tags") {
            let tags = match m.remove("tags") {
                Some(t) => serde_json::from_value(t).map_err(D::Error::custom)?,
                None => BTreeMap::new(),
            };
            let confidence = match m.remove("confidence") {
                None | Some(serde_json::Value::Null) => None,
                Some(c) => Some(serde_json::from_value(c).map_err(D::Error::custom)?),
            };
            let bearing_deg = match m.remove("bearing_deg") {
                None | Some(serde_json::Value::Null) => None,
                Some(b) => {
                    let v = b.as_f64().ok_or_else(|| {
                        D::Error::custom(format!("`bearing_deg` must be a number, got {b}"))
                    })?;
                    Some(normalize_bearing_deg(v).ok_or_else(|| {
                        D::Error::custom(format!("`bearing_deg` must be finite, got {v}"))
                    })?)
                }
            };
            let range: SightRange = match m.remove("range") {
                None | Some(serde_json::Value::Null) => SightRange::Near,
                Some(r) => serde_json::from_value(r.clone()).map_err(|_| {
                    D::Error::custom(format!("`range` must be \"near\" or \"far\", got {r}"))
                })?,
            };
            if range == SightRange::Far && bearing_deg.is_none() {
                return Err(D::Error::custom(
                    "a far annotation (`range: \"far\"`) needs `bearing_deg`",
                ));
            }
            return Ok(StoredAnnotation {
                tags,
                confidence,
                bearing_deg,
                range,
                extra: m,
            });
        }
        // A plain tag object: every value a string.
        let mut tags = BTreeMap::new();
        for (k, v) in m {
            match v {
                serde_json::Value::String(v) => {
                    tags.insert(k, v);
                }
                other => {
                    return Err(D::Error::custom(format!(
                        "annotation tag `{k}` must be a string, got {other}"
                    )));
                }
            }
        }
        Ok(StoredAnnotation {
            tags,
            confidence: None,
            bearing_deg: None,
            range: SightRange::Near,
            extra: serde_json::Map::new(),
        })
    }
}

fn is_near(r: &SightRange) -> bool {
    *r == SightRange::Near
}

/// One line of an annotation file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AnnotationRecord {
    /// Panorama id.
    pub panorama_id: String,
    /// Latitude of the panorama, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lat_deg: Option<f64>,
    /// Longitude of the panorama, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lon_deg: Option<f64>,
    /// Whether extraction succeeded.
    #[serde(default)]
    pub status: RecordStatus,
    /// The annotations.
    #[serde(default)]
    pub annotations: Vec<StoredAnnotation>,
    /// Other fields (model, prompt version, usage, latency), kept as they are.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl AnnotationRecord {
    /// The annotations pruned to the vocabulary; returns them with the number dropped for
    /// having no vocabulary tag left.
    pub fn pruned_annotations(&self) -> (Vec<Annotation>, usize) {
        StoredAnnotation::pruned(&self.annotations)
    }
}

impl StoredAnnotation {
    /// `stored` pruned to the vocabulary (what every reader of annotation JSONL and
    /// `loci serve` use); returns the annotations with the number dropped for having no
    /// vocabulary tag left.
    pub fn pruned(stored: &[StoredAnnotation]) -> (Vec<Annotation>, usize) {
        let mut dropped = 0;
        let mut out = Vec::with_capacity(stored.len());
        for a in stored {
            let tags = TagBundle::pruned(a.tags.iter());
            if tags.is_empty() {
                dropped += 1;
            } else {
                out.push(Annotation {
                    tags,
                    confidence: a.confidence,
                    bearing_deg: a.bearing_deg,
                    range: a.range,
                });
            }
        }
        (out, dropped)
    }
}

impl From<&Annotation> for StoredAnnotation {
    /// An annotation as the annotation JSONL stores it (tags and confidence).
    fn from(a: &Annotation) -> Self {
        StoredAnnotation {
            tags: a
                .tags
                .iter()
                .map(|(k, v)| (k.to_owned(), v.to_owned()))
                .collect(),
            confidence: a.confidence,
            bearing_deg: a.bearing_deg,
            range: a.range,
            extra: serde_json::Map::new(),
        }
    }
}

/// An annotation as `loci extract` writes it: a plain tag object `{key: value, …}` when it is
/// near and carries no bearing (the paper's form, and what earlier files hold), otherwise the
/// tags form with `bearing_deg`, `range` and `confidence`. Reads either form.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(transparent)]
pub struct WrittenAnnotation(pub StoredAnnotation);

impl WrittenAnnotation {
    /// The value of tag `key`.
    pub fn get(&self, key: &str) -> Option<&String> {
        self.0.tags.get(key)
    }
}

impl From<&Annotation> for WrittenAnnotation {
    fn from(a: &Annotation) -> Self {
        WrittenAnnotation(StoredAnnotation::from(a))
    }
}

impl Serialize for WrittenAnnotation {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let a = &self.0;
        if a.range == SightRange::Near && a.bearing_deg.is_none() && a.extra.is_empty() {
            a.tags.serialize(s)
        } else {
            a.serialize(s)
        }
    }
}

/// Errors reading an annotation file.
#[derive(Debug, thiserror::Error)]
pub enum AnnotationFileError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line is not a valid record.
    #[error("{}:{line}: not an annotation record: {message}", path.display())]
    BadLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The parser's message.
        message: String,
    },
}

/// The records of a file, indexed by panorama id, with reading statistics.
#[derive(Clone, Debug, Default)]
pub struct AnnotationSet {
    /// For each panorama id, its pruned annotations (from the last `ok` record).
    pub by_panorama: HashMap<String, Vec<Annotation>>,
    /// Records whose status is `failed` and that no `ok` record superseded.
    pub failed: Vec<String>,
    /// Lines read.
    pub records: usize,
    /// Annotations dropped for having no vocabulary tag.
    pub dropped_empty: usize,
    /// Records in file order (for callers that need positions or extra fields).
    pub all: Vec<AnnotationRecord>,
}

impl AnnotationSet {
    /// Records written by the VLM simulator (`model` = [`SIMULATED_MODEL`]).
    pub fn simulated_records(&self) -> usize {
        self.all
            .iter()
            .filter(|r| r.extra.get("model").and_then(|m| m.as_str()) == Some(SIMULATED_MODEL))
            .count()
    }

    /// Reads a JSONL annotation file (see the module docs). Blank lines are skipped.
    pub fn read(path: &Path) -> Result<AnnotationSet, AnnotationFileError> {
        let text = crate::io::read_text(path).map_err(|source| AnnotationFileError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mut set = AnnotationSet::default();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let rec: AnnotationRecord =
                serde_json::from_str(line).map_err(|e| AnnotationFileError::BadLine {
                    path: path.to_owned(),
                    line: i + 1,
                    message: e.to_string(),
                })?;
            let position_ok = match (rec.lat_deg, rec.lon_deg) {
                (None, None) => true,
                (Some(lat), Some(lon)) => crate::frame::LatLon::new(lat, lon).is_valid(),
                _ => false,
            };
            if !position_ok {
                return Err(AnnotationFileError::BadLine {
                    path: path.to_owned(),
                    line: i + 1,
                    message: {
                        let show =
                            |v: Option<f64>| v.map_or("missing".to_owned(), crate::error::number);
                        format!(
                            "panorama {:?}: lat_deg {}, lon_deg {} is not a position (give both or neither, latitude in [-90, 90], longitude in [-180, 180])",
                            rec.panorama_id,
                            show(rec.lat_deg),
                            show(rec.lon_deg)
                        )
                    },
                });
            }
            set.records += 1;
            match rec.status {
                RecordStatus::Ok => {
                    let (anns, dropped) = rec.pruned_annotations();
                    set.dropped_empty += dropped;
                    set.failed.retain(|id| id != &rec.panorama_id);
                    set.by_panorama.insert(rec.panorama_id.clone(), anns);
                }
                RecordStatus::Failed => {
                    if !set.by_panorama.contains_key(&rec.panorama_id) {
                        set.failed.push(rec.panorama_id.clone());
                    }
                }
            }
            set.all.push(rec);
        }
        Ok(set)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_prunes_and_lets_the_last_ok_record_win() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("a.jsonl");
        std::fs::write(
            &f,
            concat!(
                r#"{"panorama_id":"p1","status":"failed","error":"timeout"}"#,
                "\n",
                r#"{"panorama_id":"p1","lat_deg":60.1,"lon_deg":24.9,"model":"m","annotations":[{"tags":{"amenity":"cafe","name":"A","colour":"red"},"confidence":"high"},{"tags":{"wikidata":"Q1"}}]}"#,
                "\n\n",
                r#"{"panorama_id":"p2","annotations":[]}"#,
                "\n",
                r#"{"panorama_id":"p3","status":"failed"}"#,
                "\n",
                r#"{"panorama_id":"p4","status":"done","annotations":[{"highway":"residential","name":"Annankatu","fixme":"x"}]}"#,
                "\n"
            ),
        )
        .unwrap();
        let set = AnnotationSet::read(&f).unwrap();
        assert_eq!(set.records, 5);
        assert_eq!(set.dropped_empty, 1);
        assert_eq!(set.failed, vec!["p3".to_string()]);
        let p1 = &set.by_panorama["p1"];
        assert_eq!(p1.len(), 1);
        assert_eq!(p1[0].tags.to_string(), "amenity=cafe; name=A");
        assert_eq!(p1[0].confidence, Some(Confidence::High));
        assert!(set.by_panorama["p2"].is_empty());
        assert_eq!(set.all[1].extra["model"], "m");
        // The plain tag-object form, with status "done".
        let p4 = &set.by_panorama["p4"];
        assert_eq!(
            p4[0].tags.to_string(),
            "highway=residential; name=Annankatu"
        );
        assert_eq!(p4[0].confidence, None);
        std::fs::write(
            &f,
            "{\"panorama_id\":\"x\",\"annotations\":[{\"name\":3}]}\n",
        )
        .unwrap();
        let err = AnnotationSet::read(&f).unwrap_err().to_string();
        assert!(
            err.contains("a.jsonl:1") && err.contains("`name` must be a string"),
            "{err}"
        );

        std::fs::write(&f, "{\"panorama_id\":\"x\"}\n{\"annotations\":[]}\n").unwrap();
        let err = AnnotationSet::read(&f).unwrap_err().to_string();
        assert!(
            err.contains("a.jsonl:2") && err.contains("panorama_id"),
            "{err}"
        );
    }

    #[test]
    fn bearings_and_ranges_are_read_normalised_and_written_back() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("a.jsonl");
        std::fs::write(
            &f,
            concat!(
                r#"{"panorama_id":"p1","annotations":["#,
                r#"{"tags":{"man_made":"tower"},"bearing_deg":-10.0,"range":"far"},"#,
                r#"{"tags":{"amenity":"cafe"},"bearing_deg":725.5},"#,
                r#"{"tags":{"shop":"bakery"},"range":"near"}]}"#,
                "\n"
            ),
        )
        .unwrap();
        let set = AnnotationSet::read(&f).unwrap();
        let p1 = &set.by_panorama["p1"];
        assert_eq!(p1[0].range, SightRange::Far);
        assert_eq!(p1[0].bearing_deg, Some(350.0));
        assert!(p1[1].is_near());
        assert_eq!(p1[1].bearing_deg, Some(5.5));
        assert_eq!((p1[2].range, p1[2].bearing_deg), (SightRange::Near, None));
        // Written back: a far one says so, a near one writes no `range`.
        // As `loci extract` writes them: the plain form for a near one without bearing.
        let written: Vec<serde_json::Value> = p1
            .iter()
            .map(|a| serde_json::to_value(WrittenAnnotation::from(a)).unwrap())
            .collect();
        assert_eq!(written[2], serde_json::json!({"shop": "bakery"}));
        assert_eq!(written[0]["range"], "far");
        assert_eq!(written[1]["bearing_deg"], 5.5);
        let back: WrittenAnnotation = serde_json::from_value(written[0].clone()).unwrap();
        assert_eq!(back.0.bearing_deg, Some(350.0));
        let far = serde_json::to_value(StoredAnnotation::from(&p1[0])).unwrap();
        assert_eq!(far["range"], "far");
        assert_eq!(far["bearing_deg"], 350.0);
        let near = serde_json::to_value(StoredAnnotation::from(&p1[2])).unwrap();
        assert!(near.get("range").is_none() && near.get("bearing_deg").is_none());
        for (bad, why) in [
            (
                r#"{"tags":{"man_made":"tower"},"range":"far"}"#,
                "needs `bearing_deg`",
            ),
            (
                r#"{"tags":{"man_made":"tower"},"range":"distant","bearing_deg":1}"#,
                "`range` must be",
            ),
            (
                r#"{"tags":{"man_made":"tower"},"bearing_deg":"north"}"#,
                "must be a number",
            ),
        ] {
            std::fs::write(
                &f,
                format!("{{\"panorama_id\":\"p\",\"annotations\":[{bad}]}}\n"),
            )
            .unwrap();
            let e = AnnotationSet::read(&f).unwrap_err().to_string();
            assert!(e.contains("a.jsonl:1") && e.contains(why), "{e}");
        }
    }

    #[test]
    fn a_position_off_the_globe_or_half_given_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("a.jsonl");
        for (bad, why) in [
            (
                r#"{"panorama_id":"p2","lat_deg":95.0,"lon_deg":24.9,"annotations":[]}"#,
                "lat_deg 95,",
            ),
            (
                r#"{"panorama_id":"p2","lat_deg":60.0,"annotations":[]}"#,
                "both or neither",
            ),
        ] {
            std::fs::write(
                &f,
                format!("{{\"panorama_id\":\"p1\",\"annotations\":[]}}\n{bad}\n"),
            )
            .unwrap();
            let e = AnnotationSet::read(&f).err().unwrap().to_string();
            assert!(
                e.contains("a.jsonl:2") && e.contains("p2") && e.contains(why),
                "{e}"
            );
        }
    }
}
