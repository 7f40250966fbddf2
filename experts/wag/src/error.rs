//! The WAG crate's errors: the expert's, the embeddings', a picture's.

use std::path::PathBuf;

/// Errors of the WAG expert's inputs.
#[derive(Debug, thiserror::Error)]
pub enum WagError {
    /// An embedding file.
    #[error(transparent)]
    Npy(#[from] crate::npy::NpyError),
    /// Overhead imagery.
    #[error(transparent)]
    Imagery(#[from] loci_imagery::ImageryError),
    /// An ONNX encoder.
    #[error(transparent)]
    Encoder(#[from] crate::encoder::EncoderError),
    /// Imagery that does not cover the patches.
    #[error("{0}")]
    Coverage(String),
    /// Embeddings that cannot be used.
    #[error("{}: {message}", path.display())]
    Bad {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Embeddings or a query that cannot be used, naming the row or the shapes.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EmbeddingsError {
    /// A zero dimension.
    #[error("embeddings have dimension 0")]
    ZeroDimension,
    /// A buffer whose length is not rows × dim.
    #[error("{values} values for {rows} rows of dimension {dim}")]
    Length {
        /// Values given.
        values: usize,
        /// Rows.
        rows: usize,
        /// Dimension.
        dim: usize,
    },
    /// A row with a non-finite value (and not all NaN: a missing row).
    #[error("row {row} has a non-finite value at column {column}")]
    NonFinite {
        /// The row.
        row: usize,
        /// The column.
        column: usize,
    },
    /// An all-zero row.
    #[error("row {row} is all zeros (no direction to compare)")]
    ZeroRow {
        /// The row.
        row: usize,
    },
    /// A query of another dimension than the patch embeddings.
    #[error("the panorama embedding has dimension {query}, the patch embeddings {dim}")]
    QueryDimension {
        /// The query's dimension.
        query: usize,
        /// The embeddings' dimension.
        dim: usize,
    },
    /// An output buffer of another length than the rows.
    #[error("output has {out} entries for {rows} patches")]
    OutputLength {
        /// The buffer's length.
        out: usize,
        /// The rows.
        rows: usize,
    },
}

/// A picture that cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct PictureError {
    /// The file.
    pub path: PathBuf,
    /// What failed (opening, the format, decoding within the limits).
    pub message: String,
}
