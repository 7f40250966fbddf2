//! # loci-expert-wag
//!
//! The image expert of the paper's product of experts: WAG (Downes et al., city-wide
//! street-to-satellite geolocalization). A siamese encoder maps every overhead patch and each
//! panorama to an embedding; the expert's likelihood over patches is eq. 6 on their cosine
//! similarities s_p:
//!
//! `log p(o | x_p, I) = −½·((max_q s_q − s_p) / σ_WAG)²`, σ_WAG = 0.1809 (paper §Baselines,
//! fit on Seattle) — with the ½ of the reference implementation, the Gaussian whose
//! maximum-likelihood σ is the half-normal fit (the paper typesets eq. 6 without it; see
//! `docs/fidelity.md`).
//!
//! Key design decision: the expert consumes **embeddings, not images** — the patch
//! embeddings of a map (one `.npy` `[P, D]` in the run's patch order) and the panoramas'
//! (`.npy` `[N, D]` plus a `.npy.csv` naming each row's `panorama_id`). Whoever trained a WAG
//! model exports its two branches' outputs to these files; the expert itself is one
//! L2-normalised matrix–vector product per panorama ([`similarities`], vectorised and parallel
//! over patches) and eq. 6. Embedding overhead imagery and panoramas with an ONNX encoder is a
//! separate stage that writes the same files.

mod likelihood;
pub use likelihood::log_likelihood_in_place;
pub mod embed;
pub mod encoder;
pub mod error;
mod int4;
pub use int4::{Int4Embeddings, similarities_int4};
pub mod npy;
pub mod options;
pub mod plugin;
pub mod simulated;
pub mod store;

pub use error::{EmbeddingsError, PictureError, WagError};
pub use options::WagOptions;

use loci_core::{ComponentError, Evidence, Expert, Observation};
use multiversion::multiversion;
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Registry name of the WAG expert.
pub const NAME: &str = loci_config::names::WAG;
/// σ_WAG of eq. 6 (paper §Baselines and Ablations: 0.1809, the maximum-likelihood fit on
/// true panorama–patch pairs of Seattle).
pub const DEFAULT_SIGMA_WAG: f64 = 0.1809;
/// Patches per parallel task of [`similarities`].
pub(crate) const CHUNK_ROWS: usize = 4096;

/// L2-normalised embeddings, one row per item, row-major. A row of NaNs in the input marks
/// an item without an embedding (a patch the imagery does not cover): it is kept as
/// *missing*, and its similarity is NaN (no evidence; see [`log_likelihood_in_place`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Embeddings {
    rows: usize,
    dim: usize,
    data: Vec<f32>,
    missing: Vec<usize>,
}

impl Embeddings {
    /// From a row-major `rows × dim` buffer; every row is L2-normalised, rows of NaNs are
    /// missing. Errors on a length mismatch, a zero dimension, a non-finite value in a row
    /// that is not all NaN, or an all-zero row (naming the row).
    pub fn new(rows: usize, dim: usize, mut data: Vec<f32>) -> Result<Embeddings, EmbeddingsError> {
        if dim == 0 {
            return Err(EmbeddingsError::ZeroDimension);
        }
        if Some(data.len()) != rows.checked_mul(dim) {
            return Err(EmbeddingsError::Length {
                values: data.len(),
                rows,
                dim,
            });
        }
        let mut missing = Vec::new();
        for (r, row) in data.chunks_exact_mut(dim).enumerate() {
            if row.iter().all(|v| v.is_nan()) {
                missing.push(r);
                row.fill(0.0);
                continue;
            }
            if let Some(c) = row.iter().position(|v| !v.is_finite()) {
                return Err(EmbeddingsError::NonFinite { row: r, column: c });
            }
            let norm = row
                .iter()
                .map(|&v| f64::from(v) * f64::from(v))
                .sum::<f64>()
                .sqrt();
            if norm == 0.0 {
                return Err(EmbeddingsError::ZeroRow { row: r });
            }
            for v in row.iter_mut() {
                *v = (f64::from(*v) / norm) as f32;
            }
        }
        Ok(Embeddings {
            rows,
            dim,
            data,
            missing,
        })
    }

