//! Random walks on the real Helsinki map (issue 19): the issue's own case — 50 walks of
//! 3000 m, seed 0 — where paths 2, 15 and 48 used to stay inside a 15 m box for 167–245
//! consecutive steps.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

#[test]
fn walks_on_a_real_map_never_revisit_and_reach_their_length() {
    let tmp = tempfile::tempdir().unwrap();
    let map = tmp.path().join("h.lmap").display().to_string();
    let paths = tmp.path().join("p.json").display().to_string();
    common::ok(&["map", "build", "data/helsinki.osm.pbf", "-o", &map]);
    let out = common::ok(&[
        "paths",
        "--map",
        &map,
        "-o",
        &paths,
        "--count",
        "50",
        "--length-m",
        "3000",
        "--seed",
        "0",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("50 of 50 paths"), "{err}");
    assert!(err.contains("path lengths along the poses: min"), "{err}");
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&paths).unwrap()).unwrap();
    let list = set["paths"].as_array().unwrap();
    assert_eq!(list.len(), 50);
    for p in list {
        let pos: Vec<[f64; 2]> = serde_json::from_value(p["positions_m"].clone()).unwrap();
        // One pose every 10 m along 3000 m of road.
        assert_eq!(pos.len(), 301, "path {}", p["id"]);
        // A walk that does not revisit leaves any 15 m box within a few steps.
        let mut worst = 0;
        for i in 0..pos.len() {
            let (mut lo, mut hi) = (pos[i], pos[i]);
            let mut j = i;
            while j + 1 < pos.len() {
                let q = pos[j + 1];
                lo = [lo[0].min(q[0]), lo[1].min(q[1])];
                hi = [hi[0].max(q[0]), hi[1].max(q[1])];
                if hi[0] - lo[0] > 15.0 || hi[1] - lo[1] > 15.0 {
                    break;
                }
                j += 1;
            }
            worst = worst.max(j - i + 1);
        }
        assert!(
            worst <= 5,
            "path {} spends {worst} poses in a 15 m box",
            p["id"]
        );
        let along: f64 = pos
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .sum();
        // Poses lie on the road every 10 m; chords across turns are a little shorter.
        assert!(
            along > 2850.0,
            "path {} is {along:.0} m along its poses",
            p["id"]
        );
    }
}
