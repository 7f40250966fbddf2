//! Versioned prompts loaded from files (`prompts/<stage>/<version>/{prompt.md,schema.json}`).
//!
//! The repository's prompts are embedded at build time; [`Prompt::load`] reads an edited copy.
//! A prompt's [`Prompt::version`] — `<stage>-<dir>+<hash of both files>` — is part of every
//! cache key and output record.

use loci_core::TagBundle;
use std::path::{Path, PathBuf};

/// Errors loading a prompt.
#[derive(Debug, thiserror::Error)]
pub enum PromptError {
    /// A file could not be read.
    #[error("{}: cannot read prompt file: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The schema is not JSON.
    #[error("{}: the answer schema is not JSON: {message}", path.display())]
    Schema {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A placeholder the stage needs is missing from the text.
    #[error("{}: the prompt has no {placeholder} placeholder", path.display())]
    Placeholder {
        /// The file.
        path: PathBuf,
        /// The placeholder.
        placeholder: &'static str,
    },
}

/// Which stage a prompt is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Landmark extraction from pinhole views (paper Table I).
    Extraction,
    /// Correspondence labelling (paper Table II).
    Teacher,
}

impl Stage {
    /// `extraction` or `teacher`.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Extraction => "extraction",
            Stage::Teacher => "teacher",
        }
    }

    fn placeholders(self) -> &'static [&'static str] {
        match self {
            Stage::Extraction => &["{{SCHEMA}}"],
            Stage::Teacher => &["{{SET_1}}", "{{SET_2}}", "{{SCHEMA}}"],
        }
    }
}

/// A prompt text with the JSON schema of its answer.
#[derive(Clone, Debug)]
pub struct Prompt {
    stage: Stage,
    version: String,
    text: String,
    schema: serde_json::Value,
}

/// The workspace's stable hash over `parts`, each followed by a separator.
fn fnv1a64(parts: &[&[u8]]) -> u64 {
    let mut h = loci_core::hash::StableHash::new();
    for p in parts {
        h.part(p);
    }
    h.finish()
}

impl Prompt {
    fn from_texts(
        stage: Stage,
        dir_name: &str,
        text: &str,
        schema: &str,
        origin: &Path,
    ) -> Result<Prompt, PromptError> {
        let parsed: serde_json::Value =
            serde_json::from_str(schema).map_err(|e| PromptError::Schema {
                path: origin.join("schema.json"),
                message: e.to_string(),
            })?;
        for &placeholder in stage.placeholders() {
            if !text.contains(placeholder) {
                return Err(PromptError::Placeholder {
                    path: origin.join("prompt.md"),
                    placeholder,
                });
            }
        }
        let hash = fnv1a64(&[text.as_bytes(), schema.as_bytes()]);
        Ok(Prompt {
            stage,
            version: format!("{}-{dir_name}+{:08x}", stage.name(), hash >> 32),
            text: text.to_owned(),
            schema: parsed,
        })
    }

    /// The repository's extraction prompt (`prompts/extraction/v1`).
    pub fn extraction() -> Prompt {
        Self::built_in(
            Stage::Extraction,
            include_str!("../../../prompts/extraction/v1/prompt.md"),
            include_str!("../../../prompts/extraction/v1/schema.json"),
        )
    }

    /// The repository's extraction prompt that also asks for distant landmarks, each at a
    /// view and a horizontal position (`prompts/extraction/v2`; far annotations with
    /// bearings, docs/far-field.md).
    pub fn extraction_with_distant() -> Prompt {
        Self::built_in_version(
            Stage::Extraction,
            "v2",
            include_str!("../../../prompts/extraction/v2/prompt.md"),
            include_str!("../../../prompts/extraction/v2/schema.json"),
        )
    }

    /// The repository's teacher prompt (`prompts/teacher/v1`).
    pub fn teacher() -> Prompt {
        Self::built_in(
            Stage::Teacher,
            include_str!("../../../prompts/teacher/v1/prompt.md"),
            include_str!("../../../prompts/teacher/v1/schema.json"),
        )
    }

    fn built_in(stage: Stage, text: &str, schema: &str) -> Prompt {
        Self::built_in_version(stage, "v1", text, schema)
    }

    fn built_in_version(stage: Stage, dir: &str, text: &str, schema: &str) -> Prompt {
        // The embedded files are checked by this crate's tests; a broken edit still gives a
        // usable prompt whose schema is `{}` rather than a panic.
        Self::from_texts(stage, dir, text, schema, Path::new("prompts")).unwrap_or(Prompt {
            stage,
            version: format!("{}-{dir}+broken", stage.name()),
            text: text.to_owned(),
            schema: serde_json::json!({}),
        })
    }

