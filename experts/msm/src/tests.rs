use super::*;
use loci_core::{Annotation, Panorama};
use rand::{Rng, SeedableRng};

/// 4 patches; landmarks l0 (bundle 0) in {0, 1}, l1 (bundle 0) in {2}, l2 (bundle 1) in {1},
/// l3 (bundle 2) in {1, 2}; patch 3 is empty.
fn small_index() -> MsmIndex {
    let by_landmark = Csr::from_lists(vec![vec![0, 1], vec![2], vec![1], vec![1, 2]]);
    let by_patch = Csr::from_lists(vec![vec![0], vec![0, 2, 3], vec![1, 3], vec![]]);
    MsmIndex::from_parts(vec![0, 0, 1, 2], 3, by_patch, by_landmark)
}

#[test]
fn hand_worked_patch_scores_weights_and_likelihood() {
    let index = small_index();
    // a0 likes bundles 0 (0.9) and 1 (0.85); a1 likes bundle 2 (0.95).
    let scores = [0.9, 0.85, 0.1, 0.2, 0.3, 0.95];
    let opts = MsmOptions::default();
    let s = sparse_patch_scores(&index, &scores, 2, &opts);
    // N_0 = 2 landmarks of bundle 0 + 1 of bundle 1 = 3 → w = 1/log2(4) = 0.5; N_1 = 1 → w = 1.
    assert_eq!(s.matches_per_annotation, vec![3, 1]);
    assert_eq!(s.weights, vec![0.5, 1.0]);
    // Patch 0: a0 → l0: 0.5·0.9. Patch 1: a0 → l0 (0.9 beats l2's 0.85), a1 → l3: 0.45 + 0.95.
    // Patch 2: a0 → l1, a1 → l3: 1.4. Patch 3: empty.
    let expect = [(0u32, 0.45f32), (1, 1.4), (2, 1.4)];
    assert_eq!(s.scores.len(), 3);
    for ((p, v), (ep, ev)) in s.scores.iter().zip(expect) {
        assert_eq!(*p, ep);
        assert!((v - ev).abs() < 1e-6, "patch {p}: {v} vs {ev}");
    }
    let mut ll = vec![0.0f32; 4];
    assert_eq!(log_likelihood(&s, 0.5, &mut ll), Evidence::Informative);
    // Eq. 5 with the reference's ½: −½·((1 − s/max)/σ)². Best patches 0; patch 0 by hand:
    // r = 1 − 0.45/1.4 = 0.678571…, −½·r²/0.25 = −0.920918…; unscored patches −½/σ² = −2.
    assert_eq!(ll[1], 0.0);
    assert_eq!(ll[2], 0.0);
    assert!((ll[0] - (-0.920_918)).abs() < 1e-5, "{}", ll[0]);
    assert_eq!(ll[3], -2.0);

    // Max aggregation: patch 1 = max(0.45, 0.95).
    let m = sparse_patch_scores(
        &index,
        &scores,
        2,
        &MsmOptions {
            aggregation: Aggregation::Max,
            ..opts
        },
    );
    assert!((m.get(1) - 0.95).abs() < 1e-6);
    // Log-odds: w·ln(p/(1−p)).
    let lo = sparse_patch_scores(
        &index,
        &scores,
        2,
        &MsmOptions {
            aggregation: Aggregation::WeightedLogOdds,
            ..opts
        },
    );
    let expect1 = 0.5 * (0.9f32 / 0.1).ln() + (0.95f32 / 0.05).ln();
    assert!((lo.get(1) - expect1).abs() < 1e-4);

    // Nothing above the threshold: uninformative.
    let none = sparse_patch_scores(&index, &[0.5; 6], 2, &opts);
    assert!(none.scores.is_empty());
    assert_eq!(log_likelihood(&none, 0.5, &mut ll), Evidence::Uninformative);
}

