//! `loci demo --rerun FILE.rrd` writes a recording that Rerun's own decoder reads back: the
//! map entities, one entity tree per method and path, and one logged step per path step on
//! the `step` timeline, and the blueprint (layout) that goes with it.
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
    // The blueprint store's strings (view names, query expressions), and whether it was
    // activated.
    let (mut blueprint, mut activated) = (String::new(), false);
    for msg in re_log_encoding::DecoderApp::decode_eager(file).unwrap() {
        let msg = msg.unwrap();
        if let re_log_types::LogMsg::BlueprintActivationCommand(cmd) = &msg {
            activated |= cmd.make_active;
        }
        if let re_log_types::LogMsg::ArrowMsg(store, arrow) = msg {
            let chunk = re_chunk::Chunk::from_arrow_msg(&arrow).unwrap();
            if store.is_blueprint() {
                use re_chunk::external::arrow::array::StringArray;
                for a in chunk.components().list_arrays() {
                    if let Some(s) = a.values().as_any().downcast_ref::<StringArray>() {
                        for text in s.iter().flatten() {
                            blueprint.push_str(text);
                            blueprint.push('\n');
                        }
                    }
                }
                continue;
            }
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
    // The layout: a map tab per method, the three time series over every method's paths,
    // the annotations; sent and activated.
    assert!(activated, "no blueprint activation in the recording");
    for text in [
        "loci: map, belief, trajectories (m)",
        "odometry: map, belief, trajectories (m)",
        "map (lat/lon)",
        "probability mass within 50 m",
        "probability mass within 100 m",
        "error of the mean (m)",
        "/loci-baseline/paths/1/mass_within_100m",
        "/coarse/paths/0/error_m",
        "/loci/paths/0/annotations",
        "loci: annotations, path 0",
    ] {
        assert!(blueprint.contains(text), "blueprint lacks {text:?}");
    }
}

/// `--rerun-connect` to a port nothing listens on never stalls the run (issue 19: it hung
/// forever after the flush-timeout warning): the run writes its outputs, warns, and exits by
/// itself. The child is killed after 120 s so a regression fails instead of hanging CI.
#[test]
fn a_viewer_that_is_not_there_never_stalls_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 1, 100.0, 2);
    // A loopback port that was just free: nothing listens on it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let out = dir.path().join("out");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_loci"))
        .args([
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            out.to_str().unwrap(),
            "--rerun-connect",
            &format!("rerun+http://127.0.0.1:{port}/proxy"),
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > std::time::Duration::from_secs(120) {
            child.kill().unwrap();
            panic!("`loci run --rerun-connect` with no viewer still running after 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "{err}");
    assert!(err.contains("warning: Rerun recording"), "{err}");
    assert!(out.join("summary.json").exists());
}

/// A recording has a size budget (`--rerun-max-mb`): past it, steps are not logged and the
/// run says so once; the recording is smaller than the unbudgeted one.
#[test]
fn a_recording_stops_at_its_size_budget() {
    let dir = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 2, 300.0, 6);
    let record = |name: &str, extra: &[&str]| {
        let rrd = dir.path().join(format!("{name}.rrd"));
        let out = dir.path().join(name);
        let mut args = vec![
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            out.to_str().unwrap(),
            "--rerun",
            rrd.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = ok(&args);
        (
            std::fs::metadata(&rrd).unwrap().len(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (full, err) = record("full", &[]);
    assert!(!err.contains("budget"), "{err}");
    let (small, err) = record("small", &["--rerun-max-mb", "0.05"]);
    assert!(
        err.contains("reached its budget of 0.05 MB (--rerun-max-mb)"),
        "{err}"
    );
    assert!(small < full, "{small} bytes with a budget, {full} without");
}