    /// From a `.npy` `[rows, dim]` or a `.wag` store (recognised by its magic). A `.wag`
    /// store must be complete and, when `patches_hash` is given, made for that patch grid.
    pub fn from_file(path: &Path, patches_hash: Option<&str>) -> Result<Embeddings, WagError> {
        let mut magic = [0u8; 8];
        let is_store = std::fs::File::open(path)
            .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut magic))
            .is_ok()
            && &magic == store::MAGIC;
        if !is_store {
            return Embeddings::from_npy(path);
        }
        let (h, data) = store::read(path)?;
        if let Some(want) = patches_hash
            && h.patches_hash != want
        {
            return Err(WagError::Bad {
                path: path.to_owned(),
                message: format!(
                    "was embedded for another patch grid (hash {}, {} patches of {} m) than this run's (hash {want}); embed this map's patches with `loci wag embed`",
                    h.patches_hash, h.patches, h.patch_side_m
                ),
            });
        }
        Embeddings::new(h.patches, h.dim, data).map_err(|e| WagError::Bad {
            path: path.to_owned(),
            message: e.to_string(),
        })
    }

    /// Rows without an embedding, ascending.
    pub fn missing(&self) -> &[usize] {
        &self.missing
    }

    /// From a `.npy` file `[rows, dim]`.
    pub fn from_npy(path: &Path) -> Result<Embeddings, WagError> {
        let a = npy::read(path)?;
        Embeddings::new(a.rows, a.dim, a.data).map_err(|e| WagError::Bad {
            path: path.to_owned(),
            message: e.to_string(),
        })
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Row `i` (unit length; `None` for a missing row or out of range).
    pub fn row(&self, i: usize) -> Option<&[f32]> {
        if self.missing.binary_search(&i).is_ok() {
            return None;
        }
        self.data.get(i * self.dim..(i + 1) * self.dim)
    }
}

#[multiversion(targets("x86_64+avx2+fma"))]
fn dot_rows(rows: &[f32], q: &[f32], out: &mut [f32]) {
    let d = q.len();
    let body = d / 16 * 16;
    for (o, row) in out.iter_mut().zip(rows.chunks_exact(d)) {
        // Sixteen independent accumulators let the compiler vectorise and pipeline the sum.
        let mut acc = [0.0f32; 16];
        for (r16, q16) in row[..body].chunks_exact(16).zip(q[..body].chunks_exact(16)) {
            for k in 0..16 {
                acc[k] += r16[k] * q16[k];
            }
        }
        let mut s = acc.iter().sum::<f32>();
        for (r, qv) in row[body..].iter().zip(&q[body..]) {
            s += r * qv;
        }
        *o = s;
    }
}

/// How patch embeddings are held in memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Storage {
    /// f32 when the f32 matrix is at most [`AUTO_INT8_ABOVE_BYTES`], int8 above.
    #[default]
    Auto,
    /// 4 bytes per value.
    F32,
    /// 1 byte per value: each row symmetrically quantised with its own scale
    /// (`value ≈ scale_row · q`, q ∈ [−127, 127]); the query is quantised to i16 and the
    /// products summed exactly in integers, then scaled. A quarter of the memory traffic;
    /// cosine errors are ≤ ½·scale_row·Σ|q_i|: measured at dimension 384 up to 2.0·10⁻³ on
    /// Gaussian unit rows and 1.8·10⁻³ on real backbone embeddings, far below σ_WAG. Rankings
    /// are not always kept: on 144 real aerial-crop embeddings (nearly parallel) the top-1
    /// changed for 9 queries, the top-10 overlap was 9.78 of 10 (experts/wag/tests/encoder.rs).
    Int8,
    /// Half a byte per value after a fixed orthogonal map (random signs and block
    /// Walsh–Hadamard transforms, which leave cosines unchanged), codes in [−7, 7] with one
    /// scale per row; the query is quantised to i16, products summed in integers. Half of
    /// int8's memory traffic; larger errors (measured in docs/image-expert.md, "Storage").
    Int4,
}

/// The f32 matrix size above which [`Storage::Auto`] chooses int8 (64 MiB: ~44k patches of
/// dimension 384).
pub const AUTO_INT8_ABOVE_BYTES: usize = 64 << 20;

impl Storage {
    /// Parses `auto`, `f32`, `int8` or `int4`.
    pub fn parse(text: &str) -> Result<Storage, loci_core::ValueError> {
        match text {
            "auto" => Ok(Storage::Auto),
            "f32" => Ok(Storage::F32),
            "int8" => Ok(Storage::Int8),
            "int4" => Ok(Storage::Int4),
            other => Err(loci_core::ValueError::UnknownName {
                what: "storage",
                got: other.to_owned(),
                known: "auto, f32, int8, int4".into(),
            }),
        }
    }

