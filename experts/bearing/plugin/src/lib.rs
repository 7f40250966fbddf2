//! # loci-plugin-bearing
//!
//! The far-field expert built as a plugin: `loci run --observations plugins --expert-plugin
//! target/…/libloci_plugin_bearing.so [--expert-plugin-options '{"kappa": 30}']`. Its options
//! default to the built-in `bearing`'s (the learned matcher with the shipped model); they and
//! their parsing live with the expert (`loci_expert_bearing::plugin`). This crate only exports
//! it, so that the symbols exist in the shared library and nowhere else.

loci_plugin::export_expert!(
    loci_expert_bearing::BearingExpert,
    "bearing",
    env!("CARGO_PKG_VERSION"),
    "far-field expert: far annotations seen at a bearing, a von Mises mixture over matched far-visible landmarks within each class's range (docs/far-field.md)"
);
