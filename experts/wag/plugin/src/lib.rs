//! # loci-plugin-wag
//!
//! The WAG image expert built as a plugin: `loci run --observations plugins --expert-plugin
//! target/…/libloci_plugin_wag.so --expert-plugin-options '{"patch_embeddings": …}'`. The
//! options and their parsing live with the expert (`loci_expert_wag::plugin`); this crate only
//! exports it, so that the symbols exist in the shared library and nowhere else.

loci_plugin::export_expert!(
    loci_expert_wag::WagExpert,
    "wag",
    env!("CARGO_PKG_VERSION"),
    "WAG image expert: panorama vs overhead-patch embeddings, cosine similarity, eq. 6"
);