    /// The concrete storage for a `rows × dim` matrix.
    pub fn resolve(self, rows: usize, dim: usize) -> Storage {
        match self {
            Storage::Auto if rows.saturating_mul(dim).saturating_mul(4) > AUTO_INT8_ABOVE_BYTES => {
                Storage::Int8
            }
            Storage::Auto => Storage::F32,
            s => s,
        }
    }
}

/// Patch embeddings quantised to int8 with one scale per row (see [`Storage::Int8`]).
#[derive(Clone, Debug)]
pub struct Int8Embeddings {
    rows: usize,
    dim: usize,
    values: Vec<i8>,
    scales: Vec<f32>,
    missing: Vec<usize>,
}

impl Int8Embeddings {
    /// Quantises unit rows.
    pub fn from_f32(e: &Embeddings) -> Int8Embeddings {
        let mut values = vec![0i8; e.data.len()];
        let mut scales = vec![0.0f32; e.rows];
        values
            .par_chunks_mut(e.dim)
            .zip(e.data.par_chunks(e.dim))
            .zip(scales.par_iter_mut())
            .for_each(|((q, row), scale)| {
                let m = row.iter().fold(0.0f32, |a, v| a.max(v.abs()));
                if m > 0.0 {
                    *scale = m / 127.0;
                    for (qi, &v) in q.iter_mut().zip(row) {
                        *qi = (v / *scale).round().clamp(-127.0, 127.0) as i8;
                    }
                }
            });
        Int8Embeddings {
            rows: e.rows,
            dim: e.dim,
            values,
            scales,
            missing: e.missing.clone(),
        }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Bytes held by the values and scales.
    pub fn bytes(&self) -> usize {
        self.values.len() + 4 * self.scales.len()
    }
}

/// Values per block of integer accumulation: 256 · 127 · 32767 < 2³¹, so an i32 sum of a
/// block cannot overflow.
const I8_BLOCK: usize = 256;

#[multiversion(targets("x86_64+avx2+fma"))]
fn dot_rows_i8(rows: &[i8], scales: &[f32], q: &[i16], q_scale: f32, out: &mut [f32]) {
    let d = q.len();
    for ((o, row), &scale) in out.iter_mut().zip(rows.chunks_exact(d)).zip(scales) {
        // i8 × i16 products summed in i32 lanes (vpmaddwd on AVX2), per block.
        let mut total = 0i64;
        for (rb, qb) in row.chunks(I8_BLOCK).zip(q.chunks(I8_BLOCK)) {
            let mut acc = [0i32; 32];
            let body = rb.len() / 32 * 32;
            for (r32, q32) in rb[..body].chunks_exact(32).zip(qb[..body].chunks_exact(32)) {
                for k in 0..32 {
                    acc[k] += i32::from(r32[k]) * i32::from(q32[k]);
                }
            }
            let mut s: i32 = acc.iter().sum();
            for (r, qv) in rb[body..].iter().zip(&qb[body..]) {
                s += i32::from(*r) * i32::from(*qv);
            }
            total += i64::from(s);
        }
        *o = total as f32 * scale * q_scale;
    }
}

/// The query quantised to i16 with one scale (relative error ≤ 1/65534 of its largest value).
fn quantise_query(q: &[f32]) -> (Vec<i16>, f32) {
    let (levels, scale) = quantised_levels(q, 32767.0);
    (levels.map(|v| v as i16).collect(), scale)
}

/// `q`'s values as whole levels in [−`max_level`, `max_level`] with one symmetric scale
/// (`value ≈ scale · level`); all zeros and scale 0 for a zero or non-finite query.
pub(crate) fn quantised_levels(q: &[f32], max_level: f32) -> (impl Iterator<Item = f32>, f32) {
    let m = q.iter().fold(0.0f32, |a, v| a.max(v.abs()));
    let scale = if m > 0.0 && m.is_finite() {
        m / max_level
    } else {
        0.0
    };
    let levels = q.iter().map(move |&v| {
        if scale > 0.0 {
            (v / scale).round().clamp(-max_level, max_level)
        } else {
            0.0
        }
    });
    (levels, scale)
}

/// The query must have the patches' dimension and the output one entry per patch.
pub(crate) fn check_shapes(
    q: usize,
    out: usize,
    dim: usize,
    rows: usize,
) -> Result<(), EmbeddingsError> {
    if q != dim {
        return Err(EmbeddingsError::QueryDimension { query: q, dim });
    }
    if out != rows {
        return Err(EmbeddingsError::OutputLength { out, rows });
    }
    Ok(())
}

/// [`similarities`] for int8 patch embeddings.
pub fn similarities_int8(
    patches: &Int8Embeddings,
    q: &[f32],
    out: &mut [f32],
) -> Result<(), EmbeddingsError> {
    check_shapes(q.len(), out.len(), patches.dim, patches.rows)?;
    let (qi, q_scale) = quantise_query(q);
    out.par_chunks_mut(CHUNK_ROWS)
        .zip(patches.values.par_chunks(CHUNK_ROWS * patches.dim))
        .zip(patches.scales.par_chunks(CHUNK_ROWS))
        .for_each(|((o, rows), scales)| dot_rows_i8(rows, scales, &qi, q_scale, o));
    for &m in &patches.missing {
        out[m] = f32::NAN;
    }
    Ok(())
}

/// Patch embeddings in the storage chosen for them.
#[derive(Clone, Debug)]
pub enum PatchMatrix {
    /// f32 rows.
    F32(Embeddings),
    /// int8 rows.
    Int8(Int8Embeddings),
    /// int4 rows.
    Int4(Int4Embeddings),
}

impl PatchMatrix {
    /// `e` in `storage` (resolved for its size).
    pub fn new(e: Embeddings, storage: Storage) -> PatchMatrix {
        match storage.resolve(e.rows, e.dim) {
            Storage::Int8 => PatchMatrix::Int8(Int8Embeddings::from_f32(&e)),
            Storage::Int4 => PatchMatrix::Int4(Int4Embeddings::from_f32(&e)),
            _ => PatchMatrix::F32(e),
        }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        match self {
            PatchMatrix::F32(e) => e.rows(),
            PatchMatrix::Int8(e) => e.rows(),
            PatchMatrix::Int4(e) => e.rows(),
        }
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        match self {
            PatchMatrix::F32(e) => e.dim(),
            PatchMatrix::Int8(e) => e.dim(),
            PatchMatrix::Int4(e) => e.dim(),
        }
    }

