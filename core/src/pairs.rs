//! Correspondence pairs: the training and evaluation data of the classifier.
//!
//! JSONL, one object per line, the format the VLM teacher writes:
//!
//! ```json
//! {"pano_tags": {"amenity": "restaurant", "name": "Carnitas Don Pedro"},
//!  "map_tags": {"amenity": "cafe", "name": "Don Pedro Carnitas"},
//!  "label": 1, "difficulty": "positive", "pano_id": "…", "map_osm": "node/123"}
//! ```
//!
//! `label` is 1 for a match and 0 otherwise; `difficulty` is `positive` (label 1), `hard`
//! (same kind of thing, different instance) or `easy` (different kinds of things), label 0.
//! Any other field is kept. Tags are pruned to the 108-key vocabulary when used.
//!
//! Generated pairs carry where they came from beside them, in `<pairs>.source.json`
//! ([`PairsSource`]: the map's source name and file, the split), so that a model trained on
//! them records its training map and `matcher eval` can warn when it is evaluated there.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How hard a pair is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Difficulty {
    /// A match.
    Positive,
    /// Same kind of thing, a different instance (different name, brand, house number, …).
    Hard,
    /// Different kinds of things.
    Easy,
}

/// One labelled pair.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairRecord {
    /// Tags of the panorama annotation.
    pub pano_tags: BTreeMap<String, String>,
    /// Tags of the map landmark.
    pub map_tags: BTreeMap<String, String>,
    /// 1 = same physical landmark, 0 = not.
    pub label: u8,
    /// Difficulty class.
    pub difficulty: Difficulty,
    /// Other fields (ids, teacher metadata), kept.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// What to do with a malformed line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BadLines {
    /// Stop at the first bad line with its number.
    #[default]
    Fail,
    /// Skip bad lines and report their numbers.
    Skip,
}

/// Errors reading or writing pair files.
#[derive(Debug, thiserror::Error)]
pub enum PairsError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line is not a valid pair.
    #[error("{}:{line}: not a correspondence pair: {message}", path.display())]
    BadLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// Pairs read from a file, with the lines that were skipped.
#[derive(Clone, Debug, Default)]
pub struct PairFile {
    /// The pairs, in file order.
    pub pairs: Vec<PairRecord>,
    /// (line number, message) of skipped lines (only with [`BadLines::Skip`]).
    pub skipped: Vec<(usize, String)>,
}

fn check(p: &PairRecord) -> Result<(), String> {
    match (p.label, p.difficulty) {
        (1, Difficulty::Positive) | (0, Difficulty::Hard) | (0, Difficulty::Easy) => Ok(()),
        (l, d) => Err(format!("label {l} does not fit difficulty {d:?}")),
    }
}

/// Reads a pair file (blank lines are skipped).
pub fn read_pairs(path: &Path, bad: BadLines) -> Result<PairFile, PairsError> {
    let text = crate::io::read_text(path).map_err(|source| PairsError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut out = PairFile::default();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let parsed = serde_json::from_str::<PairRecord>(line)
            .map_err(|e| e.to_string())
            .and_then(|p| check(&p).map(|()| p));
        match (parsed, bad) {
            (Ok(p), _) => out.pairs.push(p),
            (Err(message), BadLines::Fail) => {
                return Err(PairsError::BadLine {
                    path: path.to_owned(),
                    line: i + 1,
                    message,
                });
            }
            (Err(message), BadLines::Skip) => out.skipped.push((i + 1, message)),
        }
    }
    Ok(out)
}

