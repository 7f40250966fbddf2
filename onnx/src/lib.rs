//! # loci-onnx
//!
//! ONNX Runtime allows one environment per process, and `ort`'s `load-dynamic` loads the
//! runtime library once. Every crate that runs an ONNX model gets its environment here, so
//! that a process may use several models (a MiniLM matcher and a WAG image encoder in one
//! run) without the second failing with "only one environment is allowed per process".
//!
//! Key design decision: the runtime library is named by path (the one `models/fetch.sh`
//! fetches from PyPI's `onnxruntime` wheel); nothing is downloaded at build or run time. The
//! first caller's path wins; later callers get the same environment whatever path they name.

pub use ort;

use std::path::Path;
use std::sync::OnceLock;

/// The process's ONNX Runtime environment, created on first use from the runtime library at
/// `runtime` (`libonnxruntime.so`, ≥ 1.31). Errors carry ONNX Runtime's message (a missing or
/// too old library).
pub fn environment(runtime: &Path) -> Result<ort::environment::Environment, OnnxError> {
    static ENV: OnceLock<Result<ort::environment::Environment, OnnxError>> = OnceLock::new();
    let fail = |message: String| OnnxError::Runtime {
        runtime: runtime.to_owned(),
        message,
    };
    ENV.get_or_init(|| {
        ort::init_from(runtime)
            .map_err(|e| fail(e.to_string()))?
            .with_name("loci")
            .build()
            .map_err(|e| fail(e.to_string()))
    })
    .clone()
}

/// The ONNX Runtime library could not be loaded or its environment built.
#[derive(Clone, Debug, thiserror::Error)]
pub enum OnnxError {
    /// Loading `runtime` or building the environment failed (a missing or too old library).
    #[error("{}: {message}", runtime.display())]
    Runtime {
        /// The runtime library the first caller named.
        runtime: std::path::PathBuf,
        /// ONNX Runtime's message.
        message: String,
    },
}
