//! # loci-plugin
//!
//! The plugin SDK of LOCI-rs: experts, extractors, matchers and filters built as shared
//! libraries (`cdylib`) and loaded at run time. Plugin authors depend on this crate alone; it
//! does not link `libloading` — the loader is `loci-plugin-host`, which only the `loci`
//! binary links.
//!
//! Key design decision: **one small versioned C ABI, data as JSON or flat `f32` buffers.**
//! A plugin exports three symbols ([`abi`]); the host calls `loci_plugin_abi_version` first
//! and refuses another major version before touching anything else. Structured inputs cross
//! as JSON in the formats of [`wire`], so the ABI does not change when a Rust struct gains a
//! field; the bulk data (likelihoods, scores) crosses as buffers owned by the host. A plugin
//! author writes an ordinary Rust implementation of the core trait plus [`sdk::Configure`]
//! and exports it with one macro ([`export_expert!`] and friends); every exported entry point
//! catches panics and returns them as errors. The host (`loci-plugin-host`) wraps instances in
//! types that implement the core traits, so the framework uses a plugin exactly like a built-in.
//!
//! Errors: the plugin-facing functions (`Configure::configure`, the [`PluginConfig`] helpers,
//! [`sdk::guard`]) speak `Result<_, String>` on purpose — an error crosses the ABI as its
//! message, and a plugin author should not need this crate's types to report one. Everything
//! on the host's side is typed (`loci_plugin_host::PluginError`).

pub mod abi;
pub mod sdk;
pub mod wire;

pub use sdk::Configure;
pub use wire::{PluginConfig, PluginContext};

/// The options schema of a plugin whose options are the type `T` (serde with
/// `#[serde(default, deny_unknown_fields)]`, a `Default` and a doc comment per field, and
/// `#[derive(schemars::JsonSchema)]`): each field's default and doc line, in the shape
/// [`Configure::options_schema`] returns. Use it so the schema cannot drift from the type
/// `configure` parses:
/// `fn options_schema() -> Result<String, String> { loci_plugin::options_schema::<MyOptions>() }`.
///
/// # Errors
/// `T` is not a struct of named fields.
pub fn options_schema<T: schemars::JsonSchema + Default + serde::Serialize>()
-> Result<String, String> {
    loci_config::plugin_schema::<T>().map_err(|e| e.to_string())
}
