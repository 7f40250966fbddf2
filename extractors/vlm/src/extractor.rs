//! [`VlmExtractor`]: the extraction stage as a [`loci_core::Extractor`], for runs that ask
//! the VLM live (each `loci run` pays again: for evaluation, extract once with
//! `loci extract` and replay the annotation file).

use crate::client::{BackendConfig, ConfigError, VlmClient};
use crate::extract::{ViewOptions, encode_views, extract};
use crate::pinhole::Panorama as PanoramaImage;
use crate::prompt::Prompt;
use loci_core::{Annotation, ComponentError, Extractor, Panorama};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Registry name.
pub const NAME: &str = loci_config::names::VLM;

/// A VLM backend as an extractor.
pub struct VlmExtractor {
    client: Arc<VlmClient>,
    prompt: Prompt,
    views: ViewOptions,
    images: HashMap<String, PathBuf>,
    runtime: tokio::runtime::Runtime,
}

impl VlmExtractor {
    /// A client for `cfg` (the key is read now), the prompt, and where images are: each
    /// panorama's `image_path`, else the file of its id in `panoramas` (see
    /// [`crate::batch::list_panoramas`]).
    pub fn new(
        cfg: BackendConfig,
        prompt: Prompt,
        panoramas: Option<&Path>,
        views: ViewOptions,
    ) -> Result<VlmExtractor, ComponentError> {
        views
            .check()
            .map_err(|e| ComponentError::new(NAME, e.to_string()))?;
        let client = VlmClient::new(cfg)
            .map_err(|e: ConfigError| ComponentError::new(NAME, e.to_string()))?;
        let images = match panoramas {
            Some(p) => crate::batch::list_panoramas(p)
                .map_err(|e| ComponentError::new(NAME, e.to_string()))?
                .into_iter()
                .map(|p| (p.id, p.path))
                .collect(),
            None => HashMap::new(),
        };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .map_err(|e| {
                ComponentError::new(NAME, format!("cannot start the async runtime: {e}"))
            })?;
        Ok(VlmExtractor {
            client: Arc::new(client),
            prompt,
            views,
            images,
            runtime,
        })
    }
}

impl Extractor for VlmExtractor {
    fn name(&self) -> &str {
        NAME
    }

    /// Errors (stopping a run) when the panorama has no image or the backend fails for good:
    /// a silent empty answer would make the run odometry-only without anyone noticing.
    fn extract(&self, panorama: &Panorama) -> Result<Vec<Annotation>, ComponentError> {
        let path = crate::batch::image_of(
            panorama,
            &self.images,
            "the extractor's own `panoramas` option",
        )
        .map_err(|m| ComponentError::new(NAME, m))?;
        let pano =
            PanoramaImage::open(path).map_err(|e| ComponentError::new(NAME, e.to_string()))?;
        let images = encode_views(&pano, &self.views)
            .map_err(|e| ComponentError::new(NAME, e.to_string()))?;
        let x = self
            .runtime
            .block_on(extract(&self.client, &self.prompt, images));
        match x.error {
            None => Ok(x.annotations),
            Some(e) => Err(ComponentError::new(
                NAME,
                format!("panorama {}: {e}", panorama.id),
            )),
        }
    }
}