    /// Loads `dir/prompt.md` and `dir/schema.json`; the version is named after `dir`.
    pub fn load(stage: Stage, dir: &Path) -> Result<Prompt, PromptError> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read_to_string(&path).map_err(|source| PromptError::Read { path, source })
        };
        let (text, schema) = (read("prompt.md")?, read("schema.json")?);
        let dir_name = dir
            .file_name()
            .map_or_else(|| "custom".into(), |n| n.to_string_lossy().into_owned());
        Self::from_texts(stage, &dir_name, &text, &schema, dir)
    }

    /// `extraction-v1+3f2a9c1e`.
    pub fn version(&self) -> &str {
        &self.version
    }

    /// The stage.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// The answer's JSON schema.
    pub fn schema(&self) -> &serde_json::Value {
        &self.schema
    }

    /// The extraction prompt's text, schema filled in.
    pub fn render_extraction(&self) -> String {
        self.text.replace("{{SCHEMA}}", &self.schema_text())
    }

    /// The teacher prompt's text for two sets, numbered from 1 as `i. k=v; k=v`.
    pub fn render_teacher(&self, set_1: &[TagBundle], set_2: &[TagBundle]) -> String {
        self.text
            .replace("{{SET_1}}", &numbered(set_1))
            .replace("{{SET_2}}", &numbered(set_2))
            .replace("{{SCHEMA}}", &self.schema_text())
    }

    fn schema_text(&self) -> String {
        serde_json::to_string_pretty(&self.schema).unwrap_or_else(|_| self.schema.to_string())
    }
}

/// `1. amenity=cafe; name=Starbucks` lines (`(none)` for an empty set).
pub fn numbered(set: &[TagBundle]) -> String {
    if set.is_empty() {
        return "(none)".into();
    }
    set.iter()
        .enumerate()
        .map(|(i, b)| {
            let tags: Vec<String> = b.iter().map(|(k, v)| format!("{k}={v}")).collect();
            format!("{}. {}", i + 1, tags.join("; "))
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_repository_prompts_parse_and_carry_a_content_version() {
        let v2 = Prompt::extraction_with_distant();
        assert!(
            v2.version().starts_with("extraction-v2+"),
            "{}",
            v2.version()
        );
        assert!(v2.render_extraction().contains("# Distant landmarks"));
        assert!(
            v2.schema()["properties"]["distant_landmarks"]["items"]["required"]
                .as_array()
                .is_some_and(|r| r.iter().any(|k| k == "x_center"))
        );
        for p in [Prompt::extraction(), Prompt::teacher()] {
            assert!(!p.version().ends_with("broken"), "{}", p.version());
            assert!(
                p.version()
                    .starts_with(&format!("{}-v1+", p.stage().name()))
            );
            assert_eq!(p.version().len(), p.stage().name().len() + 4 + 8);
        }
        let e = Prompt::extraction().render_extraction();
        for section in [
            "# Task instructions",
            "# Landmark selection",
            "# MSM ontology",
            "# Exclusion criteria",
            "# Output schema",
            "\"location_type\"",
            "\"bounding_boxes\"",
        ] {
            assert!(e.contains(section), "{section}");
        }
        assert!(!e.contains("{{"));
    }

    #[test]
    fn teacher_sets_are_numbered_lines_and_edits_change_the_version() {
        let p = Prompt::teacher();
        let s1 = [TagBundle::pruned([
            ("amenity", "cafe"),
            ("name", "Starbucks"),
        ])];
        let s2 = [
            TagBundle::pruned([("highway", "residential"), ("name", "Main Street")]),
            TagBundle::pruned([("amenity", "cafe"), ("name", "Starbucks")]),
        ];
        let t = p.render_teacher(&s1, &s2);
        assert!(t.contains("# Hard-negative criteria"));
        assert!(t.contains("1. amenity=cafe; name=Starbucks"));
        assert!(t.contains("2. amenity=cafe; name=Starbucks"));
        assert!(t.contains("1. highway=residential; name=Main Street"));
        let dir = std::env::temp_dir().join(format!("loci-prompt-{}", std::process::id()));
        let v = dir.join("v2");
        std::fs::create_dir_all(&v).unwrap_or_default();
        std::fs::write(v.join("prompt.md"), "edited {{SET_1}} {{SET_2}} {{SCHEMA}}")
            .unwrap_or_default();
        std::fs::write(v.join("schema.json"), "{}").unwrap_or_default();
        let edited = Prompt::load(Stage::Teacher, &v).map(|p| p.version().to_owned());
        assert!(
            edited
                .as_deref()
                .is_ok_and(|x| x.starts_with("teacher-v2+"))
        );
        assert_ne!(edited.ok().as_deref(), Some(p.version()));
        std::fs::write(v.join("prompt.md"), "no sets").unwrap_or_default();
        let err = Prompt::load(Stage::Teacher, &v)
            .err()
            .map(|e| e.to_string());
        assert!(err.unwrap_or_default().contains("no {{SET_1}} placeholder"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
