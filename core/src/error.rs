//! Error types of the core crate. Every variant names the file, line, element or parameter
//! it is about.

use std::path::PathBuf;

/// Errors reading or writing `.lmap` files.
#[derive(Debug, thiserror::Error)]
pub enum MapFileError {
    /// The operating system refused a read or write.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file does not start with the `.lmap` magic bytes.
    #[error("{}: not a LOCI-rs map file (missing LOCIMAP header); build one with `loci map build`", path.display())]
    NotAMap {
        /// The file.
        path: PathBuf,
    },
    /// The file has a format version this build cannot read.
    #[error("{}: map format version {found} is not supported (this build reads version {supported}); rebuild the map with `loci map build`", path.display())]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// Version found in the header.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// The payload is shorter or longer than the header says.
    #[error("{}: file is truncated or padded: header announces {expected} payload bytes, found {found}", path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Length announced by the header.
        expected: u64,
        /// Length present.
        found: u64,
    },
    /// The payload's CRC-32 does not match the one in the header: the file was damaged.
    #[error("{}: checksum mismatch (header says {stored:08x}, payload has {actual:08x}): the file is damaged; rebuild it with `loci map build`", path.display())]
    Checksum {
        /// The file.
        path: PathBuf,
        /// CRC-32 stored in the header.
        stored: u32,
        /// CRC-32 of the payload as read.
        actual: u32,
    },
    /// The payload could not be decoded or breaks an invariant.
    #[error("{}: corrupt map payload: {message}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The map could not be encoded.
    #[error("{}: cannot encode map: {message}", path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

impl MapFileError {
    /// The same error about `file` (decoding from bytes leaves the path empty).
    pub fn at(self, file: &std::path::Path) -> MapFileError {
        let mut e = self;
        match &mut e {
            MapFileError::Io { path, .. }
            | MapFileError::NotAMap { path }
            | MapFileError::UnsupportedVersion { path, .. }
            | MapFileError::Truncated { path, .. }
            | MapFileError::Checksum { path, .. }
            | MapFileError::Decode { path, .. }
            | MapFileError::Encode { path, .. } => *path = file.to_owned(),
        }
        e
    }
}

/// Errors building grids and mappings.
#[derive(Debug, thiserror::Error)]
pub enum GridError {
    /// A size parameter is not a positive finite number.
    #[error("`{name}` must be a positive finite number, got {value}")]
    BadParameter {
        /// Parameter name (with its unit suffix).
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// The extent has zero width or height.
    #[error("the map extent is empty (zero width or height)")]
    EmptyExtent,
    /// No patch centre was given.
    #[error("no patch centres given")]
    NoPatches,
    /// A cell or patch larger than the whole extent (the grid would be one element, far
    /// from most of the map).
    #[error("`{what}` = {} m is larger than the map's whole extent ({width_m:.0} m × {height_m:.0} m): the grid would be a single element; choose at most {} m", crate::error::number(*.size_m), crate::error::number(width_m.max(*height_m)))]
    LargerThanExtent {
        /// The parameter (`cell_size_m`, `patch_side_m`, `patch_stride_m`).
        what: &'static str,
        /// Its value, metres.
        size_m: f64,
        /// Extent width, metres.
        width_m: f64,
        /// Extent height, metres.
        height_m: f64,
    },
    /// The grid would have more elements than [`crate::grid::MAX_GRID_ELEMENTS`].
    #[error(
        "{what} of {size_m} m over a {width_m:.0} m × {height_m:.0} m extent would be {count:.3e} {elements}, more than the {limit} this build allows (about {bytes_gb:.3e} GB for the {elements} alone); choose a larger {what}"
    )]
    TooLarge {
        /// The parameter (`cell_size_m`, `patch_stride_m`).
        what: &'static str,
        /// Its value, metres.
        size_m: f64,
        /// Extent width, metres.
        width_m: f64,
        /// Extent height, metres.
        height_m: f64,
        /// Elements it would make.
        count: f64,
        /// What they are (`cells`, `patches`).
        elements: &'static str,
        /// The limit.
        limit: usize,
        /// The memory of the elements, GB.
        bytes_gb: f64,
    },
    /// A buffer has the wrong length.
    #[error("{what} has length {found}, expected {expected}")]
    LengthMismatch {
        /// Which buffer.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        found: usize,
    },
    /// A patch-centre file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line of a patch-centre file is neither a VIGOR name nor `lat,lon`.
    #[error("{}:{line}: expected `satellite_<lat>_<lon>.png` or `lat,lon`, got {text:?}", path.display())]
    BadCentreLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The offending text (first 80 characters).
        text: String,
    },
}

