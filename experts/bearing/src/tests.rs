use super::*;
use loci_core::{
    GeoBox, Geometry, LandmarkInput, LatLon, LocalFrame, OsmKind, OsmRef, Panorama, PointM, RectM,
};

/// Scores 1 when an annotation's `man_made` (or `historic`) value equals the bundle's, else 0.
struct SameKind;

impl Matcher for SameKind {
    fn name(&self) -> &str {
        "same-kind"
    }
    fn score(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        for (i, a) in annotations.iter().enumerate() {
            for (j, b) in bundles.iter().enumerate() {
                let same = ["man_made", "historic"]
                    .iter()
                    .any(|k| a.get(k).is_some() && a.get(k) == b.get(k));
                scores[i * bundles.len() + j] = if same { 1.0 } else { 0.0 };
            }
        }
        Ok(())
    }
}

fn input(id: i64, at: PointM, tags: &[(&str, &str)]) -> LandmarkInput {
    LandmarkInput {
        osm: OsmRef {
            kind: OsmKind::Node,
            id,
        },
        geometry: Geometry::Point(at),
        tags: TagBundle::pruned(tags.iter().copied()),
    }
}

fn map_of(inputs: Vec<LandmarkInput>) -> LandmarkMap {
    LandmarkMap::new(
        LocalFrame::new(LatLon::new(47.1, 9.5)),
        GeoBox {
            west_deg: 9.2,
            south_deg: 46.8,
            east_deg: 9.8,
            north_deg: 47.4,
        },
        RectM::new(
            PointM::new(-30_000.0, -30_000.0),
            PointM::new(30_000.0, 30_000.0),
        ),
        "toy".into(),
        inputs,
    )
}

fn expert(map: &LandmarkMap, centres: Vec<PointM>, opts: BearingOptions) -> BearingExpert {
    let patches = PatchGrid::from_centres(centres, 100.0).unwrap();
    BearingExpert::new(
        map,
        &patches,
        Arc::new(map.bundles().to_vec()),
        Arc::new(SameKind),
        opts,
    )
    .unwrap()
}

fn far(tags: &[(&str, &str)], bearing_deg: f64) -> Annotation {
    Annotation::far(TagBundle::pruned(tags.iter().copied()), None, bearing_deg).unwrap()
}

fn run(e: &BearingExpert, anns: &[Annotation]) -> (Evidence, Vec<f32>) {
    let pano = Panorama::default();
    let mut ll = vec![f32::NAN; e.patches()];
    let ev = e
        .log_likelihood(
            &Observation {
                panorama: &pano,
                annotations: anns,
                history: &[],
            },
            &mut ll,
        )
        .unwrap();
    (ev, ll)
}

#[test]
fn hand_worked_likelihood_one_tower_three_patches() {
    // One tower at the origin (range 10 km) and a cafe the matcher never picks.
    let map = map_of(vec![
        input(
            1,
            PointM::new(0.0, 0.0),
            &[("man_made", "tower"), ("name", "Funkturm")],
        ),
        input(2, PointM::new(500.0, 500.0), &[("amenity", "cafe")]),
    ]);
    // Patch 0 is 1 km south of the tower (it is due north: 0°), patch 1 1 km east (due west:
    // 270°), patch 2 20 km south (beyond the tower's 10 km range).
    let centres = vec![
        PointM::new(0.0, -1000.0),
        PointM::new(1000.0, 0.0),
        PointM::new(0.0, -20_000.0),
    ];
    let opts = BearingOptions {
        kappa: 50.0,
        floor: 0.25,
        ..BearingOptions::default()
    };
    let e = expert(&map, centres, opts);
    assert_eq!(e.candidates().len(), 1);
    let (ev, ll) = run(&e, &[far(&[("man_made", "tower")], 10.0)]);
    assert_eq!(ev, Evidence::Informative);
    // By hand: I0(50)·e^−50 = 2.93255e20 / 5.18471e21 = 0.0565612, so the von Mises
    // normaliser is 1/(2π·0.0565612) = 2.813854; the uniform floor 0.25/2π = 0.0397887.
    let norm = 1.0 / (2.0 * std::f64::consts::PI * 0.056_561_2);
    let uniform = 0.25 / (2.0 * std::f64::consts::PI);
    let at = |delta_deg: f64| {
        (uniform + 0.75 * norm * (50.0 * (delta_deg.to_radians().cos() - 1.0)).exp()).ln()
    };
    // Patch 0: residual 10°: ln(0.0397887 + 0.75·2.813854·e^(50·(cos 10° − 1))) =
    // ln(0.0397887 + 0.75·2.813854·0.467848) = ln(1.027130).
    assert!(
        (f64::from(ll[0]) - at(10.0)).abs() < 1e-4,
        "{} vs {}",
        ll[0],
        at(10.0)
    );
    assert!(
        (at(10.0) - 1.027_130f64.ln()).abs() < 1e-5,
        "{}",
        at(10.0).exp()
    );
    // Patch 1: residual 100° — only the floor is left, up to e^(50·(cos 100° − 1)) ≈ 3e-26.
    assert!((f64::from(ll[1]) - uniform.ln()).abs() < 1e-5, "{}", ll[1]);
    // Patch 2: out of range, exactly the floor.
    assert!((f64::from(ll[2]) - uniform.ln()).abs() < 1e-6, "{}", ll[2]);
    assert!(ll[0] > ll[1]);
}