#[test]
fn sparse_evaluation_equals_dense_evaluation() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for trial in 0..60 {
        let (patches, landmarks, bundles) = (40usize, 60usize, 25usize);
        let landmark_bundle: Vec<u32> = (0..landmarks)
            .map(|_| rng.random_range(0..bundles as u32))
            .collect();
        let by_landmark: Vec<Vec<u32>> = (0..landmarks)
            .map(|_| {
                let first = rng.random_range(0..patches as u32);
                let n = rng.random_range(1..=4u32);
                let mut v: Vec<u32> = (0..n).map(|d| (first + d * 3) % patches as u32).collect();
                v.sort();
                v.dedup();
                v
            })
            .collect();
        let mut by_patch = vec![Vec::new(); patches];
        for (l, ps) in by_landmark.iter().enumerate() {
            for &p in ps {
                by_patch[p as usize].push(l as u32);
            }
        }
        let index = MsmIndex::from_parts(
            landmark_bundle,
            bundles,
            Csr::from_lists(by_patch),
            Csr::from_lists(by_landmark),
        );
        let k = rng.random_range(1..=6);
        let scores: Vec<f32> = (0..k * bundles)
            .map(|_| {
                if rng.random::<f32>() < 0.15 {
                    rng.random_range(0.8..1.0)
                } else {
                    rng.random_range(0.0..0.8)
                }
            })
            .collect();
        for aggregation in [
            Aggregation::Sum,
            Aggregation::Max,
            Aggregation::WeightedLogOdds,
        ] {
            let opts = MsmOptions {
                aggregation,
                ..Default::default()
            };
            let sparse = sparse_patch_scores(&index, &scores, k, &opts);
            let dense = dense_patch_scores(&index, &scores, k, &opts);
            assert_eq!(sparse.weights, dense.weights);
            assert_eq!(
                sparse.scores.iter().map(|s| s.0).collect::<Vec<_>>(),
                dense.scores.iter().map(|s| s.0).collect::<Vec<_>>(),
                "trial {trial} {aggregation:?}"
            );
            for (a, b) in sparse.scores.iter().zip(&dense.scores) {
                assert!(
                    (a.1 - b.1).abs() < 1e-5,
                    "trial {trial} patch {}: {} vs {}",
                    a.0,
                    a.1,
                    b.1
                );
            }
        }
    }
}

