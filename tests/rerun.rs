//! `loci demo --rerun FILE.rrd` writes a recording that Rerun's own decoder reads back: the
//! map entities, one entity tree per method and path, and one logged step per path step on
//! the `step` timeline.
#![cfg(feature = "rerun")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::ok;
use std::collections::{BTreeMap, BTreeSet};

#[test]
fn demo_recording_decodes_with_rerun_crates() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("demo.rrd");
    let out = dir.path().join("demo");
    ok(&[
        "demo",
        "--map",
        "data/helsinki.osm.pbf",
        "--paths",
        "2",
        "--length-m",
        "300",
        "--seed",
        "4",
        "--out",
        out.to_str().unwrap(),
        "--rerun",
        rrd.to_str().unwrap(),
    ]);
    let file = std::io::BufReader::new(std::fs::File::open(&rrd).unwrap());
    let mut entities = BTreeSet::new();
    // Most instances in one component column of a `matched_landmarks` chunk.
    let mut matched_points = 0;
    // entity → distinct values on the `step` timeline
    let mut steps: BTreeMap<String, BTreeSet<i64>> = BTreeMap::new();
    for msg in re_log_encoding::DecoderApp::decode_eager(file).unwrap() {
        if let re_log_types::LogMsg::ArrowMsg(_, arrow) = msg.unwrap() {
            let chunk = re_chunk::Chunk::from_arrow_msg(&arrow).unwrap();
            let path = chunk.entity_path().to_string();
            if path.starts_with("/loci/") && path.ends_with("/matched_landmarks") {
                for a in chunk.components().list_arrays() {
                    let o = a.value_offsets();
                    matched_points = matched_points.max(o[o.len() - 1] - o[0]);
                }
            }
            if let Some(col) = chunk.timelines().get(&"step".into()) {
                steps
                    .entry(path.clone())
                    .or_default()
                    .extend(col.times_raw().iter().copied());
            }
            entities.insert(path);
        }
    }
    for e in [
        "/map/landmarks/points",
        "/map/landmarks/polylines",
        "/geo/landmarks",
        "/loci/paths/0/belief",
        "/loci/paths/1/estimate",
        "/coarse/paths/0/truth_trail",
        "/loci-baseline/paths/1/mass_within_100m",
        "/odometry/paths/0/error_m",
        "/loci/paths/0/annotations",
        "/loci/paths/0/matched_landmarks",
        "/geo/loci/paths/0/truth",
    ] {
        assert!(entities.contains(e), "{e} missing; have {entities:?}");
    }
    // Every step of every path is on the timeline: the steps of path 0 from its CSV.
    let csv = std::fs::read_to_string(out.join("loci/steps.csv")).unwrap();
    // (The prior's row, step −1, is not logged: the timeline holds the observed steps.)
    let path0_steps = csv
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("0,") && !l.starts_with("0,-1,"))
        .count();
    assert!(path0_steps > 10);
    for m in ["loci", "loci-baseline", "coarse", "odometry"] {
        let s = &steps[&format!("/{m}/paths/0/mass_within_50m")];
        assert_eq!(s.len(), path0_steps, "{m}");
        assert_eq!(*s.iter().next().unwrap(), 0);
    }
    assert_eq!(steps["/loci/paths/0/belief"].len(), path0_steps);
    // The annotations' matches are drawn at map landmarks.
    assert!(matched_points > 0, "no matched landmark was logged");
}
