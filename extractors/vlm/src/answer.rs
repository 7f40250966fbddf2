//! The VLMs' answers: parsed strictly, validated against what the prompts ask for, and turned
//! into annotations (pruned to the 108-key vocabulary, with what was dropped reported) or
//! correspondence labels. A validation error is a sentence meant to be fed back to the model.

use loci_core::{Annotation, Confidence, TagBundle};
use serde::{Deserialize, Serialize};

/// The primary keys the extraction prompt allows (docs/method.md: VLM prompts and outputs).
pub const PRIMARY_KEYS: [&str; 16] = [
    "amenity",
    "shop",
    "building",
    "tourism",
    "leisure",
    "highway",
    "man_made",
    "historic",
    "natural",
    "office",
    "craft",
    "railway",
    "power",
    "landuse",
    "emergency",
    "public_transport",
];

/// `{key, value}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyValue {
    /// OSM key.
    pub key: String,
    /// OSM value.
    pub value: String,
}

/// A box in one view, 0–1000 scaled, (0, 0) top left.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundingBox {
    /// The view: 0, 90, 180 or 270.
    pub yaw_angle: i64,
    /// Top.
    pub ymin: f64,
    /// Left.
    pub xmin: f64,
    /// Bottom.
    pub ymax: f64,
    /// Right.
    pub xmax: f64,
}

/// One landmark of an extraction answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkAnswer {
    /// Its primary tag (one of [`PRIMARY_KEYS`]).
    pub primary_tag: KeyValue,
    /// Further tags.
    #[serde(default)]
    pub additional_tags: Vec<KeyValue>,
    /// `high`, `medium` or `low`.
    pub confidence: String,
    /// Where it is in the views.
    #[serde(default)]
    pub bounding_boxes: Vec<BoundingBox>,
    /// Free text.
    #[serde(default)]
    pub description: String,
}

/// One distant landmark of an extraction answer (`prompts/extraction/v2`): seen beyond the
/// near landmarks, at a horizontal position in one view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistantAnswer {
    /// Its primary tag (one of [`PRIMARY_KEYS`]).
    pub primary_tag: KeyValue,
    /// Further tags.
    #[serde(default)]
    pub additional_tags: Vec<KeyValue>,
    /// `high`, `medium` or `low`.
    pub confidence: String,
    /// The view it appears in: 0, 90, 180 or 270.
    pub yaw_angle: i64,
    /// Horizontal position of its centre in that view, 0 (left) to 1000 (right).
    pub x_center: f64,
    /// Free text.
    #[serde(default)]
    pub description: String,
}

impl DistantAnswer {
    /// The bearing it is seen at, degrees clockwise from north: the azimuth of the view's ray
    /// through `x_center` on the horizon (a 90° pinhole view, `pinhole::VIEW_FOV_DEG`).
    pub fn bearing_deg(&self) -> f64 {
        match crate::pinhole::Pinhole::new(
            self.yaw_angle as f64,
            crate::pinhole::VIEW_FOV_DEG,
            1000,
        ) {
            Ok(view) => view.direction_of(self.x_center, 500.0).0,
            Err(_) => self.yaw_angle as f64,
        }
    }
}

/// The extraction answer (the schema of `prompts/extraction/v1/schema.json`, and of `v2`,
/// which adds `distant_landmarks`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtractionAnswer {
    /// The kind of place.
    pub location_type: String,
    /// The landmarks.
    pub landmarks: Vec<LandmarkAnswer>,
    /// The distant landmarks (`prompts/extraction/v2`; absent from v1 answers).
    #[serde(default)]
    pub distant_landmarks: Vec<DistantAnswer>,
    /// Numbers the answer gave as strings and that were read as numbers (`path: "90" → 90`).
    #[serde(skip)]
    pub normalised: Vec<String>,
}

/// What pruning to the vocabulary dropped from one answer.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Dropped {
    /// `key=value` tags whose key is not in the vocabulary.
    pub tags: Vec<String>,
    /// Landmarks left with no vocabulary tag at all.
    pub landmarks: usize,
}

