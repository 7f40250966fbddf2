//! Pairs generated from the real Helsinki map: labels, kinds, determinism, and a sanity
//! check that the transparent tag-similarity baseline separates them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use loci_core::{Matcher, TagBundle};
use loci_extractor_sim::pairs::{GenOptions, generate_pairs, split_west_east};
use loci_matcher_baseline::TagSimilarityMatcher;
use loci_matcher_learned::metrics::roc_auc;
use loci_matcher_learned::pairs::Difficulty;
use std::path::Path;

#[test]
fn generated_pairs_are_labelled_by_rule_and_separable() {
    let pbf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/helsinki.osm.pbf");
    let (map, _) = loci_osm::build_map(&pbf, &Default::default()).unwrap();
    let (west, east) = split_west_east(&map.extent_m(), 0.3);
    let opts = GenOptions {
        positives: 1500,
        region: Some(west),
        seed: 3,
        ..Default::default()
    };
    let pairs = generate_pairs(&map, &opts);
    assert_eq!(pairs, generate_pairs(&map, &opts), "deterministic per seed");
    let count = |d: Difficulty| pairs.iter().filter(|p| p.difficulty == d).count();
    assert!(count(Difficulty::Positive) > 1400);
    assert!(count(Difficulty::Hard) > 500, "{}", count(Difficulty::Hard));
    assert!(count(Difficulty::Easy) > 1400);
    let val = generate_pairs(
        &map,
        &GenOptions {
            region: Some(east),
            ..opts.clone()
        },
    );
    // Spatially disjoint: no map landmark appears on both sides of the split.
    let ids = |v: &[loci_matcher_learned::pairs::PairRecord]| -> std::collections::HashSet<String> {
        v.iter()
            .map(|p| p.extra["map_osm"].as_str().unwrap().to_owned())
            .collect()
    };
    assert!(ids(&pairs).is_disjoint(&ids(&val)));

    let m = TagSimilarityMatcher::new();
    let bundle = |t: &std::collections::BTreeMap<String, String>| TagBundle::pruned(t.iter());
    let scores: Vec<f32> = pairs
        .iter()
        .map(|p| {
            let mut s = [0.0f32];
            m.score(&[bundle(&p.pano_tags)], &[bundle(&p.map_tags)], &mut s)
                .unwrap();
            s[0]
        })
        .collect();
    let labels: Vec<u8> = pairs.iter().map(|p| p.label).collect();
    let auc = roc_auc(&labels, &scores).unwrap();
    assert!(auc > 0.85, "baseline ROC-AUC on generated pairs {auc}");
}
