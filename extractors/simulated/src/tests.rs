use super::*;
use loci_core::{GeoBox, Geometry, LandmarkInput, LatLon, LocalFrame, OsmKind, OsmRef};

/// A 1 km² map: a named cafe every 25 m on a lattice, plus a tree beside each.
fn shops_map() -> Arc<LandmarkMap> {
    let mut inputs = Vec::new();
    let mut id = 0;
    for i in 0..40 {
        for j in 0..40 {
            let p = PointM::new(i as f64 * 25.0, j as f64 * 25.0);
            id += 1;
            inputs.push(LandmarkInput {
                osm: OsmRef {
                    kind: OsmKind::Node,
                    id,
                },
                geometry: Geometry::Point(p),
                tags: TagBundle::pruned([
                    ("amenity", "cafe"),
                    ("name", &format!("Kahvila {id}")),
                    ("cuisine", "coffee"),
                ]),
            });
            id += 1;
            inputs.push(LandmarkInput {
                osm: OsmRef {
                    kind: OsmKind::Node,
                    id,
                },
                geometry: Geometry::Point(PointM::new(p.x + 3.0, p.y)),
                tags: TagBundle::pruned([("natural", "tree")]),
            });
        }
    }
    Arc::new(LandmarkMap::new(
        LocalFrame::new(LatLon::new(60.0, 25.0)),
        GeoBox {
            west_deg: 24.99,
            south_deg: 59.99,
            east_deg: 25.01,
            north_deg: 60.01,
        },
        RectM::new(PointM::new(0.0, 0.0), PointM::new(1000.0, 1000.0)),
        "shops".into(),
        inputs,
    ))
}

fn pano(k: usize, x: f64, y: f64) -> Panorama {
    Panorama {
        id: format!("p{k}"),
        true_position_m: Some(PointM::new(x, y)),
        ..Default::default()
    }
}

