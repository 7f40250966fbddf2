//! The live VLM extractor's options as a configuration names them (Lua `extractor = { type
//! = "vlm", … }`, `--vlm-config`/`--vlm-view-px`): one serde type whose doc comments are the
//! documentation lines.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Options of `{ type = "vlm", … }`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct VlmOptions {
    /// Backend config JSON, the keys of `loci extract --config` (required).
    pub config: Option<PathBuf>,
    /// Panorama images of this extractor alone: a directory in the VIGOR naming or a CSV
    /// `path,lat,lon[,id]` (the run's `panoramas`, `--panorama-dir`, come first).
    pub panoramas: Option<PathBuf>,
    /// Side of the four pinhole views, px (default 1024; 2048 for panoramas wider than
    /// 4096).
    pub view_px: Option<u32>,
    /// Ask for distant landmarks too, each at a bearing (the prompt prompts/extraction/v2:
    /// far annotations for the `bearing` expert; default: v1, the paper's).
    pub distant: bool,
}
