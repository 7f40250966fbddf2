//! # loci-plugin-msm
//!
//! The MSM expert built as a plugin: `loci run --observations plugins --expert-plugin
//! target/…/libloci_plugin_msm.so [--expert-plugin-options '{"matcher": "tag-similarity"}']`.
//! Its options default to the built-in `msm`'s (the learned matcher with the shipped model);
//! they and their parsing live with the expert (`loci_expert_msm::plugin`). This crate only
//! exports it, so that the symbols exist in the shared library and nowhere else (the
//! framework links the expert's rlib without them).

loci_plugin::export_expert!(
    loci_expert_msm::MsmExpert,
    "msm",
    env!("CARGO_PKG_VERSION"),
    "MSM expert: matcher scores → per-patch Hungarian assignment with dummies, uniqueness weights, Gaussian likelihood (eq. 5)"
);