/// Errors of the [`crate::Filter`] trait.
#[derive(Debug, thiserror::Error)]
pub enum FilterError {
    /// A likelihood buffer does not match the grid.
    #[error("likelihood has {found} cells but the filter grid has {expected}")]
    LengthMismatch {
        /// Cells in the grid.
        expected: usize,
        /// Cells given.
        found: usize,
    },
    /// A likelihood value is NaN or +∞.
    #[error(
        "likelihood of cell {cell} (row {row}, col {col}) is {value}; log-likelihoods must be finite or -inf"
    )]
    InvalidLikelihood {
        /// Flat cell index.
        cell: usize,
        /// Row of the cell.
        row: usize,
        /// Column of the cell.
        col: usize,
        /// The value.
        value: f32,
    },
    /// The update left no cell with non-zero probability.
    #[error(
        "the update left every cell at probability zero: the likelihood is -inf wherever the belief has mass (observation from `{source_name}`)"
    )]
    Collapsed {
        /// What produced the likelihood.
        source_name: String,
    },
    /// The motion step moved all probability mass off the grid.
    #[error("the motion step by ({dx_m:.1}, {dy_m:.1}) m moved all probability mass off the grid")]
    MassLeftGrid {
        /// Odometry east, metres.
        dx_m: f64,
        /// Odometry north, metres.
        dy_m: f64,
    },
    /// A filter implemented elsewhere (a plugin) failed.
    #[error(transparent)]
    Component(#[from] ComponentError),
    /// A parameter is out of range.
    #[error("`{name}` = {} is out of range: {why}", crate::error::number(*.value))]
    BadParameter {
        /// Parameter name.
        name: &'static str,
        /// The value.
        value: f64,
        /// The rule it breaks.
        why: &'static str,
    },
}

/// A value that breaks a rule — an option, a name, a parameter — with what it is, so the
/// message names it. Shared by the component crates for their option checks and parsers.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ValueError {
    /// A name that is not one of the known ones.
    #[error("unknown {what} `{got}`; known: {known}")]
    UnknownName {
        /// What kind of name (`description style`, `storage`, `backend`).
        what: &'static str,
        /// The name given.
        got: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// A value outside its range.
    #[error("{what} = {value}: {rule}")]
    OutOfRange {
        /// The option or field.
        what: String,
        /// The value given.
        value: String,
        /// The rule it breaks (`not a probability`, `must be > 0`).
        rule: String,
    },
    /// Text that does not parse as the expected form.
    #[error("`{text}` is not {expected}")]
    Unparsable {
        /// The text given.
        text: String,
        /// The form expected, with examples.
        expected: String,
    },
    /// Something that must not be empty.
    #[error("{what} is empty")]
    Empty {
        /// What.
        what: String,
    },
}

impl ValueError {
    /// `what = value rule`.
    pub fn out_of_range(
        what: impl Into<String>,
        value: impl ToString,
        rule: impl Into<String>,
    ) -> Self {
        ValueError::OutOfRange {
            what: what.into(),
            value: short_number_text(&value.to_string()),
            rule: rule.into(),
        }
    }
}

/// `text` as given, unless it is a long number (over 20 characters), which is shown as
/// [`number`] writes it.
fn short_number_text(text: &str) -> String {
    match text.parse::<f64>() {
        Ok(v) if text.len() > 20 => number(v),
        _ => text.to_owned(),
    }
}

/// An error raised by an [`crate::Extractor`], [`crate::Matcher`] or [`crate::Expert`]
/// implementation. It always names the component.
#[derive(Debug, thiserror::Error)]
#[error("{component}: {message}")]
pub struct ComponentError {
    /// Registry name of the component.
    pub component: String,
    /// What went wrong, with the input it concerns.
    pub message: String,
}

impl ComponentError {
    /// An error of `component` with `message`.
    pub fn new(component: impl Into<String>, message: impl Into<String>) -> Self {
        ComponentError {
            component: component.into(),
            message: message.into(),
        }
    }
}

/// `e`'s message with every cause after it, `": "`-separated (what `{:#}` of an
/// `anyhow::Error` prints), for messages that embed another error.
pub fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

/// A number for a message: as written for ordinary magnitudes (rounded to 4 decimals when
/// the shortest form is long), in scientific notation with at most 5 significant digits for
/// very large or very small ones (so that 1e300 is not printed with 300 digits).
pub fn number(v: f64) -> String {
    let a = v.abs();
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_owned()
        } else {
            s
        }
    };
    if a == 0.0 || !a.is_finite() {
        format!("{v}")
    } else if (1e-4..1e7).contains(&a) {
        let s = format!("{v}");
        if s.len() <= 12 {
            s
        } else {
            trim(format!("{v:.4}"))
        }
    } else {
        let s = format!("{v:.4e}");
        match s.split_once('e') {
            Some((m, e)) => format!("{}e{e}", trim(m.to_owned())),
            None => s,
        }
    }
}

#[cfg(test)]
mod number_tests {
    use super::*;

    #[test]
    fn numbers_in_messages_are_short() {
        assert_eq!(number(1e300), "1e300");
        assert_eq!(number(-2.5e-300), "-2.5e-300");
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number(f64::NEG_INFINITY), "-inf");
        assert_eq!(number(30.0), "30");
        assert_eq!(number(0.25), "0.25");
        let e = ValueError::out_of_range("timeout_s", 1e300, "must be at most 3600");
        assert_eq!(e.to_string(), "timeout_s = 1e300: must be at most 3600");
        let e = ValueError::out_of_range("max_in_flight", u64::MAX, "must be at most 256");
        assert_eq!(
            e.to_string(),
            "max_in_flight = 18446744073709551615: must be at most 256"
        );
    }
}
