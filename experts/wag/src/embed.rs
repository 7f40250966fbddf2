//! Embedding every overhead patch of a map: crop (loci-imagery) → encode (ONNX) → `.wag`
//! store, in batches, resumable.

use crate::WagError;
use crate::encoder::ImageEncoder;
use crate::store::{StoreHeader, StoreWriter};
use loci_core::hash::StableHash;
use loci_core::{LocalFrame, PatchGrid};
use loci_imagery::Imagery;
use rayon::prelude::*;
use std::path::Path;
use std::time::Instant;

/// Sample points per side used to decide whether imagery covers a patch.
pub const COVERAGE_SAMPLES: usize = 5;

/// What to embed.
pub struct EmbedRequest<'a> {
    /// The imagery.
    pub imagery: &'a Imagery,
    /// The map's frame.
    pub frame: &'a LocalFrame,
    /// The patches, in the run's order.
    pub patches: &'a PatchGrid,
    /// The satellite encoder (square input).
    pub encoder: &'a ImageEncoder,
    /// Embed the covered patches only when the imagery does not cover all of them (the
    /// others get NaN rows: no image evidence); otherwise that is an error.
    pub allow_partial: bool,
    /// Patches per encoder batch.
    pub batch: usize,
    /// How the model is named in the store header.
    pub model_label: String,
}

/// What an embedding run did.
#[derive(Clone, Debug, PartialEq)]
pub struct EmbedReport {
    /// Patches in the store.
    pub patches: usize,
    /// Rows already present when this run started (a resumed store), all checked.
    pub resumed_from: usize,
    /// Whole rows of the resumed store that failed their checksum (the first and all after
    /// it), cut and embedded again.
    pub damaged_cut: usize,
    /// Patches embedded by this run.
    pub embedded: usize,
    /// Patches the imagery does not cover (NaN rows).
    pub uncovered: usize,
    /// Wall time of the cropping and encoding, seconds.
    pub seconds: f64,
    /// The store's header.
    pub header: StoreHeader,
}

impl EmbedReport {
    /// Patches embedded per second by this run (0 when it embedded none).
    pub fn patches_per_s(&self) -> f64 {
        if self.embedded == 0 || self.seconds <= 0.0 {
            0.0
        } else {
            self.embedded as f64 / self.seconds
        }
    }
}

/// Hash of a patch grid in a frame: the frame origin, the side and every centre (f64 bits).
pub fn patches_hash(frame: &LocalFrame, patches: &PatchGrid) -> String {
    let mut h = StableHash::new();
    let o = frame.origin();
    h.part(&o.lat_deg.to_le_bytes())
        .part(&o.lon_deg.to_le_bytes());
    h.part(&patches.side_m().to_le_bytes());
    for c in patches.centres() {
        h.bytes(&c.x.to_le_bytes()).bytes(&c.y.to_le_bytes());
    }
    format!("{:016x}", h.finish())
}

/// Which patches the imagery covers entirely (all of a `COVERAGE_SAMPLES²` grid of points).
pub fn covered_patches(imagery: &Imagery, frame: &LocalFrame, patches: &PatchGrid) -> Vec<bool> {
    patches
        .centres()
        .par_iter()
        .map(|&c| imagery.coverage(frame, c, patches.side_m(), COVERAGE_SAMPLES) >= 1.0)
        .collect()
}

/// Embeds every patch into the store at `out` (created, or resumed when it exists with the
/// same key), calling `progress(done, total)` after each batch. Errors: imagery that does not
/// cover every patch (with the covered fraction) unless `allow_partial`; a store made for
/// other inputs; imagery or encoder failures (naming the file).
pub fn embed_patches(
    req: &EmbedRequest<'_>,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EmbedReport, WagError> {
    let side = req.encoder.sidecar().width_px;
    if req.encoder.sidecar().height_px != side {
        return Err(WagError::Bad {
            path: req.encoder.model().to_owned(),
            message: format!(
                "a satellite encoder needs a square input; the sidecar says {}×{}",
                req.encoder.sidecar().width_px,
                req.encoder.sidecar().height_px
            ),
        });
    }
    let n = req.patches.len();
    let covered = covered_patches(req.imagery, req.frame, req.patches);
    let uncovered = covered.iter().filter(|c| !**c).count();
    if uncovered > 0 && !req.allow_partial {
        return Err(WagError::Coverage(format!(
            "the imagery {} covers {} of the map's {n} patches entirely ({:.1} %); pass --allow-partial-coverage to embed those only (the others get no image evidence)",
            req.imagery.describe(),
            n - uncovered,
            100.0 * (n - uncovered) as f64 / n.max(1) as f64
        )));
    }
    let header = StoreHeader {
        format_version: crate::store::FORMAT_VERSION,
        model: req.model_label.clone(),
        model_hash: format!("{:016x}", req.encoder.model_hash()),
        imagery_hash: format!("{:016x}", req.imagery.content_hash()?),
        patches_hash: patches_hash(req.frame, req.patches),
        patches: n,
        dim: req.encoder.dim(),
        patch_side_m: req.patches.side_m(),
        crop_px: [side, side],
        framework_version: env!("CARGO_PKG_VERSION").to_owned(),
    };
    let mut store = StoreWriter::open(out, header.clone())?;
    let resumed_from = store.rows_done();
    let damaged_cut = store.damaged_rows_cut();
    let dim = header.dim;
    let batch = req.batch.max(1);
    let start = Instant::now();
    let mut embedded = 0usize;
    progress(resumed_from, n);
    let mut first = resumed_from;
    while first < n {
        let last = (first + batch).min(n);
        let idx: Vec<usize> = (first..last).collect();
        let crops: Vec<Option<Vec<u8>>> = idx
            .par_iter()
            .map(|&i| {
                if !covered[i] {
                    return Ok(None);
                }
                req.imagery
                    .crop(
                        req.frame,
                        req.patches.centres()[i],
                        req.patches.side_m(),
                        side,
                    )
                    .map(|c| Some(c.rgb))
            })
            .collect::<Result<_, _>>()?;
        let present: Vec<&[u8]> = crops.iter().flatten().map(Vec::as_slice).collect();
        let mut emb = Vec::with_capacity(present.len() * dim);
        req.encoder.encode(&present, &mut emb)?;
        let mut rows = Vec::with_capacity(idx.len() * dim);
        let mut k = 0;
        for c in &crops {
            if c.is_some() {
                rows.extend_from_slice(&emb[k * dim..(k + 1) * dim]);
                k += 1;
            } else {
                rows.extend(std::iter::repeat_n(f32::NAN, dim));
            }
        }
        store.append(&rows)?;
        embedded += present.len();
        first = last;
        progress(first, n);
    }
    Ok(EmbedReport {
        patches: n,
        resumed_from,
        damaged_cut,
        embedded,
        uncovered,
        seconds: start.elapsed().as_secs_f64(),
        header,
    })
}