#[test]
fn the_scaled_bessel_function_matches_known_values_on_both_branches() {
    // I0(1) = 1.2660658777520082, I0(10) = 2815.716628466254, I0(50) = 2.93255378e20.
    assert!((bessel_i0_scaled(1.0) - 1.266_065_877_752_008_2 * (-1.0f64).exp()).abs() < 1e-14);
    assert!(
        (bessel_i0_scaled(10.0) / (2_815.716_628_466_254 * (-10.0f64).exp()) - 1.0).abs() < 1e-12
    );
    assert!(
        (bessel_i0_scaled(50.0) / (2.932_553_783_849_336e20 * (-50.0f64).exp()) - 1.0).abs() < 1e-9
    );
    // Continuity at the switch between the series and the asymptotic expansion.
    let (a, b) = (bessel_i0_scaled(30.0 - 1e-9), bessel_i0_scaled(30.0));
    assert!((a / b - 1.0).abs() < 1e-9, "{a} {b}");
    // The density integrates to 1 over the circle.
    for kappa in [0.5, 5.0, 50.0, 500.0] {
        let n = 20_000;
        let sum: f64 = (0..n)
            .map(|i| {
                let d = -std::f64::consts::PI
                    + (i as f64 + 0.5) * 2.0 * std::f64::consts::PI / n as f64;
                von_mises_density(d, kappa) * 2.0 * std::f64::consts::PI / n as f64
            })
            .sum();
        assert!((sum - 1.0).abs() < 1e-6, "κ = {kappa}: {sum}");
    }
}

#[test]
fn near_annotations_and_far_ones_without_candidates_are_uninformative() {
    let map = map_of(vec![input(
        1,
        PointM::new(0.0, 0.0),
        &[("man_made", "tower")],
    )]);
    let e = expert(
        &map,
        vec![PointM::new(0.0, -1000.0)],
        BearingOptions::default(),
    );
    let near = Annotation::near(TagBundle::pruned([("man_made", "tower")]), None);
    assert_eq!(run(&e, &[near]).0, Evidence::Uninformative);
    assert_eq!(
        run(&e, &[far(&[("historic", "castle")], 5.0)]).0,
        Evidence::Uninformative
    );
    assert_eq!(run(&e, &[]).0, Evidence::Uninformative);
}

/// The f64 definition of the crate docs at one patch centre.
fn reference(e: &BearingExpert, p: PointM, anns: &[(f64, Vec<Weighted>)]) -> f64 {
    let o = e.options();
    anns.iter()
        .map(|(bearing, w)| {
            let theta = bearing.to_radians();
            let mix: f64 = w
                .iter()
                .map(|w| {
                    let c = e.candidates()[w.candidate as usize];
                    let (dx, dy) = (c.at_m.x - p.x, c.at_m.y - p.y);
                    if dx.hypot(dy) > c.class.max_range_m() {
                        return 0.0;
                    }
                    let beta = dx.atan2(dy);
                    f64::from(w.weight) * von_mises_density(theta - beta, o.kappa)
                })
                .sum();
            (o.floor / (2.0 * std::f64::consts::PI) + (1.0 - o.floor) * mix).ln()
        })
        .sum()
}