/// Parses an answer (fence stripped) as JSON and turns numeric strings into numbers in the
/// fields named `fields` (and in the lists they hold) — models and even the reference
/// implementation's own schema give `"yaw_angle": "90"` — returning what was changed, so that
/// a field the schema wants as a number costs no second answer. Anything else is left for the
/// strict parse.
pub fn numbers_from_strings(
    text: &str,
    fields: &[&str],
) -> Result<(serde_json::Value, Vec<String>), String> {
    fn fix(v: &mut serde_json::Value, at: &str, notes: &mut Vec<String>) {
        match v {
            serde_json::Value::String(s) => {
                let t = s.trim();
                let n = if let Ok(i) = t.parse::<i64>() {
                    Some(serde_json::Value::from(i))
                } else {
                    t.parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .and_then(serde_json::Number::from_f64)
                        .map(serde_json::Value::Number)
                };
                if let Some(n) = n {
                    notes.push(format!("{at}: {s:?} read as {n}"));
                    *v = n;
                }
            }
            serde_json::Value::Array(a) => {
                for (i, x) in a.iter_mut().enumerate() {
                    fix(x, &format!("{at}[{i}]"), notes);
                }
            }
            _ => {}
        }
    }
    fn walk(v: &mut serde_json::Value, at: &str, fields: &[&str], notes: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m.iter_mut() {
                    let here = if at.is_empty() {
                        k.clone()
                    } else {
                        format!("{at}.{k}")
                    };
                    if fields.contains(&k.as_str()) {
                        fix(x, &here, notes);
                    } else {
                        walk(x, &here, fields, notes);
                    }
                }
            }
            serde_json::Value::Array(a) => {
                for (i, x) in a.iter_mut().enumerate() {
                    walk(x, &format!("{at}[{i}]"), fields, notes);
                }
            }
            _ => {}
        }
    }
    let mut v: serde_json::Value =
        serde_json::from_str(strip_fence(text)).map_err(|e| json_error(&e))?;
    let mut notes = Vec::new();
    walk(&mut v, "", fields, &mut notes);
    Ok((v, notes))
}

/// Strips a Markdown code fence around JSON, which models add when no schema is enforced.
pub fn strip_fence(text: &str) -> &str {
    let t = text.trim();
    let Some(rest) = t.strip_prefix("```") else {
        return t;
    };
    let rest = rest.strip_prefix("json").unwrap_or(rest);
    rest.strip_suffix("```").unwrap_or(rest).trim()
}

fn json_error(e: &serde_json::Error) -> String {
    // Errors of a parsed value (a wrong field or type) carry no position.
    if e.line() == 0 {
        return format!("the answer does not fit the schema: {e}");
    }
    format!(
        "the answer is not valid JSON for the schema (line {}, column {}): {e}",
        e.line(),
        e.column()
    )
}

/// Most landmarks one extraction answer may list (the paper's panoramas average 2.5).
pub const MAX_LANDMARKS_PER_ANSWER: usize = 100;
/// Longest tag key, value or description of an answer, characters.
pub const MAX_ANSWER_TEXT_CHARS: usize = 1000;

/// An answer that does not follow its schema. The message names the field (`landmarks[2].
/// primary_tag.key`) and the rule; it is what the model is told when it is asked again.
#[derive(Clone, Debug, Default, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct AnswerError {
    /// What is wrong, for the model and the log.
    pub message: String,
}

impl From<String> for AnswerError {
    fn from(message: String) -> Self {
        AnswerError { message }
    }
}

impl ExtractionAnswer {
    /// Parses and validates an answer text.
    pub fn parse(text: &str) -> Result<ExtractionAnswer, AnswerError> {
        let (v, normalised) = numbers_from_strings(
            text,
            &["yaw_angle", "ymin", "xmin", "ymax", "xmax", "x_center"],
        )?;
        let mut a: ExtractionAnswer = serde_json::from_value(v).map_err(|e| json_error(&e))?;
        a.normalised = normalised;
        a.validate()?;
        Ok(a)
    }

    /// Checks the enumerations and ranges the schema states.
    pub fn validate(&self) -> Result<(), AnswerError> {
        self.check().map_err(AnswerError::from)
    }

