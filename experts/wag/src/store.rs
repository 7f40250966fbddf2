//! `.wag` patch-embedding stores: what `loci wag embed` writes and the WAG expert reads.
//!
//! Layout (format 2): the magic `LOCIWAG1`, a little-endian `u32` header length, a JSON
//! [`StoreHeader`], then one row per patch in the run's patch order: `dim` little-endian
//! `f32` and a little-endian `u64` checksum — FNV-1a 64 of the row's index (`u64` LE) and its
//! value bytes, so a flipped bit, a torn write or two swapped rows fail the row they are in.
//! A row of NaNs marks a patch without imagery (no image evidence). Rows are appended in
//! order, so a store is complete exactly when it holds `patches` whole rows; an interrupted
//! `embed` resumes after the last whole row whose checksum holds (a torn or damaged tail is
//! cut and embedded again), and a reader refuses an incomplete store or one with a row that
//! fails its checksum, naming the row. The header keys the cache: the model's and the
//! imagery's content hashes and the patch grid's hash; a resumed or read store must match
//! all three. Format 1 (no checksums) is refused: re-embed it.

use crate::WagError;
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The file's first bytes.
pub const MAGIC: &[u8; 8] = b"LOCIWAG1";
/// Largest header accepted, bytes.
const MAX_HEADER_BYTES: u32 = 1 << 20;
/// Largest embedding dimension accepted.
pub const MAX_DIM: usize = 1 << 16;
/// The format this build writes and reads (2: a checksum per row).
pub const FORMAT_VERSION: u32 = 2;
/// Bytes of a row's checksum.
const CHECKSUM_BYTES: usize = 8;

/// The JSON header of a `.wag` store.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StoreHeader {
    /// Format version ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// The encoder model file, as given.
    pub model: String,
    /// FNV-1a of the model file, hex.
    pub model_hash: String,
    /// The imagery's content hash (`loci_imagery::Imagery::content_hash`), hex.
    pub imagery_hash: String,
    /// Hash of the patch grid (centres, side, frame origin), hex.
    pub patches_hash: String,
    /// Number of patches (rows).
    pub patches: usize,
    /// Embedding dimension.
    pub dim: usize,
    /// Patch side, metres.
    pub patch_side_m: f64,
    /// Side of the crops fed to the encoder, pixels (width, height).
    pub crop_px: [usize; 2],
    /// The framework version that wrote it.
    pub framework_version: String,
}

impl StoreHeader {
    /// Bytes per row on disk: `dim` values and the row's checksum.
    pub fn row_bytes(&self) -> usize {
        self.dim * 4 + CHECKSUM_BYTES
    }

    /// Where this header's key differs from `other`'s (model, imagery, patches, dim), as a
    /// sentence; `None` when they agree.
    pub fn key_mismatch(&self, other: &StoreHeader) -> Option<String> {
        let mut d = Vec::new();
        if self.model_hash != other.model_hash {
            d.push(format!(
                "model {} (hash {}) vs {} (hash {})",
                self.model, self.model_hash, other.model, other.model_hash
            ));
        }
        if self.imagery_hash != other.imagery_hash {
            d.push(format!(
                "imagery hash {} vs {}",
                self.imagery_hash, other.imagery_hash
            ));
        }
        if self.patches_hash != other.patches_hash || self.patches != other.patches {
            d.push(format!(
                "patch grid {} ({} patches) vs {} ({} patches)",
                self.patches_hash, self.patches, other.patches_hash, other.patches
            ));
        }
        if self.dim != other.dim || self.crop_px != other.crop_px {
            d.push(format!(
                "dim {} / crop {:?} vs {} / {:?}",
                self.dim, self.crop_px, other.dim, other.crop_px
            ));
        }
        (!d.is_empty()).then(|| d.join("; "))
    }
}