struct Fixed(Vec<f32>, &'static str);

impl Matcher for Fixed {
    fn name(&self) -> &str {
        self.1
    }
    fn score(
        &self,
        a: &[TagBundle],
        b: &[TagBundle],
        out: &mut [f32],
    ) -> Result<(), ComponentError> {
        for (i, o) in out.iter_mut().enumerate().take(a.len() * b.len()) {
            *o = self.0[i % self.0.len()];
        }
        Ok(())
    }
}

#[test]
fn bad_matcher_scores_are_errors_naming_the_matcher_and_empty_annotations_are_skipped() {
    let index = Arc::new(small_index());
    let bundles = Arc::new(vec![
        TagBundle::pruned([("amenity", "cafe"), ("name", "A")]),
        TagBundle::pruned([("amenity", "cafe"), ("name", "B")]),
        TagBundle::pruned([("highway", "residential"), ("name", "X")]),
    ]);
    let pano = Panorama::default();
    let anns = vec![
        Annotation::near(TagBundle::pruned([("name", "A")]), None),
        Annotation::near(TagBundle::default(), None),
    ];
    let obs = Observation {
        panorama: &pano,
        annotations: &anns,
        history: &[],
    };
    let mut ll = vec![0.0; 4];
    for bad in [f32::NAN, 1.5, -0.1] {
        let e = MsmExpert::with_index(
            index.clone(),
            bundles.clone(),
            Arc::new(Fixed(vec![0.9, bad], "wonky")),
            MsmOptions::default(),
        )
        .unwrap();
        let err = e.log_likelihood(&obs, &mut ll).unwrap_err().to_string();
        assert!(err.contains("wonky") && err.contains("[0, 1]"), "{err}");
    }
    // A good matcher; only the non-empty annotation is scored (one row).
    let e = MsmExpert::with_index(
        index,
        bundles,
        Arc::new(Fixed(vec![0.9, 0.1, 0.1], "fixed")),
        MsmOptions::default(),
    )
    .unwrap();
    let s = e.patch_scores(&obs).unwrap();
    assert_eq!(s.weights.len(), 1);
    assert_eq!(
        e.log_likelihood(&obs, &mut ll).unwrap(),
        Evidence::Informative
    );
    assert!(e.log_likelihood(&obs, &mut [0.0; 3]).is_err());
}

#[test]
fn matches_are_the_pairs_at_or_above_the_threshold_best_first_with_original_indices() {
    let bundles = Arc::new(vec![
        TagBundle::pruned([("amenity", "cafe"), ("name", "A")]),
        TagBundle::pruned([("amenity", "cafe"), ("name", "B")]),
        TagBundle::pruned([("highway", "residential"), ("name", "X")]),
    ]);
    // Annotation 0 has no tags (skipped); 1 and 2 are scored, one row each.
    let anns = vec![
        Annotation::near(TagBundle::default(), None),
        Annotation::near(TagBundle::pruned([("name", "A")]), None),
        Annotation::near(TagBundle::pruned([("name", "X")]), None),
    ];
    let pano = Panorama::default();
    let obs = Observation {
        panorama: &pano,
        annotations: &anns,
        history: &[],
    };
    let e = MsmExpert::with_index(
        Arc::new(small_index()),
        bundles,
        Arc::new(Fixed(vec![0.85, 0.79, 0.1, 0.0, 0.2, 0.95], "fixed")),
        MsmOptions::default(),
    )
    .unwrap();
    let n = e.patches();
    let (mut ll, mut ll_observed, mut m) = (vec![0.0; n], vec![0.0; n], Vec::new());
    let a = e.log_likelihood(&obs, &mut ll).unwrap();
    let b = e.observe(&obs, &mut ll_observed, &mut m).unwrap();
    // One scoring pass gives both: the same likelihood and the kept pairs.
    assert_eq!(a, b);
    assert_eq!(ll, ll_observed);
    let got: Vec<(usize, u32)> = m.iter().map(|x| (x.annotation, x.bundle)).collect();
    assert_eq!(got, vec![(2, 2), (1, 0)]);
    assert_eq!(m[0].score, 0.95);
}

#[test]
fn uniqueness_counts_only_landmarks_that_lie_in_some_patch() {
    // As `small_index`, plus l4 of bundle 0 in the map's margin, under no patch: N_0 stays
    // 2 landmarks of bundle 0 + 1 of bundle 1 = 3 (weight 0.5), not 4.
    let by_landmark = Csr::from_lists(vec![vec![0, 1], vec![2], vec![1], vec![1, 2], vec![]]);
    let by_patch = Csr::from_lists(vec![vec![0], vec![0, 2, 3], vec![1, 3], vec![]]);
    let index = MsmIndex::from_parts(vec![0, 0, 1, 2, 0], 3, by_patch, by_landmark);
    let scores = [0.9, 0.85, 0.1, 0.2, 0.3, 0.95];
    let s = sparse_patch_scores(&index, &scores, 2, &MsmOptions::default());
    assert_eq!(s.matches_per_annotation, vec![3, 1]);
    assert_eq!(s.weights, vec![0.5, 1.0]);
}

/// Scores that depend on the pair alone (some exactly 0), counting the rows it computes.
struct PerPair {
    independent: bool,
    rows: std::sync::atomic::AtomicUsize,
}

impl Matcher for PerPair {
    fn name(&self) -> &str {
        "per-pair"
    }
    fn score(
        &self,
        a: &[TagBundle],
        b: &[TagBundle],
        out: &mut [f32],
    ) -> Result<(), ComponentError> {
        self.rows
            .fetch_add(a.len(), std::sync::atomic::Ordering::Relaxed);
        for (i, x) in a.iter().enumerate() {
            for (j, y) in b.iter().enumerate() {
                let shared = x.iter().filter(|(k, v)| y.get(k) == Some(*v)).count();
                let total = x.len().max(1);
                out[i * b.len() + j] = shared as f32 / total as f32;
            }
        }
        Ok(())
    }
    fn rows_are_independent(&self) -> bool {
        self.independent
    }
}

#[test]
fn kept_rows_give_the_same_likelihoods_and_spare_the_matcher_repeated_annotations() {
    let tb = |pairs: &[(&str, &str)]| TagBundle::pruned(pairs.iter().copied());
    let bundles = Arc::new(vec![
        tb(&[("amenity", "cafe"), ("name", "Aalto")]),
        tb(&[("amenity", "cafe"), ("name", "Bertta")]),
        tb(&[("shop", "bakery"), ("name", "Aalto")]),
    ]);
    let expert = |independent| {
        let m = Arc::new(PerPair {
            independent,
            rows: Default::default(),
        });
        let opts = MsmOptions {
            threshold: 0.5,
            ..MsmOptions::default()
        };
        let e = MsmExpert::with_index(Arc::new(small_index()), bundles.clone(), m.clone(), opts)
            .unwrap();
        (e, m)
    };
    let (kept, kept_m) = expert(true);
    let (fresh, fresh_m) = expert(false);
    assert!(fresh.kept_row_counts().is_none());
    let distinct = [
        tb(&[("amenity", "cafe")]),
        tb(&[("amenity", "cafe"), ("name", "Aalto")]),
        tb(&[("name", "Aalto")]),
        tb(&[("shop", "bakery")]),
        tb(&[("shop", "books")]),
    ];
    // Twelve panoramas of three annotations drawn from five distinct ones.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let pano = Panorama::default();
    let mut informative = 0;
    for step in 0..12 {
        let anns: Vec<Annotation> = (0..3)
            .map(|_| Annotation::near(distinct[rng.random_range(0..distinct.len())].clone(), None))
            .collect();
        let obs = Observation {
            panorama: &pano,
            annotations: &anns,
            history: &[],
        };
        let (mut a, mut b) = (vec![0.0; 4], vec![0.0; 4]);
        let ea = kept.log_likelihood(&obs, &mut a).unwrap();
        let eb = fresh.log_likelihood(&obs, &mut b).unwrap();
        assert_eq!(ea, eb);
        informative += usize::from(ea == Evidence::Informative);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b), "step {step}");
    }
    assert!(informative >= 6, "{informative}");
    let rows = |m: &PerPair| m.rows.load(std::sync::atomic::Ordering::Relaxed);
    assert_eq!(rows(&fresh_m), 36);
    // Only the five distinct annotations were scored; the rest came from kept rows.
    assert!(rows(&kept_m) <= 5, "{}", rows(&kept_m));
    let (hits, misses) = kept.kept_row_counts().unwrap();
    assert_eq!((hits + misses, misses as usize), (36, rows(&kept_m)));
}