    fn check(&self) -> Result<(), String> {
        if self.landmarks.len() + self.distant_landmarks.len() > MAX_LANDMARKS_PER_ANSWER {
            return Err(format!(
                "{} landmarks and {} distant ones; at most {MAX_LANDMARKS_PER_ANSWER} per panorama",
                self.landmarks.len(),
                self.distant_landmarks.len()
            ));
        }
        for (i, d) in self.distant_landmarks.iter().enumerate() {
            let at = format!("distant_landmarks[{i}]");
            check_tags(
                &at,
                &d.primary_tag,
                &d.additional_tags,
                &d.description,
                &d.confidence,
            )?;
            if ![0, 90, 180, 270].contains(&d.yaw_angle) {
                return Err(format!(
                    "{at}.yaw_angle = {} must be 0, 90, 180 or 270",
                    d.yaw_angle
                ));
            }
            if !(0.0..=1000.0).contains(&d.x_center) {
                return Err(format!(
                    "{at}.x_center = {} must be in 0..=1000",
                    d.x_center
                ));
            }
        }
        for (i, l) in self.landmarks.iter().enumerate() {
            let at = format!("landmarks[{i}]");
            check_tags(
                &at,
                &l.primary_tag,
                &l.additional_tags,
                &l.description,
                &l.confidence,
            )?;
            for (j, b) in l.bounding_boxes.iter().enumerate() {
                let at = format!("{at}.bounding_boxes[{j}]");
                if ![0, 90, 180, 270].contains(&b.yaw_angle) {
                    return Err(format!(
                        "{at}.yaw_angle = {} must be 0, 90, 180 or 270",
                        b.yaw_angle
                    ));
                }
                let inside = |v: f64| (0.0..=1000.0).contains(&v);
                if ![b.ymin, b.xmin, b.ymax, b.xmax].into_iter().all(inside)
                    || b.ymin > b.ymax
                    || b.xmin > b.xmax
                {
                    return Err(format!(
                        "{at} = ({}, {}, {}, {}) must satisfy 0 <= min <= max <= 1000",
                        b.ymin, b.xmin, b.ymax, b.xmax
                    ));
                }
            }
        }
        Ok(())
    }

    /// The annotations, each the landmark's primary and additional tags pruned to the
    /// vocabulary (landmarks left empty are dropped), after the pieces of a sign cut by a
    /// view seam are joined ([`merge_seam_fragments`]), then the distant landmarks as far
    /// annotations at their bearings ([`DistantAnswer::bearing_deg`]), and what was dropped.
    pub fn annotations(&self) -> (Vec<Annotation>, Dropped) {
        let mut dropped = Dropped::default();
        let mut out = Vec::new();
        for l in &merge_seam_fragments(&self.landmarks) {
            if let Some((tags, confidence)) = pruned_tags(
                &l.primary_tag,
                &l.additional_tags,
                &l.confidence,
                &mut dropped,
            ) {
                out.push(Annotation::near(tags, Some(confidence)));
            }
        }
        for d in &self.distant_landmarks {
            if let Some((tags, confidence)) = pruned_tags(
                &d.primary_tag,
                &d.additional_tags,
                &d.confidence,
                &mut dropped,
            ) && let Some(a) = Annotation::far(tags, Some(confidence), d.bearing_deg())
            {
                out.push(a);
            }
        }
        (out, dropped)
    }
}

/// The tags of one landmark of an answer pruned to the vocabulary, with its confidence;
/// `None` (counted in `dropped`) when no vocabulary tag is left.
fn pruned_tags(
    primary: &KeyValue,
    additional: &[KeyValue],
    confidence: &str,
    dropped: &mut Dropped,
) -> Option<(TagBundle, Confidence)> {
    let pairs: Vec<(&str, &str)> = std::iter::once(primary)
        .chain(additional)
        .map(|kv| (kv.key.as_str(), kv.value.as_str()))
        .collect();
    let (tags, report) = TagBundle::from_pairs(pairs.iter().copied());
    for k in &report.dropped_keys {
        let v = pairs.iter().find(|p| p.0 == k).map_or("", |p| p.1);
        dropped.tags.push(format!("{k}={v}"));
    }
    if tags.is_empty() {
        dropped.landmarks += 1;
        return None;
    }
    Some((
        tags,
        match confidence {
            "high" => Confidence::High,
            "medium" => Confidence::Medium,
            _ => Confidence::Low,
        },
    ))
}