/// Writes pairs as JSONL, atomically.
pub fn write_pairs(path: &Path, pairs: &[PairRecord]) -> Result<(), PairsError> {
    crate::io::write_atomically(path, |w| {
        for p in pairs {
            serde_json::to_writer(&mut *w, p).map_err(std::io::Error::other)?;
            w.write_all(b"\n")?;
        }
        Ok(())
    })
    .map_err(|source| PairsError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Format name of a pairs source file.
pub const PAIRS_SOURCE_FORMAT: &str = "loci-pairs-source";

/// Where a pair file came from (`<pairs>.source.json`, written by `loci matcher pairs`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairsSource {
    /// [`PAIRS_SOURCE_FORMAT`].
    pub format: String,
    /// The map's source name ([`crate::LandmarkMap::source`]: its PBF file name).
    pub map_source: String,
    /// The map file the pairs were generated from, as given.
    pub map_file: PathBuf,
    /// Which part of the map: `whole`, `train (west)` or `validation (east)`.
    pub split: String,
}

/// The source file of a pair file: `<pairs>.source.json`.
pub fn source_file_for(pairs: &Path) -> PathBuf {
    let mut s = pairs.as_os_str().to_owned();
    s.push(".source.json");
    PathBuf::from(s)
}

/// Writes the source file of `pairs`, atomically.
pub fn write_pairs_source(pairs: &Path, source: &PairsSource) -> Result<(), PairsError> {
    let path = source_file_for(pairs);
    crate::io::write_json_atomically(&path, source)
        .map_err(|source| PairsError::Io { path, source })
}

/// Reads the source file of `pairs`: `None` when there is none (pairs from a VLM teacher or
/// another tool), an error when it exists but is not one.
pub fn read_pairs_source(pairs: &Path) -> Result<Option<PairsSource>, PairsError> {
    let path = source_file_for(pairs);
    let text = match crate::io::read_text(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(PairsError::Io { path, source }),
    };
    let bad = |message: String| PairsError::BadLine {
        path: path.clone(),
        line: 1,
        message,
    };
    let s: PairsSource = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    if s.format != PAIRS_SOURCE_FORMAT {
        return Err(bad(format!(
            "format {:?}, expected {PAIRS_SOURCE_FORMAT:?}",
            s.format
        )));
    }
    Ok(Some(s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_source_file_round_trips_and_a_missing_one_is_none() {
        let dir = tempfile::tempdir().unwrap();
        let pairs = dir.path().join("train.jsonl");
        assert_eq!(read_pairs_source(&pairs).unwrap(), None);
        let s = PairsSource {
            format: PAIRS_SOURCE_FORMAT.into(),
            map_source: "helsinki.osm.pbf".into(),
            map_file: "out/h.lmap".into(),
            split: "whole".into(),
        };
        write_pairs_source(&pairs, &s).unwrap();
        assert!(dir.path().join("train.jsonl.source.json").is_file());
        assert_eq!(read_pairs_source(&pairs).unwrap(), Some(s));
        std::fs::write(source_file_for(&pairs), "{}").unwrap();
        let e = read_pairs_source(&pairs).unwrap_err().to_string();
        assert!(e.contains("train.jsonl.source.json"), "{e}");
    }

    #[test]
    fn reads_valid_pairs_and_reports_bad_lines_by_number() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("p.jsonl");
        std::fs::write(
            &f,
            concat!(
                r#"{"pano_tags":{"name":"A"},"map_tags":{"name":"A"},"label":1,"difficulty":"positive","id":7}"#,
                "\n",
                r#"{"pano_tags":{},"map_tags":{},"label":1,"difficulty":"hard"}"#,
                "\n",
                "not json\n",
                r#"{"pano_tags":{"shop":"kiosk"},"map_tags":{"highway":"bus_stop"},"label":0,"difficulty":"easy"}"#,
                "\n"
            ),
        )
        .unwrap();
        let err = read_pairs(&f, BadLines::Fail).unwrap_err().to_string();
        assert!(
            err.contains("p.jsonl:2") && err.contains("does not fit"),
            "{err}"
        );
        let got = read_pairs(&f, BadLines::Skip).unwrap();
        assert_eq!(got.pairs.len(), 2);
        assert_eq!(
            got.skipped.iter().map(|s| s.0).collect::<Vec<_>>(),
            vec![2, 3]
        );
        assert_eq!(got.pairs[0].extra["id"], 7);
        let out = dir.path().join("q.jsonl");
        write_pairs(&out, &got.pairs).unwrap();
        assert_eq!(read_pairs(&out, BadLines::Fail).unwrap().pairs, got.pairs);
    }
}
