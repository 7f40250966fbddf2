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

pub mod encoder;
pub mod npy;

use loci_core::{ComponentError, Evidence, Expert, Observation};
use multiversion::multiversion;
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Registry name of the WAG expert.
pub const NAME: &str = "wag";
/// σ_WAG of eq. 6 (paper §Baselines and Ablations: 0.1809, the maximum-likelihood fit on
/// true panorama–patch pairs of Seattle).
pub const DEFAULT_SIGMA_WAG: f64 = 0.1809;
/// Patches per parallel task of [`similarities`].
const CHUNK_ROWS: usize = 4096;

/// Errors of the WAG expert's inputs.
#[derive(Debug, thiserror::Error)]
pub enum WagError {
    /// An embedding file.
    #[error(transparent)]
    Npy(#[from] npy::NpyError),
    /// Embeddings that cannot be used.
    #[error("{}: {message}", path.display())]
    Bad {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// L2-normalised embeddings, one row per item, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Embeddings {
    rows: usize,
    dim: usize,
    data: Vec<f32>,
}

impl Embeddings {
    /// From a row-major `rows × dim` buffer; every row is L2-normalised. Errors on a length
    /// mismatch, a zero dimension, a non-finite value or an all-zero row (naming the row).
    pub fn new(rows: usize, dim: usize, mut data: Vec<f32>) -> Result<Embeddings, String> {
        if dim == 0 {
            return Err("embeddings have dimension 0".into());
        }
        if data.len() != rows * dim {
            return Err(format!(
                "{} values for {rows} rows of dimension {dim}",
                data.len()
            ));
        }
        for (r, row) in data.chunks_exact_mut(dim).enumerate() {
            if let Some(c) = row.iter().position(|v| !v.is_finite()) {
                return Err(format!("row {r} has a non-finite value at column {c}"));
            }
            let norm = row
                .iter()
                .map(|&v| f64::from(v) * f64::from(v))
                .sum::<f64>()
                .sqrt();
            if norm == 0.0 {
                return Err(format!("row {r} is all zeros (no direction to compare)"));
            }
            for v in row.iter_mut() {
                *v = (f64::from(*v) / norm) as f32;
            }
        }
        Ok(Embeddings { rows, dim, data })
    }

    /// From a `.npy` file `[rows, dim]`.
    pub fn from_npy(path: &Path) -> Result<Embeddings, WagError> {
        let a = npy::read(path)?;
        Embeddings::new(a.rows, a.dim, a.data).map_err(|message| WagError::Bad {
            path: path.to_owned(),
            message,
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

    /// Row `i` (unit length).
    pub fn row(&self, i: usize) -> Option<&[f32]> {
        self.data.get(i * self.dim..(i + 1) * self.dim)
    }
}

#[multiversion(targets("x86_64+avx2+fma"))]
fn dot_rows(rows: &[f32], q: &[f32], out: &mut [f32]) {
    let d = q.len();
    for (o, row) in out.iter_mut().zip(rows.chunks_exact(d)) {
        // Eight independent accumulators let the compiler vectorise and pipeline the sum.
        let mut acc = [0.0f32; 8];
        let mut i = 0;
        while i + 8 <= d {
            for k in 0..8 {
                acc[k] += row[i + k] * q[i + k];
            }
            i += 8;
        }
        let mut s = acc.iter().sum::<f32>();
        while i < d {
            s += row[i] * q[i];
            i += 1;
        }
        *o = s;
    }
}

/// Cosine similarities of the unit query `q` with every row of `patches` into `out` (length
/// `patches.rows()`), in parallel over chunks of rows. Errors on a length mismatch.
pub fn similarities(patches: &Embeddings, q: &[f32], out: &mut [f32]) -> Result<(), String> {
    if q.len() != patches.dim {
        return Err(format!(
            "the panorama embedding has dimension {}, the patch embeddings {}",
            q.len(),
            patches.dim
        ));
    }
    if out.len() != patches.rows {
        return Err(format!(
            "output has {} entries for {} patches",
            out.len(),
            patches.rows
        ));
    }
    out.par_chunks_mut(CHUNK_ROWS)
        .zip(patches.data.par_chunks(CHUNK_ROWS * patches.dim))
        .for_each(|(o, rows)| dot_rows(rows, q, o));
    Ok(())
}

/// Eq. 6 with the ½: `patch_ll[p] = −½·((max − s_p)/σ)²` from the similarities `s` (in
/// place: `s` becomes the log-likelihood). Uninformative when no similarity is finite.
pub fn log_likelihood_in_place(s: &mut [f32], sigma: f64) -> Evidence {
    let max = s
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    if max == f32::NEG_INFINITY {
        return Evidence::Uninformative;
    }
    let k = (0.5 / (sigma * sigma)) as f32;
    for v in s.iter_mut() {
        let r = max - *v;
        *v = if r.is_finite() {
            -k * r * r
        } else {
            f32::NEG_INFINITY
        };
    }
    Evidence::Informative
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
pub struct WagExpert {
    patches: Arc<Embeddings>,
    panoramas: Arc<PanoramaEmbeddings>,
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
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(ComponentError::new(
                NAME,
                format!("sigma must be a positive finite number, got {sigma}"),
            ));
        }
        if patches.dim() != panoramas.dim() {
            return Err(ComponentError::new(
                NAME,
                format!(
                    "patch embeddings have dimension {} but the panorama embeddings of {} have {}",
                    patches.dim(),
                    panoramas.file.display(),
                    panoramas.dim()
                ),
            ));
        }
        Ok(WagExpert {
            patches,
            panoramas,
            sigma,
        })
    }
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
        let id = &observation.panorama.id;
        let q = self.panoramas.get(id).ok_or_else(|| {
            ComponentError::new(
                NAME,
                format!(
                    "no embedding for panorama {id:?} in {} ({} panoramas)",
                    self.panoramas.file.display(),
                    self.panoramas.len()
                ),
            )
        })?;
        similarities(&self.patches, q, patch_ll).map_err(|m| ComponentError::new(NAME, m))?;
        Ok(log_likelihood_in_place(patch_ll, self.sigma))
    }
}

#[cfg(test)]
mod tests;