/// Checks one landmark's texts (length), primary key and confidence; the message names `at`.
fn check_tags(
    at: &str,
    primary: &KeyValue,
    additional: &[KeyValue],
    description: &str,
    confidence: &str,
) -> Result<(), String> {
    let texts = std::iter::once(primary)
        .chain(additional)
        .flat_map(|t| [t.key.as_str(), t.value.as_str()])
        .chain([description, confidence]);
    if let Some(t) = texts
        .into_iter()
        .find(|t| t.chars().count() > MAX_ANSWER_TEXT_CHARS)
    {
        return Err(format!(
            "{at}: a text of {} characters; at most {MAX_ANSWER_TEXT_CHARS}",
            t.chars().count()
        ));
    }
    if !PRIMARY_KEYS.contains(&primary.key.as_str()) {
        return Err(format!(
            "{at}.primary_tag.key = {:?} is not allowed; use one of {}",
            primary.key,
            PRIMARY_KEYS.join(", ")
        ));
    }
    if primary.value.trim().is_empty() {
        return Err(format!("{at}.primary_tag.value is empty"));
    }
    if !["high", "medium", "low"].contains(&confidence) {
        return Err(format!(
            "{at}.confidence = {confidence:?} must be \"high\", \"medium\" or \"low\""
        ));
    }
    Ok(())
}

/// A box edge within this many units (of 1000) of its view's left or right edge is on the
/// seam with the neighbouring view.
const SEAM_UNITS: f64 = 15.0;

/// The `name` a landmark gives (primary or additional tag).
fn name_of(l: &LandmarkAnswer) -> Option<&str> {
    std::iter::once(&l.primary_tag)
        .chain(&l.additional_tags)
        .find(|kv| kv.key == "name")
        .map(|kv| kv.value.as_str())
}

/// Whether `a` (in the view at `a.yaw_angle`) ends on the right seam where `b`, in the next
/// view clockwise, begins, with their rows overlapping by half the lower one.
fn across_seam(a: &BoundingBox, b: &BoundingBox) -> bool {
    let next = (a.yaw_angle + 90).rem_euclid(360) == b.yaw_angle.rem_euclid(360);
    let overlap = a.ymax.min(b.ymax) - a.ymin.max(b.ymin);
    let lower = (a.ymax - a.ymin).min(b.ymax - b.ymin).max(1.0);
    next && a.xmax >= 1000.0 - SEAM_UNITS && b.xmin <= SEAM_UNITS && overlap >= 0.5 * lower
}

/// The landmarks with each sign that a view seam cut in two joined again: a landmark whose
/// box ends on a view's right edge and one whose box starts on the next view's left edge, on
/// the same rows, with the same primary tag or both named, are one sign read in two views
/// (the VLM sees four 90° views; a shop front across the 225° seam comes back as `Panet` in
/// the 180° view and `teria` in the 270° one). The joined landmark has the left piece's
/// primary tag, both pieces' further tags (the left one's value where they differ), the name
/// written across the seam (`Panet` + `teria`; the longer when one contains the other), both
/// boxes and the higher confidence.
pub fn merge_seam_fragments(landmarks: &[LandmarkAnswer]) -> Vec<LandmarkAnswer> {
    let rank = |c: &str| match c {
        "high" => 2,
        "medium" => 1,
        _ => 0,
    };
    let mut out: Vec<Option<LandmarkAnswer>> = landmarks.iter().cloned().map(Some).collect();
    for i in 0..out.len() {
        for j in 0..out.len() {
            if i == j {
                continue;
            }
            let (Some(a), Some(b)) = (&out[i], &out[j]) else {
                continue;
            };
            let joined_boxes = a
                .bounding_boxes
                .iter()
                .any(|ba| b.bounding_boxes.iter().any(|bb| across_seam(ba, bb)));
            let alike =
                a.primary_tag == b.primary_tag || (name_of(a).is_some() && name_of(b).is_some());
            if !(joined_boxes && alike) {
                continue;
            }
            let mut m = a.clone();
            let name = match (name_of(a), name_of(b)) {
                (Some(x), Some(y)) if x.contains(y) => Some(x.to_owned()),
                (Some(x), Some(y)) if y.contains(x) => Some(y.to_owned()),
                (Some(x), Some(y)) => Some(format!("{x}{y}")),
                (x, y) => x.or(y).map(str::to_owned),
            };
            for kv in std::iter::once(&b.primary_tag).chain(&b.additional_tags) {
                let known = std::iter::once(&m.primary_tag)
                    .chain(&m.additional_tags)
                    .any(|k| k.key == kv.key);
                if !known {
                    m.additional_tags.push(kv.clone());
                }
            }
            if let Some(n) = name {
                for kv in std::iter::once(&mut m.primary_tag).chain(m.additional_tags.iter_mut()) {
                    if kv.key == "name" {
                        kv.value = n.clone();
                    }
                }
            }
            m.bounding_boxes.extend(b.bounding_boxes.iter().cloned());
            if rank(&b.confidence) > rank(&m.confidence) {
                m.confidence = b.confidence.clone();
            }
            out[i] = Some(m);
            out[j] = None;
        }
    }
    out.into_iter().flatten().collect()
}

