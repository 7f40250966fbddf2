//! The registry's error: what went wrong, with the component, option or file it concerns.

/// Any error of a component crate, kept as the source of a [`RegistryError`].
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Errors resolving, checking or building components. Messages name the component (kind and
/// name), the option's key path (`experts[1].options.threshold`) or the file at fault; the
/// cause stays reachable through [`std::error::Error::source`].
#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    /// A configuration the registry refuses: an unknown name (the known ones are listed), a
    /// bad option, a clash of names, a required input that is missing.
    #[error("{message}")]
    Invalid {
        /// What is wrong and where.
        message: String,
    },
    /// An option value that breaks its rule.
    #[error(transparent)]
    Value(#[from] loci_core::ValueError),
    /// A failure while doing `context` (building a component, reading a file).
    #[error("{context}")]
    Context {
        /// What was being done.
        context: String,
        /// Why it failed.
        #[source]
        source: BoxError,
    },
    /// An allocation larger than this process may make.
    #[error(transparent)]
    Memory(#[from] loci_core::memory::MemoryError),
    /// A plugin library could not be loaded or configured.
    #[error(transparent)]
    Plugin(#[from] loci_plugin_host::PluginError),
    /// A component crate's own error.
    #[error(transparent)]
    Component(BoxError),
}

impl RegistryError {
    /// The message with every cause after it, `": "`-separated (what `{:#}` of an
    /// `anyhow::Error` prints), for messages that embed another error.
    pub fn chain(&self) -> String {
        loci_core::error::chain(self)
    }
}

/// `RegistryError::Invalid` from a format string.
macro_rules! invalid {
    ($($arg:tt)*) => {
        $crate::error::RegistryError::Invalid { message: format!($($arg)*) }
    };
}
pub(crate) use invalid;

/// Returns early with [`invalid!`].
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::invalid!($($arg)*).into())
    };
}
pub(crate) use bail;

/// What was being done when an error happened (the registry's `with_context`).
pub trait Context<T> {
    /// Wraps the error with `context`.
    fn context(self, context: impl Into<String>) -> Result<T, RegistryError>;
    /// Wraps the error with the context `f` makes (only on error).
    fn with_context<S: Into<String>>(self, f: impl FnOnce() -> S) -> Result<T, RegistryError>;
}

impl<T, E: Into<BoxError>> Context<T> for Result<T, E> {
    fn context(self, context: impl Into<String>) -> Result<T, RegistryError> {
        self.map_err(|e| RegistryError::Context {
            context: context.into(),
            source: e.into(),
        })
    }

    fn with_context<S: Into<String>>(self, f: impl FnOnce() -> S) -> Result<T, RegistryError> {
        self.map_err(|e| RegistryError::Context {
            context: f().into(),
            source: e.into(),
        })
    }
}

/// Implements `From<E> for Target` as `Target::Variant(Box::new(e))` for each listed error
/// type: the component-crate errors that code passes on with `?`, kept as the source. One
/// definition for the errors of `loci-registry`, `loci-run` and `loci-bench`.
#[macro_export]
macro_rules! boxed_errors {
    ($target:ident :: $variant:ident; $($t:ty),* $(,)?) => {
        $(impl From<$t> for $target {
            fn from(e: $t) -> $target {
                $target::$variant(Box::new(e))
            }
        })*
    };
}

crate::boxed_errors!(
    RegistryError::Component;
    std::io::Error,
    serde_json::Error,
    loci_config::ConfigError,
    loci_core::ComponentError,
    loci_core::FilterError,
    loci_core::GridError,
    loci_core::MapFileError,
    loci_osm::OsmError,
    loci_eval::EvalError,
    loci_expert_wag::WagError,
    loci_expert_wag::encoder::EncoderError,
    loci_extractor_ocr::OcrError,
    loci_encoder_minilm::MiniLmError,
    loci_matcher_learned::model::ModelError,
    loci_matcher_learned::encoder::EncoderError,
    loci_matcher_learned::saved::SavedModelError,
);

/// The registry's result.
pub type Result<T, E = RegistryError> = std::result::Result<T, E>;
