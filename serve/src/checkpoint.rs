//! Checkpoints: a session's whole state in one versioned, checksummed file, written
//! atomically (temporary file, then rename).
//!
//! Layout: the magic `LOCICKP1`, a little-endian `u32` header length, a JSON [`Header`],
//! the filter's state ([`loci_core::Filter::save_state`]), and a little-endian `u64`
//! FNV-1a 64 of every byte before it. A checkpoint restores only into a session of the same
//! configuration (its content hash) and filter; anything else is refused, naming what
//! differs.

use crate::ServeError;
use crate::estimate::LostTracker;
use crate::session::Session;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The file's first bytes.
pub const MAGIC: &[u8; 8] = b"LOCICKP1";
/// The format this build writes.
pub const FORMAT_VERSION: u32 = 1;
/// Largest header accepted, bytes.
const MAX_HEADER_BYTES: usize = 1 << 20;

/// What a checkpoint keeps of a session besides the filter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionParts {
    /// The lost statistic's window.
    pub lost: LostTracker,
    /// The last observation's id.
    pub last_id: Option<String>,
    /// Messages handled.
    pub messages: u64,
    /// Observations made.
    pub observations: usize,
}

/// The JSON header.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The framework version that wrote it.
    pub loci_version: String,
    /// The configuration's content hash, hex.
    pub config_hash: String,
    /// The filter's registry name.
    pub filter: String,
    /// Cells of its grid.
    pub cells: usize,
    /// The session's other state.
    pub session: SessionParts,
}

fn bad(path: &Path, message: impl Into<String>) -> ServeError {
    ServeError::Checkpoint {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// Writes `session`'s state to `path` atomically.
pub fn write(session: &Session, path: &Path) -> Result<(), ServeError> {
    let filter = session.localizer().filter();
    let state = filter.save_state().ok_or_else(|| {
        bad(
            path,
            format!("the `{}` filter cannot be checkpointed", filter.name()),
        )
    })?;
    let header = Header {
        format_version: FORMAT_VERSION,
        loci_version: env!("CARGO_PKG_VERSION").to_owned(),
        config_hash: format!("{:016x}", session.template().config_hash),
        filter: filter.name().to_owned(),
        cells: session.template().grid.len(),
        session: session.parts(),
    };
    let json = serde_json::to_vec(&header).map_err(|e| bad(path, e.to_string()))?;
    let mut bytes = Vec::with_capacity(16 + json.len() + state.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&(json.len() as u32).to_le_bytes());
    bytes.extend_from_slice(&json);
    bytes.extend_from_slice(&state);
    let sum = loci_core::hash::stable_hash(&bytes);
    bytes.extend_from_slice(&sum.to_le_bytes());
    loci_core::io::write_atomically(path, |w| w.write_all(&bytes))
        .map_err(|e| bad(path, e.to_string()))
}

/// Restores `path` into `session` (built from the same configuration).
pub fn restore(session: &mut Session, path: &Path) -> Result<(), ServeError> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, e.to_string()))?;
    if bytes.len() < 20 || &bytes[..8] != MAGIC {
        return Err(bad(path, "not a loci checkpoint (no LOCICKP1 magic)"));
    }
    let (body, sum) = bytes.split_at(bytes.len() - 8);
    let mut stored = [0u8; 8];
    stored.copy_from_slice(sum);
    if u64::from_le_bytes(stored) != loci_core::hash::stable_hash(body) {
        return Err(bad(
            path,
            "its checksum does not match: the file is damaged or torn",
        ));
    }
    let len = u32::from_le_bytes([body[8], body[9], body[10], body[11]]) as usize;
    if len > MAX_HEADER_BYTES || 12 + len > body.len() {
        return Err(bad(
            path,
            format!("a header of {len} bytes does not fit the file"),
        ));
    }
    let header: Header = serde_json::from_slice(&body[12..12 + len])
        .map_err(|e| bad(path, format!("header: {e}")))?;
    if header.format_version != FORMAT_VERSION {
        return Err(bad(
            path,
            format!(
                "format version {} (this build reads {FORMAT_VERSION})",
                header.format_version
            ),
        ));
    }
    let want = format!("{:016x}", session.template().config_hash);
    if header.config_hash != want {
        return Err(bad(
            path,
            format!(
                "it was written for another configuration (hash {}, this session's {want}); restore it with the configuration it was made with",
                header.config_hash
            ),
        ));
    }
    let filter = session.localizer().filter().name().to_owned();
    if header.filter != filter || header.cells != session.template().grid.len() {
        return Err(bad(
            path,
            format!(
                "it holds a `{}` filter over {} cells, this session a `{filter}` over {}",
                header.filter,
                header.cells,
                session.template().grid.len()
            ),
        ));
    }
    session.restore_parts(header.session, &body[12 + len..])
}
