//! The learned matcher's options as a configuration names them (Lua `matcher = { type =
//! "learned", … }`, `--model`/`--embeddings`): one serde type whose doc comments are the
//! documentation lines.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Options of `{ type = "learned", … }`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct LearnedOptions {
    /// Trained model (.safetensors with its .json header; default: the shipped
    /// models/loci-matcher-helsinki.safetensors).
    pub model: Option<PathBuf>,
    /// Value embeddings (JSONL) for a model trained with a file encoder.
    pub embeddings: Option<PathBuf>,
}