#[test]
fn deterministic_per_seed_and_pose() {
    let map = shops_map();
    let a = SimulatedExtractor::new(map.clone(), SimOptions::default()).unwrap();
    let b = SimulatedExtractor::new(
        map.clone(),
        SimOptions {
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let p = pano(0, 500.0, 500.0);
    assert_eq!(a.extract(&p).unwrap(), a.extract(&p).unwrap());
    let differs = (0..20).any(|k| {
        let p = pano(k, 300.0 + k as f64, 400.0);
        a.extract(&p).unwrap() != b.extract(&p).unwrap()
    });
    assert!(differs);
    assert!(
        a.extract(&Panorama::default())
            .unwrap_err()
            .to_string()
            .contains("no true position")
    );
}

#[test]
fn counts_and_error_rates_follow_the_options() {
    let map = shops_map();
    // No reading noise, all tags kept: a valid annotation is exactly a visible bundle.
    let opts = SimOptions {
        style: DescribeStyle {
            p_name_noise: 0.0,
            p_keep_other_tag: 1.0,
            p_keep_housenumber: 1.0,
            ..describe::VERBATIM
        },
        ..Default::default()
    };
    let sim = SimulatedExtractor::new(map.clone(), opts.clone()).unwrap();
    let (mut n, mut exact, mut trees) = (0usize, 0usize, 0usize);
    let poses = 2000;
    for k in 0..poses {
        let (x, y) = (100.0 + (k * 37 % 800) as f64, 100.0 + (k * 53 % 800) as f64);
        let p = pano(k, x, y);
        let view = RectM::square(PointM::new(x, y), opts.visibility_side_m);
        let visible: Vec<&TagBundle> = map
            .landmarks_in(&view)
            .iter()
            .map(|&l| map.bundle_of(&map.landmarks()[l as usize]))
            .collect();
        for a in sim.extract(&p).unwrap() {
            n += 1;
            exact += usize::from(visible.contains(&&a.tags));
            trees += usize::from(a.tags.get("natural").is_some());
        }
    }
    let mean = n as f64 / poses as f64;
    assert!((mean - 2.5).abs() < 0.15, "mean annotations {mean}");
    let valid = exact as f64 / n as f64;
    assert!((valid - 0.809).abs() < 0.03, "valid share {valid}");
    assert_eq!(trees, 0, "trees are excluded by the prompt");
}

#[test]
fn rates_must_sum_to_one() {
    let map = shops_map();
    let bad = SimOptions {
        p_invalid: 0.5,
        ..Default::default()
    };
    let err = SimulatedExtractor::new(map, bad).err().unwrap().to_string();
    assert!(err.contains("must be 1"), "{err}");
}

/// [`shops_map`] with a named tower 400 m north of (500, 500).
fn shops_and_tower_map() -> Arc<LandmarkMap> {
    let base = shops_map();
    let mut inputs: Vec<LandmarkInput> = base
        .landmarks()
        .iter()
        .map(|l| LandmarkInput {
            osm: l.osm,
            geometry: l.geometry.clone(),
            tags: base.bundle_of(l).clone(),
        })
        .collect();
    inputs.push(LandmarkInput {
        osm: OsmRef {
            kind: OsmKind::Node,
            id: 999_999,
        },
        geometry: Geometry::Point(PointM::new(500.0, 900.0)),
        tags: TagBundle::pruned([("man_made", "tower"), ("name", "Funkturm")]),
    });
    Arc::new(LandmarkMap::new(
        *base.frame(),
        base.extent_geo(),
        base.extent_m(),
        "shops and a tower".into(),
        inputs,
    ))
}

#[test]
fn far_reports_come_at_the_true_bearing_and_leave_the_near_annotations_unchanged() {
    let map = shops_and_tower_map();
    let near_only = SimulatedExtractor::new(map.clone(), SimOptions::default()).unwrap();
    let far = SimOptions {
        far: FarSimOptions {
            enabled: true,
            bearing_sigma_deg: 0.0,
            mean_hallucinations: 0.0,
            p_name: 1.0,
            ..FarSimOptions::default()
        },
        ..SimOptions::default()
    };
    let with_far = SimulatedExtractor::new(map.clone(), far).unwrap();
    let (mut reports, n) = (0, 400);
    for k in 0..n {
        let p = pano(k, 500.0, 500.0);
        let a = with_far.extract(&p).unwrap();
        let near: Vec<_> = a.iter().filter(|a| a.is_near()).cloned().collect();
        assert_eq!(near, near_only.extract(&p).unwrap(), "panorama {k}");
        for f in a.iter().filter(|a| !a.is_near()) {
            // The only far-visible landmark, due north, named.
            assert!(f.bearing_deg.unwrap() < 1e-3 || f.bearing_deg.unwrap() > 359.999);
            assert_eq!(f.tags.get("man_made"), Some("tower"));
            reports += 1;
        }
    }
    // Reported with probability prominence 0.4 · e^(−400 / (0.35 · 10 km)) = 0.357.
    let rate = f64::from(reports) / f64::from(n as u32);
    assert!((rate - 0.357).abs() < 0.07, "report rate {rate}");
    // Nothing far from a pose beyond the tower's range, and off by default.
    let away = with_far.extract(&pano(0, 500.0, 500.0 - 20_000.0));
    assert!(away.unwrap().iter().all(|a| a.is_near()));
    assert!(
        near_only
            .extract(&pano(3, 500.0, 500.0))
            .unwrap()
            .iter()
            .all(|a| a.is_near())
    );
}

#[test]
fn far_bearing_noise_and_hallucinations_follow_the_options() {
    let map = shops_and_tower_map();
    let far = |mean_hallucinations| SimOptions {
        mean_annotations_per_panorama: 0.0,
        far: FarSimOptions {
            enabled: true,
            bearing_sigma_deg: 8.0,
            mean_hallucinations,
            ..FarSimOptions::default()
        },
        ..SimOptions::default()
    };
    let e = SimulatedExtractor::new(map.clone(), far(0.0)).unwrap();
    let mut errs = Vec::new();
    for k in 0..2000 {
        for f in e.extract(&pano(k, 500.0, 500.0)).unwrap() {
            let b = f64::from(f.bearing_deg.unwrap());
            errs.push(if b > 180.0 { b - 360.0 } else { b });
        }
    }
    let sd = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    assert!(
        (sd - 8.0).abs() < 0.6,
        "bearing error sd {sd}° over {}",
        errs.len()
    );
    // 20 km away nothing is in range: every far report is a hallucination, 0.5 per panorama.
    let e = SimulatedExtractor::new(map, far(0.5)).unwrap();
    let n: usize = (0..2000)
        .map(|k| e.extract(&pano(k, 500.0, -19_500.0)).unwrap().len())
        .sum();
    let rate = n as f64 / 2000.0;
    assert!((rate - 0.5).abs() < 0.06, "{rate}");
    let bad = SimOptions {
        far: FarSimOptions {
            p_name: 2.0,
            ..FarSimOptions::default()
        },
        ..SimOptions::default()
    };
    let err = SimulatedExtractor::new(shops_map(), bad)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("far_p_name"), "{err}");
}