fn bad(path: &Path, message: impl Into<String>) -> WagError {
    WagError::Bad {
        path: path.to_owned(),
        message: message.into(),
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> WagError + '_ {
    move |e| bad(path, e.to_string())
}

/// The checksum of row `index` with value bytes `values`.
fn row_checksum(index: usize, values: &[u8]) -> u64 {
    let mut h = loci_core::hash::StableHash::new();
    h.bytes(&(index as u64).to_le_bytes()).bytes(values);
    h.finish()
}

/// Whether on-disk row `index` (values and checksum, [`StoreHeader::row_bytes`] long) holds.
fn row_holds(index: usize, row: &[u8]) -> bool {
    let (values, sum) = row.split_at(row.len() - CHECKSUM_BYTES);
    let mut stored = [0u8; CHECKSUM_BYTES];
    stored.copy_from_slice(sum);
    u64::from_le_bytes(stored) == row_checksum(index, values)
}

/// Reads the header; returns it with the byte offset of row 0.
pub fn read_header(path: &Path) -> Result<(StoreHeader, u64), WagError> {
    let mut f = File::open(path).map_err(io(path))?;
    let mut magic = [0u8; 8];
    f.read_exact(&mut magic)
        .map_err(|_| bad(path, "too short to be a .wag store"))?;
    if &magic != MAGIC {
        return Err(bad(
            path,
            "not a .wag store (no LOCIWAG1 magic); write one with `loci wag embed`",
        ));
    }
    let mut len = [0u8; 4];
    f.read_exact(&mut len)
        .map_err(|_| bad(path, "truncated header"))?;
    let len = u32::from_le_bytes(len);
    if len == 0 || len > MAX_HEADER_BYTES {
        return Err(bad(
            path,
            format!("header length {len} is outside 1..={MAX_HEADER_BYTES}"),
        ));
    }
    let mut buf = vec![0u8; len as usize];
    f.read_exact(&mut buf)
        .map_err(|_| bad(path, "truncated header"))?;
    let h: StoreHeader =
        serde_json::from_slice(&buf).map_err(|e| bad(path, format!("header: {e}")))?;
    if h.format_version != FORMAT_VERSION {
        return Err(bad(
            path,
            format!(
                "format version {} (this build reads {FORMAT_VERSION}, whose rows carry checksums); embed it again with `loci wag embed` into a new file",
                h.format_version
            ),
        ));
    }
    if h.dim == 0 || h.dim > MAX_DIM {
        return Err(bad(
            path,
            format!("dimension {} is outside 1..={MAX_DIM}", h.dim),
        ));
    }
    Ok((h, 12 + u64::from(len)))
}

/// A store being written (created or resumed).
pub struct StoreWriter {
    path: PathBuf,
    file: File,
    header: StoreHeader,
    rows_done: usize,
    damaged_cut: usize,
}

impl StoreWriter {
    /// Opens `path` for `header`: a new store when the file does not exist; otherwise a
    /// resumed one when its key matches (its torn tail cut), and an error naming the
    /// differences when it does not (delete it or write elsewhere).
    pub fn open(path: &Path, header: StoreHeader) -> Result<StoreWriter, WagError> {
        if path.exists() {
            let (old, start) = read_header(path)?;
            if let Some(why) = old.key_mismatch(&header) {
                return Err(bad(
                    path,
                    format!("was made for other inputs ({why}); delete it or choose another -o"),
                ));
            }
            let file = OpenOptions::new()
                .read(true)
                .write(true)
                .open(path)
                .map_err(io(path))?;
            let len = file.metadata().map_err(io(path))?.len();
            let row = header.row_bytes() as u64;
            let whole = (len.saturating_sub(start) / row).min(header.patches as u64);
            let held = rows_that_hold(&file, path, start, whole as usize, &header)?;
            let damaged_cut = whole as usize - held;
            file.set_len(start + held as u64 * row).map_err(io(path))?;
            let mut w = StoreWriter {
                path: path.to_owned(),
                file,
                header,
                rows_done: held,
                damaged_cut,
            };
            w.file.seek(SeekFrom::End(0)).map_err(io(path))?;
            return Ok(w);
        }
        let json = serde_json::to_vec(&header).map_err(|e| bad(path, e.to_string()))?;
        let mut file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(io(path))?;
        file.write_all(MAGIC).map_err(io(path))?;
        file.write_all(&(json.len() as u32).to_le_bytes())
            .map_err(io(path))?;
        file.write_all(&json).map_err(io(path))?;
        file.sync_all().map_err(io(path))?;
        Ok(StoreWriter {
            path: path.to_owned(),
            file,
            header,
            rows_done: 0,
            damaged_cut: 0,
        })
    }

    /// Whole rows of a resumed store that failed their checksum (the first such row and every
    /// row after it), cut to be embedded again; 0 for a new store.
    pub fn damaged_rows_cut(&self) -> usize {
        self.damaged_cut
    }

    /// Rows already in the store.
    pub fn rows_done(&self) -> usize {
        self.rows_done
    }

    /// Appends whole rows (`k · dim` values; NaN rows for patches without imagery) and syncs.
    pub fn append(&mut self, rows: &[f32]) -> Result<(), WagError> {
        let dim = self.header.dim;
        if !rows.len().is_multiple_of(dim)
            || self.rows_done + rows.len() / dim > self.header.patches
        {
            return Err(bad(
                &self.path,
                format!(
                    "{} values do not make whole rows within {} patches",
                    rows.len(),
                    self.header.patches
                ),
            ));
        }
        let k = rows.len() / dim;
        let mut bytes = Vec::with_capacity(k * self.header.row_bytes());
        for (i, row) in rows.chunks_exact(dim).enumerate() {
            let from = bytes.len();
            for v in row {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
            let sum = row_checksum(self.rows_done + i, &bytes[from..]);
            bytes.extend_from_slice(&sum.to_le_bytes());
        }
        self.file.write_all(&bytes).map_err(io(&self.path))?;
        self.file.sync_data().map_err(io(&self.path))?;
        self.rows_done += rows.len() / dim;
        Ok(())
    }
}

/// Reads a complete store: its header and the rows (`patches · dim` values).
pub fn read(path: &Path) -> Result<(StoreHeader, Vec<f32>), WagError> {
    let (h, start) = read_header(path)?;
    let len = std::fs::metadata(path).map_err(io(path))?.len();
    let want = (h.patches as u64)
        .checked_mul(h.row_bytes() as u64)
        .and_then(|b| b.checked_add(start))
        .ok_or_else(|| bad(path, "size overflows"))?;
    if len < want {
        let done = len.saturating_sub(start) / h.row_bytes() as u64;
        return Err(bad(
            path,
            format!(
                "incomplete: {done} of {} patches embedded; rerun `loci wag embed` with the same arguments to finish it",
                h.patches
            ),
        ));
    }
    if len > want {
        return Err(bad(
            path,
            format!("{} bytes after the last of {} rows", len - want, h.patches),
        ));
    }
    let mut f = File::open(path).map_err(io(path))?;
    f.seek(SeekFrom::Start(start)).map_err(io(path))?;
    let mut bytes = vec![0u8; (want - start) as usize];
    f.read_exact(&mut bytes).map_err(io(path))?;
    let mut data = Vec::with_capacity(h.patches * h.dim);
    for (i, row) in bytes.chunks_exact(h.row_bytes()).enumerate() {
        if !row_holds(i, row) {
            return Err(bad(
                path,
                format!(
                    "row {i} (patch {i}) fails its checksum: the store is damaged; embed it again with `loci wag embed` (a resumed run re-embeds from the first damaged row)"
                ),
            ));
        }
        data.extend(
            row[..h.dim * 4]
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        );
    }
    Ok((h, data))
}

/// How many of the first `whole` rows of an open store hold their checksums, in order (the
/// rows up to the first that fails).
fn rows_that_hold(
    file: &File,
    path: &Path,
    start: u64,
    whole: usize,
    header: &StoreHeader,
) -> Result<usize, WagError> {
    let mut f = file.try_clone().map_err(io(path))?;
    f.seek(SeekFrom::Start(start)).map_err(io(path))?;
    let mut reader = std::io::BufReader::new(f);
    let mut row = vec![0u8; header.row_bytes()];
    for i in 0..whole {
        reader.read_exact(&mut row).map_err(io(path))?;
        if !row_holds(i, &row) {
            return Ok(i);
        }
    }
    Ok(whole)
}
