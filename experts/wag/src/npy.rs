//! Two-dimensional little-endian `float32` arrays in NumPy's `.npy` format (versions 1.0,
//! 2.0 and 3.0), the interchange format for embeddings: `numpy.save("patches.npy", e)` with
//! `e.astype("<f4")` of shape `[rows, dim]` in C order.
//!
//! Files are untrusted: the header is parsed strictly (dtype `<f4`, `fortran_order: False`,
//! a 2-tuple shape), its length is bounded, and the payload must be exactly `rows × dim × 4`
//! bytes — checked against the file's size before anything is allocated.

use std::io::Read;
use std::path::{Path, PathBuf};

const MAGIC: &[u8] = b"\x93NUMPY";
/// Longest header accepted (NumPy writes 118 bytes or so).
const MAX_HEADER: usize = 64 * 1024;

/// A bad `.npy` file.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a `.npy` file of the kind accepted.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// A `rows × dim` row-major float32 array.
#[derive(Clone, Debug, PartialEq)]
pub struct Array2 {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub dim: usize,
    /// `rows × dim` values, row-major.
    pub data: Vec<f32>,
}

fn format_err(path: &Path, message: impl Into<String>) -> NpyError {
    NpyError::Format {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// A value of the header dictionary (a Python literal).
#[derive(Debug, PartialEq)]
enum HeaderValue {
    Str(String),
    Bool(bool),
    /// A tuple of integers, as written.
    Tuple(Vec<String>),
}

/// Parses the header's Python dictionary literal strictly: quoted keys, values that are
/// quoted strings, `True`/`False` or tuples of integers; nothing after the closing brace but
/// whitespace. Keys are matched whole (a key's name inside another value is just text).
fn parse_dict(text: &str) -> Result<Vec<(String, HeaderValue)>, String> {
    let mut chars = text.trim().char_indices().peekable();
    let src = text.trim();
    let skip_ws = |it: &mut std::iter::Peekable<std::str::CharIndices<'_>>| {
        while it.peek().is_some_and(|(_, c)| c.is_whitespace()) {
            it.next();
        }
    };
    let string =
        |it: &mut std::iter::Peekable<std::str::CharIndices<'_>>| -> Result<String, String> {
            let Some((_, q)) = it.next().filter(|(_, c)| *c == '\'' || *c == '"') else {
                return Err("expected a quoted string".into());
            };
            let mut out = String::new();
            for (_, c) in it.by_ref() {
                match c {
                    c if c == q => return Ok(out),
                    '\\' => return Err("escapes are not accepted in the header".into()),
                    c => out.push(c),
                }
            }
            Err("an unterminated string".into())
        };
    if chars.next().map(|(_, c)| c) != Some('{') {
        return Err("the header is not a dictionary".into());
    }
    let mut out = Vec::new();
    loop {
        skip_ws(&mut chars);
        if chars.peek().is_some_and(|(_, c)| *c == '}') {
            chars.next();
            break;
        }
        let key = string(&mut chars)?;
        skip_ws(&mut chars);
        if chars.next().map(|(_, c)| c) != Some(':') {
            return Err(format!("no ':' after the key '{key}'"));
        }
        skip_ws(&mut chars);
        let value = match chars.peek().map(|(_, c)| *c) {
            Some('\'' | '"') => HeaderValue::Str(string(&mut chars)?),
            Some('(') => {
                chars.next();
                let mut inner = String::new();
                loop {
                    match chars.next() {
                        Some((_, ')')) => break,
                        Some((_, c)) if c.is_ascii_digit() || c == ',' || c.is_whitespace() => {
                            inner.push(c);
                        }
                        _ => {
                            return Err(format!("the value of '{key}' is not a tuple of integers"));
                        }
                    }
                }
                HeaderValue::Tuple(
                    inner
                        .split(',')
                        .map(str::trim)
                        .filter(|x| !x.is_empty())
                        .map(str::to_owned)
                        .collect(),
                )
            }
            _ => {
                let start = chars.peek().map_or(src.len(), |(i, _)| *i);
                let word: String = src[start..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphabetic())
                    .collect();
                for _ in 0..word.chars().count() {
                    chars.next();
                }
                match word.as_str() {
                    "True" => HeaderValue::Bool(true),
                    "False" => HeaderValue::Bool(false),
                    _ => {
                        return Err(format!(
                            "the value of '{key}' is not a string, bool or tuple"
                        ));
                    }
                }
            }
        };
        if out.iter().any(|(k, _)| *k == key) {
            return Err(format!("the key '{key}' appears twice"));
        }
        out.push((key, value));
        skip_ws(&mut chars);
        match chars.next().map(|(_, c)| c) {
            Some(',') => {}
            Some('}') => break,
            _ => return Err("expected ',' or '}' in the header".into()),
        }
    }
    if chars.any(|(_, c)| !c.is_whitespace()) {
        return Err("text after the header dictionary".into());
    }
    Ok(out)
}