    /// `"f32"`, `"int8"` or `"int4"`.
    pub fn storage_name(&self) -> &'static str {
        match self {
            PatchMatrix::F32(_) => "f32",
            PatchMatrix::Int8(_) => "int8",
            PatchMatrix::Int4(_) => "int4",
        }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        match self {
            PatchMatrix::F32(e) => 4 * e.data.len(),
            PatchMatrix::Int8(e) => e.bytes(),
            PatchMatrix::Int4(e) => e.bytes(),
        }
    }

    /// Cosine similarities of the unit query with every row (NaN for missing rows).
    pub fn similarities(&self, q: &[f32], out: &mut [f32]) -> Result<(), EmbeddingsError> {
        match self {
            PatchMatrix::F32(e) => similarities(e, q, out),
            PatchMatrix::Int8(e) => similarities_int8(e, q, out),
            PatchMatrix::Int4(e) => similarities_int4(e, q, out),
        }
    }
}

/// Cosine similarities of the unit query `q` with every row of `patches` into `out` (length
/// `patches.rows()`), in parallel over chunks of rows; NaN for missing rows. Errors on a
/// length mismatch.
pub fn similarities(
    patches: &Embeddings,
    q: &[f32],
    out: &mut [f32],
) -> Result<(), EmbeddingsError> {
    check_shapes(q.len(), out.len(), patches.dim, patches.rows)?;
    out.par_chunks_mut(CHUNK_ROWS)
        .zip(patches.data.par_chunks(CHUNK_ROWS * patches.dim))
        .for_each(|(o, rows)| dot_rows(rows, q, o));
    for &m in &patches.missing {
        out[m] = f32::NAN;
    }
    Ok(())
}

/// Panorama embeddings by panorama id: a `.npy` `[N, D]` and, beside it, `<file>.csv` with a
/// `panorama_id` header and one id per row, in the same order.
#[derive(Clone, Debug)]
pub struct PanoramaEmbeddings {
    file: PathBuf,
    embeddings: Embeddings,
    index: HashMap<String, usize>,
}

