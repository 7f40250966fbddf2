//! The replay extractor's options as a configuration names them (Lua `extractor = { type =
//! "replay", … }`, `--annotations`/`--missing-annotations`): one serde type whose doc
//! comments are the documentation lines.

use crate::Missing;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Options of `{ type = "replay", … }`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayOptions {
    /// The annotation JSONL file (required; `loci extract` or `loci simulate` writes one).
    pub annotations: Option<PathBuf>,
    /// Panoramas missing from the file: error (default) or empty.
    pub missing: Missing,
}