/// A negative of the teacher's answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Negative {
    /// Set 2 id (from 1).
    pub set_2_id: usize,
    /// `hard` or `easy`.
    pub difficulty: String,
}

/// The teacher's answer for one Set 1 entry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeacherMatch {
    /// Set 1 id (from 1).
    pub set_1_id: usize,
    /// Matching Set 2 ids (from 1).
    pub set_2_matches: Vec<usize>,
    /// 1 (common) to 5 (unique).
    pub uniqueness_score: u8,
    /// Up to two negatives.
    #[serde(default)]
    pub negatives: Vec<Negative>,
}

/// The teacher's answer (the schema of `prompts/teacher/v1/schema.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeacherAnswer {
    /// One entry per Set 1 landmark.
    pub matches: Vec<TeacherMatch>,
}

impl TeacherAnswer {
    /// Parses an answer and validates it for sets of `set_1` and `set_2` entries.
    pub fn parse(text: &str, set_1: usize, set_2: usize) -> Result<TeacherAnswer, AnswerError> {
        let (v, _) = numbers_from_strings(
            text,
            &["set_1_id", "set_2_matches", "uniqueness_score", "set_2_id"],
        )?;
        let a: TeacherAnswer = serde_json::from_value(v).map_err(|e| json_error(&e))?;
        a.validate(set_1, set_2)?;
        Ok(a)
    }

    /// Ids in range (from 1), each Set 1 id once, uniqueness 1–5, at most two negatives of
    /// `hard`/`easy`, none of them also a match.
    pub fn validate(&self, set_1: usize, set_2: usize) -> Result<(), AnswerError> {
        self.check(set_1, set_2).map_err(AnswerError::from)
    }