#[test]
fn far_annotations_are_ignored_and_match_lists_keep_the_observations_indices() {
    let tb = |pairs: &[(&str, &str)]| TagBundle::pruned(pairs.iter().copied());
    let bundles = Arc::new(vec![
        tb(&[("amenity", "cafe"), ("name", "Aalto")]),
        tb(&[("amenity", "cafe"), ("name", "Bertta")]),
        tb(&[("shop", "bakery"), ("name", "Aalto")]),
    ]);
    let m = Arc::new(PerPair {
        independent: true,
        rows: Default::default(),
    });
    let opts = MsmOptions {
        threshold: 0.5,
        ..MsmOptions::default()
    };
    let e = MsmExpert::with_index(Arc::new(small_index()), bundles, m.clone(), opts).unwrap();
    let cafe = tb(&[("amenity", "cafe"), ("name", "Aalto")]);
    let near = vec![Annotation::near(cafe.clone(), None)];
    // The same near annotation after a far one with the very tags the near one matches.
    let mixed = vec![
        Annotation::far(tb(&[("shop", "bakery"), ("name", "Aalto")]), None, 120.0).unwrap(),
        Annotation::near(cafe, None),
    ];
    let pano = Panorama::default();
    let run = |anns: &[Annotation]| {
        let mut ll = vec![0.0f32; 4];
        let mut matches = Vec::new();
        let obs = Observation {
            panorama: &pano,
            annotations: anns,
            history: &[],
        };
        let ev = e.observe(&obs, &mut ll, &mut matches).unwrap();
        (
            ev,
            ll.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            matches,
        )
    };
    let (ev_a, ll_a, m_a) = run(&near);
    let (ev_b, ll_b, m_b) = run(&mixed);
    assert_eq!(ev_a, Evidence::Informative);
    assert_eq!((ev_a, ll_a), (ev_b, ll_b));
    assert!(m_a.iter().all(|x| x.annotation == 0));
    assert!(!m_b.is_empty() && m_b.iter().all(|x| x.annotation == 1));
    // Only far annotations: nothing to say.
    let (ev, _, _) = run(&mixed[..1]);
    assert_eq!(ev, Evidence::Uninformative);
}

