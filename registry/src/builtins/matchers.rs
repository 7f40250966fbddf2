//! The built-in matchers: learned, tag-similarity and coarse — their options, flags and
//! constructors.

use super::plugin_ref::{MatcherKind, register_plugin_ref};
use super::{NoOptions, names};
use crate::error::Result;
use crate::{BuildContext, Built, ComponentOptions, Registry, Spec};
use loci_matcher_baseline::{CoarseClassMatcher, TagSimilarityMatcher};
use loci_matcher_learned::saved::{LearnedMatcher, MapCacheStatus};
use loci_plugin::abi::Kind;
use std::sync::Arc;

/// Registers every built-in matcher.
pub(super) fn register(r: &mut Registry) {
    learned(r);
    tag_similarity(r);
    coarse(r);
    plugin_ref(r);
}

/// The learned matcher.
fn learned(r: &mut Registry) {
    r.register::<LearnedOptions, _>(
        Spec {
            kind: Kind::Matcher,
            name: loci_config::DEFAULT_MATCHER,
            summary: "the learned correspondence classifier (default: the shipped Helsinki model)",
            needs_annotations: false,
            simulator: false,
        },
        |o, ctx| Ok(Built::Matcher(learned_matcher(&o, ctx)?)),
    );
}

/// The tag-similarity matcher.
fn tag_similarity(r: &mut Registry) {
    r.register::<NoOptions, _>(
        Spec {
            kind: Kind::Matcher,
            name: names::TAG_SIMILARITY,
            summary: "names, categories and house numbers (instance-level semantics)",
            needs_annotations: false,
            simulator: false,
        },
        |_, _| Ok(Built::Matcher(Arc::new(TagSimilarityMatcher::new()))),
    );
}

/// The coarse-class matcher.
fn coarse(r: &mut Registry) {
    r.register::<NoOptions, _>(
        Spec {
            kind: Kind::Matcher,
            name: names::COARSE,
            summary: "category keys only (what a rasterized OSM map keeps)",
            needs_annotations: false,
            simulator: false,
        },
        |_, _| Ok(Built::Matcher(Arc::new(CoarseClassMatcher))),
    );
}

/// The `plugin` component of this kind.
fn plugin_ref(r: &mut Registry) {
    register_plugin_ref::<MatcherKind>(r, "a matcher plugin given by library path or name");
}

/// The learned matcher's options (defined in `loci-matcher-learned`).
pub use loci_matcher_learned::LearnedOptions;

impl ComponentOptions for LearnedOptions {}

/// The learned matcher for `o`, its map side prepared for `ctx.bundles` now (and cached
/// next to the map file).
pub fn learned_matcher(
    o: &LearnedOptions,
    ctx: &BuildContext<'_>,
) -> Result<Arc<dyn loci_core::Matcher>> {
    let model = match &o.model {
        Some(m) => m.clone(),
        None => crate::models::default_model().ok_or_else(|| {
            crate::error::invalid!(
                "learned matcher: no `model` given and the shipped model {} is missing (train one with `loci matcher train`)",
                crate::models::DEFAULT_MODEL
            )
        })?,
    };
    let mut m = crate::models::load_matcher(&model, o.embeddings.as_deref())?;
    if let Some(f) = ctx.map_file {
        m = m.with_map_cache(LearnedMatcher::cache_file_for(f));
    }
    eprintln!(
        "matcher: learned model {} (value encoder {}, kept epoch {})",
        model.display(),
        m.header().encoder.id,
        m.header().best_epoch
    );
    let t = std::time::Instant::now();
    m.prepare(&ctx.bundles)?;
    let how = match m.cache_status() {
        MapCacheStatus::Loaded(f) => format!("read from {}", f.display()),
        MapCacheStatus::Written(f) => format!("computed, cached in {}", f.display()),
        MapCacheStatus::WriteFailed(f, e) => {
            format!("computed; could not cache it in {}: {e}", f.display())
        }
        MapCacheStatus::Computed | MapCacheStatus::None => "computed".into(),
    };
    eprintln!(
        "matcher: map side of {} bundles {how} ({:.1} s)",
        ctx.bundles.len(),
        t.elapsed().as_secs_f64()
    );
    Ok(Arc::new(m))
}