impl PanoramaEmbeddings {
    /// Reads `file` and `file.csv`. Errors name the file and the line: a missing or extra id,
    /// a duplicate id, a header other than `panorama_id`.
    pub fn read(file: &Path) -> Result<PanoramaEmbeddings, WagError> {
        let embeddings = Embeddings::from_npy(file)?;
        let ids_file = PathBuf::from(format!("{}.csv", file.display()));
        let bad = |message: String| WagError::Bad {
            path: ids_file.clone(),
            message,
        };
        let text = std::fs::read_to_string(&ids_file).map_err(|e| {
            bad(format!(
                "cannot read the panorama ids ({e}); write one `panorama_id` per row of {}",
                file.display()
            ))
        })?;
        let mut lines = text.lines();
        match lines.next().map(str::trim) {
            Some("panorama_id") => {}
            other => {
                return Err(bad(format!(
                    "line 1: expected the header `panorama_id`, got {other:?}"
                )));
            }
        }
        let mut index = HashMap::new();
        for (i, line) in lines.enumerate() {
            let id = line.trim();
            if id.is_empty() {
                return Err(bad(format!("line {}: empty panorama id", i + 2)));
            }
            if index.insert(id.to_owned(), i).is_some() {
                return Err(bad(format!(
                    "line {}: panorama id {id:?} appears twice",
                    i + 2
                )));
            }
        }
        if index.len() != embeddings.rows() {
            return Err(bad(format!(
                "{} ids for {} embedding rows in {}",
                index.len(),
                embeddings.rows(),
                file.display()
            )));
        }
        Ok(PanoramaEmbeddings {
            file: file.to_owned(),
            embeddings,
            index,
        })
    }

    /// The embedding of panorama `id`.
    pub fn get(&self, id: &str) -> Option<&[f32]> {
        self.index.get(id).and_then(|&i| self.embeddings.row(i))
    }

    /// Number of panoramas.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.embeddings.dim()
    }
}

/// The WAG expert (see the crate docs).
///
/// A panorama's embedding comes from the panorama-embeddings file when it has the
/// panorama's id, else from the panorama encoder applied to the panorama's picture.
pub struct WagExpert {
    patches: Arc<PatchMatrix>,
    panoramas: Option<Arc<PanoramaEmbeddings>>,
    encoder: Option<Arc<encoder::ImageEncoder>>,
    sigma: f64,
}

impl WagExpert {
    /// An expert over `patches` (in the run's patch order) for the panoramas of
    /// `panoramas`, with σ of eq. 6.
    pub fn new(
        patches: Arc<Embeddings>,
        panoramas: Arc<PanoramaEmbeddings>,
        sigma: f64,
    ) -> Result<WagExpert, ComponentError> {
        let patches = Arc::new(PatchMatrix::F32(Arc::unwrap_or_clone(patches)));
        WagExpert::with_sources(patches, Some(panoramas), None, sigma)
    }

