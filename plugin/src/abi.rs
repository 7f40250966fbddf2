//! The C ABI: `repr(C)` data, one function table, three exported symbols and an optional
//! fourth (the options schema, ABI 1.1).
//!
//! A plugin library exports
//! - `loci_plugin_abi_version() -> u32` — [`ABI_VERSION`] (`major << 16 | minor`), the first
//!   and only call a host makes before it has checked compatibility;
//! - `loci_plugin_info() -> PluginInfo` — kind, name, version, description;
//! - `unsafe loci_plugin_create(config: LociStr, handle: *mut *mut c_void, table: *mut *const
//!   VTable) -> Status` — configures one instance from a JSON [`crate::PluginConfig`];
//! - optionally (ABI 1.1) `loci_plugin_options_schema() -> LociStr` — the options the plugin
//!   accepts with their defaults, a static JSON object (see `sdk::Configure::OPTIONS_SCHEMA`);
//! - optionally (ABI 1.2) `loci_plugin_manifest() -> LociStr` — what the plugin declares about
//!   itself, a static JSON object `{"simulator": bool}` (see `sdk::Configure::SIMULATOR`). A
//!   plugin without it, or with `"simulator": false`, is not a simulator and never receives
//!   ground truth (the true pose) in the panoramas it is handed.
//!
//! Evolution within a major version is append-only: new entry points go at the end of
//! [`VTable`], whose first field is its size, so a host reads only the entries the plugin
//! has. Strings and buffers crossing the boundary are UTF-8 byte ranges; a buffer a plugin
//! returns ([`LociBuf`]) is freed by the plugin's own `free_buf`. Every entry point is
//! wrapped so that a panic becomes a [`Status`] with code [`STATUS_PANIC`] and never
//! unwinds into the host.
//!
//! Structured inputs (an observation, a panorama, annotations, map bundles) cross as JSON
//! (the formats of [`crate::wire`]); bulk numbers (patch log-likelihoods, cell
//! log-likelihoods, scores) cross as `f32` buffers owned by the host.

use std::ffi::c_void;

/// Major version: a host refuses any other.
pub const ABI_MAJOR: u32 = 1;
/// Minor version: a host accepts plugins of its major version with any minor version; it
/// reads only the [`VTable`] entries the table's `size` covers.
pub const ABI_MINOR: u32 = 2;
/// `major << 16 | minor`.
pub const ABI_VERSION: u32 = (ABI_MAJOR << 16) | ABI_MINOR;

/// The call succeeded.
pub const STATUS_OK: i32 = 0;
/// The call failed; the message says why.
pub const STATUS_ERROR: i32 = 1;
/// The plugin panicked; the message carries the panic payload.
pub const STATUS_PANIC: i32 = 2;

/// Symbol names.
pub const SYMBOL_ABI_VERSION: &[u8] = b"loci_plugin_abi_version";
/// See the module docs.
pub const SYMBOL_INFO: &[u8] = b"loci_plugin_info";
/// See the module docs.
pub const SYMBOL_CREATE: &[u8] = b"loci_plugin_create";
/// Optional symbol (ABI 1.1): the plugin's options schema.
pub const SYMBOL_OPTIONS_SCHEMA: &[u8] = b"loci_plugin_options_schema";
/// Optional symbol (ABI 1.2): the plugin's manifest (`{"simulator": bool}`).
pub const SYMBOL_MANIFEST: &[u8] = b"loci_plugin_manifest";

/// A borrowed UTF-8 string or byte range.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LociStr {
    /// First byte (may dangle when `len` is 0).
    pub ptr: *const u8,
    /// Length in bytes.
    pub len: usize,
}

/// A byte buffer allocated by the plugin; the receiver hands it back to `free_buf`.
#[repr(C)]
#[derive(Debug)]
pub struct LociBuf {
    /// First byte (null for an empty buffer).
    pub ptr: *mut u8,
    /// Length in bytes.
    pub len: usize,
    /// Capacity in bytes (for the plugin's deallocation).
    pub cap: usize,
}

/// The result of a call.
#[repr(C)]
#[derive(Debug)]
pub struct Status {
    /// [`STATUS_OK`], [`STATUS_ERROR`] or [`STATUS_PANIC`].
    pub code: i32,
    /// The error message (empty when `code` is [`STATUS_OK`]).
    pub message: LociBuf,
}