#[test]
fn vetting_down_weights_annotations_not_seen_in_the_window_and_is_off_by_default() {
    let tb = |pairs: &[(&str, &str)]| TagBundle::pruned(pairs.iter().copied());
    let bundles = Arc::new(vec![
        tb(&[("amenity", "cafe"), ("name", "Aalto")]),
        tb(&[("amenity", "cafe"), ("name", "Bertta")]),
        tb(&[("shop", "bakery"), ("name", "Aalto")]),
    ]);
    let expert = |vetting| {
        let m = Arc::new(PerPair {
            independent: true,
            rows: Default::default(),
        });
        let opts = MsmOptions {
            threshold: 0.5,
            vetting,
            ..MsmOptions::default()
        };
        MsmExpert::with_index(Arc::new(small_index()), bundles.clone(), m, opts).unwrap()
    };
    // Two annotations; only the café was reported 10 m back.
    let anns = vec![
        Annotation::near(tb(&[("amenity", "cafe"), ("name", "Aalto")]), None),
        Annotation::near(tb(&[("shop", "bakery"), ("name", "Cesar")]), None),
    ];
    let history = vec![loci_core::PastPanorama {
        metres_ago: 10.0,
        annotations: vec![anns[0].clone()],
    }];
    let pano = Panorama::default();
    let run = |e: &MsmExpert, history: &[loci_core::PastPanorama]| {
        let s = e
            .patch_scores(&Observation {
                panorama: &pano,
                annotations: &anns,
                history,
            })
            .unwrap();
        s.weights
    };
    let off = expert(Vetting::default());
    let on = expert(Vetting {
        window_m: 30.0,
        unseen_weight: 0.5,
    });
    // Off: the history changes nothing.
    assert_eq!(run(&off, &history), run(&off, &[]));
    // On: the bakery, not seen before, weighs half its uniqueness weight; the café all of it.
    let (w_off, w_on) = (run(&off, &history), run(&on, &history));
    assert_eq!(w_on[0], w_off[0]);
    assert_eq!(w_on[1], 0.5 * w_off[1]);
    // Bad options are refused by name.
    let bad = MsmOptions {
        vetting: Vetting {
            window_m: -1.0,
            unseen_weight: 0.5,
        },
        ..MsmOptions::default()
    };
    let m: Arc<dyn Matcher> = Arc::new(PerPair {
        independent: true,
        rows: Default::default(),
    });
    let e = MsmExpert::with_index(Arc::new(small_index()), bundles.clone(), m, bad);
    assert!(e.err().unwrap().to_string().contains("vetting.window_m"));
}