    fn check(&self, set_1: usize, set_2: usize) -> Result<(), String> {
        let mut seen = vec![false; set_1 + 1];
        for (i, m) in self.matches.iter().enumerate() {
            let at = format!("matches[{i}]");
            if m.set_1_id == 0 || m.set_1_id > set_1 {
                return Err(format!(
                    "{at}.set_1_id = {} is not a Set 1 id (1 to {set_1})",
                    m.set_1_id
                ));
            }
            if std::mem::replace(&mut seen[m.set_1_id], true) {
                return Err(format!("{at}: Set 1 id {} answered twice", m.set_1_id));
            }
            if let Some(&bad) = m.set_2_matches.iter().find(|&&j| j == 0 || j > set_2) {
                return Err(format!(
                    "{at}.set_2_matches has {bad}, not a Set 2 id (1 to {set_2})"
                ));
            }
            if !(1..=5).contains(&m.uniqueness_score) {
                return Err(format!(
                    "{at}.uniqueness_score = {} must be 1 to 5",
                    m.uniqueness_score
                ));
            }
            if m.negatives.len() > 2 {
                return Err(format!(
                    "{at} has {} negatives, at most 2 are allowed",
                    m.negatives.len()
                ));
            }
            for n in &m.negatives {
                if n.set_2_id == 0 || n.set_2_id > set_2 {
                    return Err(format!(
                        "{at}: negative {} is not a Set 2 id (1 to {set_2})",
                        n.set_2_id
                    ));
                }
                if !["hard", "easy"].contains(&n.difficulty.as_str()) {
                    return Err(format!(
                        "{at}: negative difficulty {:?} must be \"hard\" or \"easy\"",
                        n.difficulty
                    ));
                }
                if m.set_2_matches.contains(&n.set_2_id) {
                    return Err(format!(
                        "{at}: Set 2 id {} is both a match and a negative",
                        n.set_2_id
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distant_landmarks_become_far_annotations_at_their_bearings() {
        let text = r#"{"location_type": "village street",
          "landmarks": [{"primary_tag": {"key": "amenity", "value": "cafe"},
            "additional_tags": [], "confidence": "high", "bounding_boxes": [], "description": ""}],
          "distant_landmarks": [
            {"primary_tag": {"key": "historic", "value": "castle"},
             "additional_tags": [{"key": "name", "value": "Gutenberg"}],
             "confidence": "medium", "yaw_angle": 90, "x_center": "1000", "description": "on a hill"},
            {"primary_tag": {"key": "amenity", "value": "place_of_worship"},
             "additional_tags": [], "confidence": "low", "yaw_angle": 0, "x_center": 0,
             "description": "a spire"},
            {"primary_tag": {"key": "man_made", "value": "tower"},
             "additional_tags": [], "confidence": "high", "yaw_angle": 180, "x_center": 500,
             "description": ""}]}"#;
        let a = ExtractionAnswer::parse(text).unwrap();
        let (anns, dropped) = a.annotations();
        assert_eq!(dropped, Dropped::default());
        assert_eq!(anns.len(), 4);
        assert!(anns[0].is_near() && anns[0].bearing_deg.is_none());
        // The right edge of the east view is 135°, the left edge of the north view 315°, the
        // centre of the south view 180°.
        for (a, want) in anns[1..].iter().zip([135.0f32, 315.0, 180.0]) {
            assert_eq!(a.range, loci_core::SightRange::Far);
            assert!((a.bearing_deg.unwrap() - want).abs() < 1e-3, "{a:?}");
        }
        assert_eq!(anns[1].tags.get("name"), Some("Gutenberg"));
        // Out of the view, or a view that does not exist.
        for (bad, why) in [
            (r#""x_center": 1001"#, "x_center = 1001"),
            (r#""yaw_angle": 45"#, "yaw_angle = 45"),
        ] {
            let t = text.replacen(
                r#""yaw_angle": 180, "x_center": 500"#,
                &format!(
                    "{bad}, {}",
                    if bad.contains("x_center") {
                        r#""yaw_angle": 180"#
                    } else {
                        r#""x_center": 500"#
                    }
                ),
                1,
            );
            let e = ExtractionAnswer::parse(&t).unwrap_err().to_string();
            assert!(e.contains("distant_landmarks[2]") && e.contains(why), "{e}");
        }
        // A v1 answer has none.
        let v1 = r#"{"location_type": "x", "landmarks": []}"#;
        assert!(
            ExtractionAnswer::parse(v1)
                .unwrap()
                .distant_landmarks
                .is_empty()
        );
    }

    #[test]
    fn numbers_given_as_strings_are_read_and_recorded() {
        let text = r#"{"location_type": "street", "landmarks": [{"primary_tag": {"key": "amenity", "value": "cafe"}, "confidence": "high", "bounding_boxes": [{"yaw_angle": "90", "ymin": "120", "xmin": 10, "ymax": " 300.5 ", "xmax": "400"}]}]}"#;
        let a = ExtractionAnswer::parse(text).unwrap_or_else(|e| panic!("{e}"));
        let b = &a.landmarks[0].bounding_boxes[0];
        assert_eq!(
            (b.yaw_angle, b.ymin, b.ymax, b.xmax),
            (90, 120.0, 300.5, 400.0)
        );
        assert_eq!(a.normalised.len(), 4, "{:?}", a.normalised);
        assert!(
            a.normalised[0].contains("bounding_boxes[0]"),
            "{:?}",
            a.normalised
        );
        // Text that is not a number still fails, with the schema's message.
        let bad = text.replace(r#""yaw_angle": "90""#, r#""yaw_angle": "east""#);
        assert!(ExtractionAnswer::parse(&bad).is_err());
        // Other fields keep their type: a name that looks like a number stays text.
        let named = text.replace(r#""value": "cafe""#, r#""value": "7""#);
        let n = ExtractionAnswer::parse(&named).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(n.landmarks[0].primary_tag.value, "7");
        let t = TeacherAnswer::parse(
            r#"{"matches": [{"set_1_id": "1", "set_2_matches": ["2"], "uniqueness_score": "4"}]}"#,
            1,
            2,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            (t.matches[0].set_1_id, t.matches[0].set_2_matches[0]),
            (1, 2)
        );
    }

    const GOOD: &str = r#"```json
{"location_type": "urban street",
 "landmarks": [
  {"primary_tag": {"key": "amenity", "value": "cafe"},
   "additional_tags": [{"key": "name", "value": "Starbucks"}, {"key": "wifi", "value": "yes"}],
   "confidence": "high",
   "bounding_boxes": [{"yaw_angle": 90, "ymin": 100, "xmin": 200, "ymax": 400, "xmax": 500}],
   "description": "a café"},
  {"primary_tag": {"key": "highway", "value": "residential"},
   "additional_tags": [{"key": "name", "value": "Main Street"}],
   "confidence": "medium", "bounding_boxes": [], "description": "street sign"}
 ]}
```"#;

    #[test]
    fn a_good_answer_becomes_pruned_annotations_with_a_drop_report() {
        let a = ExtractionAnswer::parse(GOOD).unwrap_or_else(|e| panic!("{e}"));
        let (anns, dropped) = a.annotations();
        assert_eq!(anns.len(), 2);
        assert_eq!(
            anns[0].tags,
            TagBundle::pruned([("amenity", "cafe"), ("name", "Starbucks")])
        );
        assert_eq!(anns[1].confidence, Some(Confidence::Medium));
        // `wifi` is not one of the 108 keys.
        assert_eq!(dropped.tags, vec!["wifi=yes".to_string()]);
    }

    #[test]
    fn schema_violations_are_sentences_naming_the_field() {
        let bad = GOOD.replace(
            "\"amenity\", \"value\": \"cafe\"",
            "\"cuisine\", \"value\": \"x\"",
        );
        let e = ExtractionAnswer::parse(&bad)
            .err()
            .unwrap_or_default()
            .message;
        assert!(
            e.contains("landmarks[0].primary_tag.key = \"cuisine\""),
            "{e}"
        );
        let bad = GOOD.replace("\"yaw_angle\": 90", "\"yaw_angle\": 45");
        let e = ExtractionAnswer::parse(&bad)
            .err()
            .unwrap_or_default()
            .message;
        assert!(e.contains("yaw_angle = 45"), "{e}");
        let bad = GOOD.replace("\"high\"", "\"certain\"");
        assert!(ExtractionAnswer::parse(&bad).is_err());
        let e = ExtractionAnswer::parse("{\"location_type\": \"x\", \"landmarks\": [")
            .err()
            .unwrap_or_default()
            .message;
        assert!(e.contains("not valid JSON"), "{e}");
        let e = ExtractionAnswer::parse("{\"landmarks\": []}")
            .err()
            .unwrap_or_default()
            .message;
        assert!(e.contains("location_type"), "{e}");
    }

    #[test]
    fn teacher_answers_are_checked_against_the_set_sizes() {
        let ok = r#"{"matches": [{"set_1_id": 1, "set_2_matches": [2], "uniqueness_score": 4,
            "negatives": [{"set_2_id": 1, "difficulty": "easy"}]}]}"#;
        assert!(TeacherAnswer::parse(ok, 1, 2).is_ok());
        let e = TeacherAnswer::parse(ok, 1, 1)
            .err()
            .unwrap_or_default()
            .message;
        assert!(e.contains("set_2_matches has 2"), "{e}");
        let e = TeacherAnswer::parse(&ok.replace("\"easy\"", "\"medium\""), 1, 2)
            .err()
            .unwrap_or_default()
            .message;
        assert!(e.contains("difficulty"), "{e}");
        let e = TeacherAnswer::parse(&ok.replace("\"set_2_id\": 1", "\"set_2_id\": 2"), 1, 2)
            .err()
            .unwrap_or_default()
            .message;
        assert!(e.contains("both a match and a negative"), "{e}");
        let e = TeacherAnswer::parse(&ok.replace(": 4", ": 9"), 1, 2)
            .err()
            .unwrap_or_default()
            .message;
        assert!(e.contains("uniqueness_score = 9"), "{e}");
    }

    /// Issue 28 item 9: an answer of 101 landmarks, or with a 2000-character name, is
    /// refused (so records stay small whatever a server sends).
    #[test]
    fn huge_answers_are_refused() {
        let json = &GOOD[GOOD.find('{').unwrap()..=GOOD.rfind('}').unwrap()];
        let mut v: serde_json::Value = serde_json::from_str(json).unwrap();
        let one = v["landmarks"][0].clone();
        v["landmarks"] = serde_json::Value::Array(vec![one.clone(); 101]);
        let e = ExtractionAnswer::parse(&v.to_string())
            .err()
            .unwrap_or_default()
            .message;
        assert!(e.contains("at most 100"), "{e}");
        let mut long = one;
        long["primary_tag"]["value"] = serde_json::Value::String("x".repeat(2000));
        v["landmarks"] = serde_json::Value::Array(vec![long]);
        let e = ExtractionAnswer::parse(&v.to_string())
            .err()
            .unwrap_or_default()
            .message;
        assert!(e.contains("2000 characters"), "{e}");
    }

    /// Issue 28 item 2: a sign the VLM reads in two views across a seam is one landmark.
    #[test]
    fn pieces_of_a_sign_across_a_view_seam_are_joined() {
        let kv = |k: &str, v: &str| KeyValue {
            key: k.into(),
            value: v.into(),
        };
        let b = |yaw: i64, xmin: f64, xmax: f64| BoundingBox {
            yaw_angle: yaw,
            ymin: 400.0,
            xmin,
            ymax: 480.0,
            xmax,
        };
        let l = |primary: KeyValue, extra: Vec<KeyValue>, boxes: Vec<BoundingBox>, c: &str| {
            LandmarkAnswer {
                primary_tag: primary,
                additional_tags: extra,
                confidence: c.into(),
                bounding_boxes: boxes,
                description: String::new(),
            }
        };
        let pieces = vec![
            l(
                kv("shop", "bakery"),
                vec![kv("name", "Panet")],
                vec![b(180, 700.0, 998.0)],
                "medium",
            ),
            l(
                kv("shop", "bakery"),
                vec![kv("name", "teria")],
                vec![b(270, 2.0, 300.0)],
                "high",
            ),
            // Beside them: a cafe in the middle of the 270° view, and a sign on the far side
            // of the 270° view that does not continue into 0° at these rows.
            l(
                kv("amenity", "cafe"),
                vec![],
                vec![b(270, 400.0, 600.0)],
                "high",
            ),
            l(
                kv("shop", "florist"),
                vec![],
                vec![b(270, 900.0, 999.0)],
                "low",
            ),
            l(
                kv("amenity", "bank"),
                vec![],
                vec![BoundingBox {
                    ymin: 10.0,
                    ymax: 90.0,
                    ..b(0, 0.0, 200.0)
                }],
                "low",
            ),
        ];
        let joined = merge_seam_fragments(&pieces);
        assert_eq!(joined.len(), 4, "{joined:#?}");
        assert_eq!(joined[0].additional_tags, [kv("name", "Panetteria")]);
        assert_eq!(
            (
                joined[0].bounding_boxes.len(),
                joined[0].confidence.as_str()
            ),
            (2, "high")
        );
        assert_eq!(joined[1].primary_tag, kv("amenity", "cafe"));
        // A whole name read in both views is kept once, not doubled.
        let twice = vec![
            l(
                kv("name", "Kirjasto"),
                vec![],
                vec![b(0, 900.0, 1000.0)],
                "high",
            ),
            l(
                kv("name", "Kirjasto"),
                vec![],
                vec![b(90, 0.0, 80.0)],
                "high",
            ),
        ];
        let once = merge_seam_fragments(&twice);
        assert_eq!(once.len(), 1);
        assert_eq!(once[0].primary_tag, kv("name", "Kirjasto"));
    }
}