/// Parses the header dictionary: `{'descr': '<f4', 'fortran_order': False, 'shape': (r, d), }`
/// (exactly these three keys).
fn parse_header(path: &Path, text: &str) -> Result<(usize, usize), NpyError> {
    let dict = parse_dict(text).map_err(|m| format_err(path, format!("{m}: {text:?}")))?;
    if let Some((k, _)) = dict
        .iter()
        .find(|(k, _)| !["descr", "fortran_order", "shape"].contains(&k.as_str()))
    {
        return Err(format_err(path, format!("unknown header key '{k}'")));
    }
    let get = |key: &str| dict.iter().find(|(k, _)| k == key).map(|(_, v)| v);
    match get("descr") {
        Some(HeaderValue::Str(d)) if d == "<f4" || d == "float32" => {}
        Some(HeaderValue::Str(d)) => {
            return Err(format_err(
                path,
                format!(
                    "dtype '{d}' is not little-endian float32 ('<f4'); save with .astype('<f4')"
                ),
            ));
        }
        _ => return Err(format_err(path, "header has no 'descr' string")),
    }
    match get("fortran_order") {
        Some(HeaderValue::Bool(false)) => {}
        Some(HeaderValue::Bool(true)) => {
            return Err(format_err(
                path,
                "Fortran-ordered arrays are not accepted; save a C-ordered array",
            ));
        }
        _ => return Err(format_err(path, "header has no 'fortran_order' bool")),
    }
    let Some(HeaderValue::Tuple(dims)) = get("shape") else {
        return Err(format_err(path, "header has no 'shape' tuple"));
    };
    if dims.len() != 2 {
        return Err(format_err(
            path,
            format!(
                "expected a 2-D array [rows, dim], got shape ({})",
                dims.join(", ")
            ),
        ));
    }
    let parse = |s: &str| {
        s.parse::<usize>()
            .map_err(|_| format_err(path, format!("bad dimension {s:?} in the shape")))
    };
    Ok((parse(&dims[0])?, parse(&dims[1])?))
}