    /// An expert with precomputed panorama embeddings, a panorama encoder, or both (the
    /// file first). Errors when neither is given, σ is not positive and finite, or a
    /// dimension differs from the patches'.
    pub fn with_sources(
        patches: Arc<PatchMatrix>,
        panoramas: Option<Arc<PanoramaEmbeddings>>,
        encoder: Option<Arc<encoder::ImageEncoder>>,
        sigma: f64,
    ) -> Result<WagExpert, ComponentError> {
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(ComponentError::new(
                NAME,
                format!("sigma must be a positive finite number, got {sigma}"),
            ));
        }
        if panoramas.is_none() && encoder.is_none() {
            return Err(ComponentError::new(
                NAME,
                "needs panorama embeddings or a panorama encoder",
            ));
        }
        if let Some(p) = &panoramas
            && patches.dim() != p.dim()
        {
            return Err(ComponentError::new(
                NAME,
                format!(
                    "patch embeddings have dimension {} but the panorama embeddings of {} have {}",
                    patches.dim(),
                    p.file.display(),
                    p.dim()
                ),
            ));
        }
        if let Some(e) = &encoder
            && patches.dim() != e.dim()
        {
            return Err(ComponentError::new(
                NAME,
                format!(
                    "patch embeddings have dimension {} but the panorama encoder {} gives {}",
                    patches.dim(),
                    e.model().display(),
                    e.dim()
                ),
            ));
        }
        Ok(WagExpert {
            patches,
            panoramas,
            encoder,
            sigma,
        })
    }

    /// The embedding of a panorama (see the type's docs).
    fn embedding(
        &self,
        panorama: &loci_core::Panorama,
    ) -> Result<std::borrow::Cow<'_, [f32]>, ComponentError> {
        let id = &panorama.id;
        if let Some(q) = self.panoramas.as_ref().and_then(|p| p.get(id)) {
            return Ok(std::borrow::Cow::Borrowed(q));
        }
        let from_file = self.panoramas.as_ref().map(|p| {
            format!(
                "no embedding for panorama {id:?} in {} ({} panoramas)",
                p.file.display(),
                p.len()
            )
        });
        let (Some(enc), Some(path)) = (&self.encoder, &panorama.image_path) else {
            return Err(ComponentError::new(
                NAME,
                from_file.unwrap_or_else(|| {
                    format!(
                        "panorama {id:?} has no picture to encode (give the run's pictures: `--panorama-dir` / `panoramas`)"
                    )
                }),
            ));
        };
        let picture = read_picture(path).map_err(|e| ComponentError::new(NAME, e.to_string()))?;
        let q = enc
            .encode_picture(&picture)
            .map_err(|e| ComponentError::new(NAME, e.to_string()))?;
        Ok(std::borrow::Cow::Owned(q))
    }
}

/// Largest panorama side decoded, pixels.
const MAX_PICTURE_SIDE_PX: u32 = 16_384;

/// Reads a picture with decoding limits (pictures are untrusted input).
pub fn read_picture(path: &Path) -> Result<image::RgbImage, PictureError> {
    let fail = |message: String| PictureError {
        path: path.to_owned(),
        message,
    };
    let mut reader = image::ImageReader::open(path)
        .map_err(|e| fail(e.to_string()))?
        .with_guessed_format()
        .map_err(|e| fail(e.to_string()))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_PICTURE_SIDE_PX);
    limits.max_image_height = Some(MAX_PICTURE_SIDE_PX);
    limits.max_alloc = Some(1 << 30);
    reader.limits(limits);
    Ok(reader
        .decode()
        .map_err(|e| fail(format!("not a decodable picture: {e}")))?
        .to_rgb8())
}

impl Expert for WagExpert {
    fn name(&self) -> &str {
        NAME
    }

    fn patches(&self) -> usize {
        self.patches.rows()
    }

    fn log_likelihood(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        let q = self.embedding(observation.panorama)?;
        self.patches
            .similarities(&q, patch_ll)
            .map_err(|e| ComponentError::new(NAME, e.to_string()))?;
        Ok(log_likelihood_in_place(patch_ll, self.sigma))
    }
}

#[cfg(test)]
mod tests;

/// The residuals σ_WAG is fitted on (paper §Baselines: "maximum likelihood fit on true
/// panorama–satellite patch pairs"): `max_j s_j − s_p` for every patch p whose footprint
/// holds the panorama (positives and semi-positives, as for the MSM expert's σ). Patches
/// without a similarity are skipped.
pub fn residuals(similarities: &[f32], containing: &[u32]) -> Vec<f64> {
    let max = similarities
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    if max == f32::NEG_INFINITY {
        return Vec::new();
    }
    containing
        .iter()
        .filter_map(|&p| similarities.get(p as usize))
        .filter(|s| s.is_finite())
        .map(|&s| f64::from(max - s))
        .collect()
}

/// The half-normal maximum-likelihood σ of residuals: `sqrt(mean r²)`; `None` when empty.
pub fn fit_sigma(residuals: &[f64]) -> Option<f64> {
    (!residuals.is_empty())
        .then(|| (residuals.iter().map(|r| r * r).sum::<f64>() / residuals.len() as f64).sqrt())
}

impl WagExpert {
    /// The cosine similarities of every patch for a panorama (before eq. 6).
    pub fn similarities_of(
        &self,
        panorama: &loci_core::Panorama,
        out: &mut [f32],
    ) -> Result<(), ComponentError> {
        let q = self.embedding(panorama)?;
        self.patches
            .similarities(&q, out)
            .map_err(|e| ComponentError::new(NAME, e.to_string()))
    }
}
