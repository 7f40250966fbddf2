//! The run's error.

pub use loci_registry::error::Context;
use loci_registry::error::{BoxError, RegistryError};

/// Errors preparing, running or writing a run. Messages name the configuration key, the
/// file or the component at fault; causes stay reachable through
/// [`std::error::Error::source`].
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Resolving or building a component, or a refused configuration (with what was being
    /// done, as [`RegistryError::Context`]).
    #[error(transparent)]
    Registry(#[from] RegistryError),
    /// The run loop or its metrics files.
    #[error(transparent)]
    Eval(#[from] loci_eval::EvalError),
    /// The Rerun recording.
    #[error(transparent)]
    Rerun(#[from] loci_rerun::RerunLogError),
    /// Another component crate's error.
    #[error(transparent)]
    Component(BoxError),
}

/// A refused configuration, with what is wrong and where.
pub(crate) fn invalid(message: String) -> RunError {
    RunError::Registry(RegistryError::Invalid { message })
}

loci_registry::boxed_errors!(
    RunError::Component;
    std::io::Error,
    loci_core::MapFileError,
    loci_core::GridError,
    loci_core::FilterError,
    loci_core::ComponentError,
    loci_core::io::OutputDirError,
    loci_lua::LuaConfigError,
    loci_extractor_vlm::batch::BatchError,
);