/// Reads a 2-D float32 `.npy` file.
pub fn read(path: &Path) -> Result<Array2, NpyError> {
    let io = |source| NpyError::Io {
        path: path.to_owned(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let file_len = f.metadata().map_err(io)?.len();
    let mut head = [0u8; 10];
    f.read_exact(&mut head)
        .map_err(|_| format_err(path, "too short for a .npy file"))?;
    if &head[..6] != MAGIC {
        return Err(format_err(path, "not a .npy file (no \\x93NUMPY magic)"));
    }
    let major = head[6];
    let header_len = match major {
        1 => u16::from_le_bytes([head[8], head[9]]) as usize,
        2 | 3 => {
            let mut rest = [0u8; 2];
            f.read_exact(&mut rest)
                .map_err(|_| format_err(path, "truncated header length"))?;
            u32::from_le_bytes([head[8], head[9], rest[0], rest[1]]) as usize
        }
        v => {
            return Err(format_err(
                path,
                format!(".npy format version {v} is not supported"),
            ));
        }
    };
    let prefix = if major == 1 { 10 } else { 12 };
    if header_len > MAX_HEADER || (prefix + header_len) as u64 > file_len {
        return Err(format_err(
            path,
            format!("implausible header length {header_len}"),
        ));
    }
    let mut header = vec![0u8; header_len];
    f.read_exact(&mut header)
        .map_err(|_| format_err(path, "truncated header"))?;
    let text =
        std::str::from_utf8(&header).map_err(|_| format_err(path, "the header is not text"))?;
    let (rows, dim) = parse_header(path, text)?;
    let overflow = || format_err(path, format!("shape ({rows}, {dim}) overflows"));
    let values = rows.checked_mul(dim).ok_or_else(overflow)?;
    let payload = (values as u64).checked_mul(4).ok_or_else(overflow)?;
    let expected = ((prefix + header_len) as u64)
        .checked_add(payload)
        .ok_or_else(overflow)?;
    if expected != file_len {
        return Err(format_err(
            path,
            format!(
                "shape ({rows}, {dim}) needs {payload} payload bytes but the file holds {}",
                file_len.saturating_sub((prefix + header_len) as u64)
            ),
        ));
    }
    let mut bytes = vec![0u8; 4 * values];
    f.read_exact(&mut bytes).map_err(io)?;
    let data = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(Array2 { rows, dim, data })
}

/// Writes `a` as a version 1.0 `.npy` file, atomically.
pub fn write(path: &Path, a: &Array2) -> Result<(), NpyError> {
    if a.data.len() != a.rows * a.dim {
        return Err(format_err(
            path,
            format!("{} values for shape ({}, {})", a.data.len(), a.rows, a.dim),
        ));
    }
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}), }}",
        a.rows, a.dim
    );
    // Pad with spaces so that the payload starts at a multiple of 64 bytes, ending in '\n'.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    loci_core::io::write_atomically(path, |w| {
        w.write_all(MAGIC)?;
        w.write_all(&[1, 0])?;
        w.write_all(&(header.len() as u16).to_le_bytes())?;
        w.write_all(header.as_bytes())?;
        for v in &a.data {
            w.write_all(&v.to_le_bytes())?;
        }
        Ok(())
    })
    .map_err(|source| NpyError::Io {
        path: path.to_owned(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_the_header_numpy_writes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let a = Array2 {
            rows: 3,
            dim: 2,
            data: vec![1.0, -2.5, 3.0, 0.0, f32::MIN_POSITIVE, 7.25],
        };
        write(&p, &a).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!((bytes.len() - 24) % 64, 0, "payload aligned to 64 bytes");
        assert_eq!(read(&p).unwrap(), a);
        // The header NumPy itself writes (numpy 1.26, np.save of a (2, 3) float32 array).
        let mut np = Vec::new();
        np.extend_from_slice(b"\x93NUMPY\x01\x00\x76\x00");
        let mut h = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }".to_owned();
        h.push_str(&" ".repeat(118 - h.len() - 1));
        h.push('\n');
        np.extend_from_slice(h.as_bytes());
        for v in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0] {
            np.extend_from_slice(&v.to_le_bytes());
        }
        std::fs::write(&p, &np).unwrap();
        let r = read(&p).unwrap();
        assert_eq!((r.rows, r.dim), (2, 3));
        assert_eq!(r.data[5], 6.0);
    }

    #[test]
    fn bad_files_are_named_and_nothing_oversized_is_allocated() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.npy");
        let with_header = |h: &str, payload: usize| {
            let mut v = b"\x93NUMPY\x01\x00".to_vec();
            v.extend_from_slice(&(h.len() as u16).to_le_bytes());
            v.extend_from_slice(h.as_bytes());
            v.extend(std::iter::repeat_n(0u8, payload));
            v
        };
        let cases: [(Vec<u8>, &str); 9] = [
            (
                b"PK\x03\x04 a zip archive, not numpy".to_vec(),
                "not a .npy file",
            ),
            (
                with_header(
                    "{'descr': '<f8', 'fortran_order': False, 'shape': (1, 1), }\n",
                    8,
                ),
                "not little-endian float32",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': True, 'shape': (1, 1), }\n",
                    4,
                ),
                "Fortran",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (4,), }\n",
                    16,
                ),
                "2-D",
            ),
            // A shape that claims terabytes: refused from the file size, not allocated.
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000, 1000), }\n",
                    16,
                ),
                "needs 4000000000000 payload bytes but the file holds 16",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999, 2), }\n",
                    0,
                ),
                "bad dimension",
            ),
            // Issue 28: a key's name inside another value is text, not the key.
            (
                with_header(
                    "{'x': \"'descr': '<f4', \", 'descr': '|u1', 'fortran_order': False, 'shape': (1, 1), }\n",
                    4,
                ),
                "unknown header key 'x'",
            ),
            (
                with_header(
                    "{'descr': '|u1', 'fortran_order': False, 'shape': (1, 1), 'x': \"'descr': '<f4'\"}\n",
                    4,
                ),
                "unknown header key 'x'",
            ),
            // rows × dim fits, × 4 bytes does not.
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (4611686018427387904, 2), }\n",
                    0,
                ),
                "overflows",
            ),
        ];
        for (bytes, needle) in cases {
            std::fs::write(&p, &bytes).unwrap();
            let e = read(&p).unwrap_err().to_string();
            assert!(e.contains("bad.npy") && e.contains(needle), "{e}");
        }
        let e = read(&dir.path().join("missing.npy"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.npy"), "{e}");
    }
}