#[test]
fn the_vectorised_kernel_matches_the_definition_with_several_candidates_and_annotations() {
    // Towers and castles scattered over 40 × 40 km; patches on a 1 km lattice (1681).
    let mut inputs = Vec::new();
    for k in 0..12 {
        // Off the patch lattice (a candidate at a patch centre is seen straight ahead there).
        let x = ((k * 7919) % 40_000) as f64 - 19_999.5;
        let y = ((k * 104_729) % 40_000) as f64 - 19_999.5;
        let tags: &[(&str, &str)] = if k % 3 == 0 {
            &[("historic", "castle")]
        } else {
            &[("man_made", "tower")]
        };
        inputs.push(input(k as i64 + 1, PointM::new(x, y), tags));
    }
    let map = map_of(inputs);
    let centres: Vec<PointM> = (0..41)
        .flat_map(|i| {
            (0..41).map(move |j| {
                PointM::new(i as f64 * 1000.0 - 20_000.0, j as f64 * 1000.0 - 20_000.0)
            })
        })
        .collect();
    let opts = BearingOptions {
        kappa: 20.0,
        floor: 0.1,
        ..BearingOptions::default()
    };
    let e = expert(&map, centres.clone(), opts);
    let anns = vec![
        far(&[("man_made", "tower")], 33.0),
        far(&[("historic", "castle")], 250.0),
    ];
    let (ev, ll) = run(&e, &anns);
    assert_eq!(ev, Evidence::Informative);
    let tags: Vec<TagBundle> = anns.iter().map(|a| a.tags.clone()).collect();
    let matched = e.matched(&tags).unwrap();
    assert_eq!(matched[0].len(), 8);
    assert_eq!(matched[1].len(), 4);
    assert!((matched[0].iter().map(|w| w.weight).sum::<f32>() - 1.0).abs() < 1e-6);
    let spec: Vec<(f64, Vec<Weighted>)> = anns
        .iter()
        .zip(matched)
        .map(|(a, w)| (f64::from(a.bearing_deg.unwrap()), w))
        .collect();
    let mut worst = 0.0f64;
    for (p, &l) in centres.iter().zip(&ll) {
        worst = worst.max((f64::from(l) - reference(&e, *p, &spec)).abs());
    }
    assert!(
        worst < 2e-4,
        "largest difference from the definition: {worst} nats"
    );
}

#[test]
fn options_out_of_range_are_refused_by_name() {
    let bad = [
        BearingOptions {
            kappa: 0.0,
            ..BearingOptions::default()
        },
        BearingOptions {
            floor: 1.0,
            ..BearingOptions::default()
        },
        BearingOptions {
            threshold: 0.0,
            ..BearingOptions::default()
        },
        BearingOptions {
            max_candidates: 0,
            ..BearingOptions::default()
        },
    ];
    for (o, name) in bad
        .iter()
        .zip(["kappa", "floor", "threshold", "max_candidates"])
    {
        assert!(o.validate().unwrap_err().starts_with(name));
    }
}

#[test]
fn the_bearing_gap_of_a_box_is_the_smallest_over_its_points() {
    // Brute force over a 41 × 41 sample of the box, for points all around it.
    let b = [100.0f32, -50.0, 400.0, 250.0];
    let mut worst = 0.0f64;
    for (x, y) in [
        (0.0, 0.0),
        (1000.0, 100.0),
        (250.0, 2000.0),
        (-3000.0, -3000.0),
        (250.0, -900.0),
    ] {
        for k in 0..72 {
            let theta = f64::from(k) * 5f64.to_radians();
            let mut best = f64::MAX;
            for i in 0..=40 {
                for j in 0..=40 {
                    let px = 100.0 + 300.0 * f64::from(i) / 40.0;
                    let py = -50.0 + 300.0 * f64::from(j) / 40.0;
                    let beta = (x - px).atan2(y - py);
                    let e = (theta - beta).rem_euclid(std::f64::consts::TAU);
                    best = best.min(e.min(std::f64::consts::TAU - e));
                }
            }
            let gap = min_bearing_gap(&b, x, y, theta);
            // Never larger than the truth (a skip must be safe); close to it.
            assert!(gap <= best + 1e-9, "({x}, {y}) θ {theta}: {gap} > {best}");
            worst = worst.max(best - gap);
        }
    }
    assert!(worst < 0.02, "{worst}");
    assert_eq!(min_bearing_gap(&b, 200.0, 0.0, 1.0), 0.0);
}