/// What a plugin provides.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// An observation model over patches (`loci_core::Expert`).
    Expert = 1,
    /// Landmark annotations from a panorama (`loci_core::Extractor`).
    Extractor = 2,
    /// Annotation × bundle scores (`loci_core::Matcher`).
    Matcher = 3,
    /// A recursive Bayes filter (`loci_core::Filter`).
    Filter = 4,
}

impl Kind {
    /// From the wire value.
    pub fn from_u32(v: u32) -> Option<Kind> {
        match v {
            1 => Some(Kind::Expert),
            2 => Some(Kind::Extractor),
            3 => Some(Kind::Matcher),
            4 => Some(Kind::Filter),
            _ => None,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Expert => "expert",
            Kind::Extractor => "extractor",
            Kind::Matcher => "matcher",
            Kind::Filter => "filter",
        }
    }
}

/// What `loci_plugin_info` returns. The strings are static in the plugin.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct PluginInfo {
    /// [`ABI_VERSION`] the plugin was built against.
    pub abi_version: u32,
    /// A [`Kind`] value.
    pub kind: u32,
    /// Registry name, e.g. `"road-prior"`.
    pub name: LociStr,
    /// The plugin's own version, e.g. `"0.1.0"`.
    pub version: LociStr,
    /// One line for `loci plugin info`.
    pub description: LociStr,
}

/// An opaque instance.
pub type Handle = *mut c_void;

/// The function table of an instance. Entries of other kinds are `None`. Every entry is
/// `unsafe`: the caller passes the instance's own handle and pointers valid for the stated
/// lengths for the duration of the call.
#[repr(C)]
pub struct VTable {
    /// `size_of::<VTable>()` as built by the plugin (append-only evolution).
    pub size: usize,
    /// Drops the instance.
    pub destroy: unsafe extern "C" fn(Handle),
    /// Frees a buffer the plugin returned.
    pub free_buf: unsafe extern "C" fn(LociBuf),
    /// One-line description of the configured instance (e.g. `"msm(tag-similarity)"`).
    pub describe: unsafe extern "C" fn(Handle) -> LociBuf,
    /// Expert: number of patches.
    pub expert_patches: Option<unsafe extern "C" fn(Handle) -> u64>,
    /// Expert: writes `len` patch log-likelihoods for the observation (JSON
    /// [`crate::wire::WireObservation`]); `*informative` is set to 1 or 0.
    pub expert_log_likelihood:
        Option<unsafe extern "C" fn(Handle, LociStr, *mut f32, usize, *mut u8) -> Status>,
    /// Extractor: annotations (JSON list of [`crate::wire::WireAnnotation`]) for a panorama
    /// (JSON [`crate::wire::WirePanorama`]).
    pub extractor_extract: Option<unsafe extern "C" fn(Handle, LociStr, *mut LociBuf) -> Status>,
    /// Matcher: the map bundles later calls score against (JSON list of tag objects).
    pub matcher_set_bundles: Option<unsafe extern "C" fn(Handle, LociStr) -> Status>,
    /// Matcher: scores (`annotations × bundles`, row-major) of the annotations (JSON list
    /// of tag objects) at or above the threshold (exact), others may be 0.
    pub matcher_score:
        Option<unsafe extern "C" fn(Handle, LociStr, f32, *mut f32, usize) -> Status>,
    /// Filter: motion update by (east, north) metres.
    pub filter_predict: Option<unsafe extern "C" fn(Handle, f64, f64) -> Status>,
    /// Filter: observation update with `len` cell log-likelihoods.
    pub filter_update: Option<unsafe extern "C" fn(Handle, *const f32, usize) -> Status>,
    /// Filter: mean east, mean north, mode east, mode north (metres) into `out[0..4]`.
    pub filter_estimate: Option<unsafe extern "C" fn(Handle, *mut f64) -> Status>,
    /// Filter: probability mass within `radius` metres of (east, north).
    pub filter_mass_within: Option<unsafe extern "C" fn(Handle, f64, f64, f64) -> f64>,
}
