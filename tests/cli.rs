//! End-to-end tests of the `loci` binary on the bundled Helsinki extract, including the
//! bad-input contract: a clear error naming the file and what is wrong, a non-zero exit code,
//! and no output file left behind.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
mod common;
use common::{fails, loci, ok};

fn pbf() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/helsinki.osm.pbf")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The counts were computed independently with pyosmium by
/// `tests/fixtures/helsinki_counts.py` (a separate implementation of the selection rules on
/// a different PBF decoder) and committed as `tests/fixtures/helsinki-expected.json`.
#[test]
fn helsinki_map_counts_match_the_independent_count() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("h.lmap");
    ok(&["map", "build", s(&pbf()), "-o", s(&map)]);
    let out = ok(&["map", "stats", s(&map), "--json"]);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        stdout.trim().lines().count(),
        1,
        "exactly one JSON object: {stdout}"
    );
    let got: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let expected: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string("tests/fixtures/helsinki-expected.json").unwrap(),
    )
    .unwrap();
    for key in [
        "landmarks",
        "unique_tag_bundles",
        "points",
        "polylines",
        "polygons",
    ] {
        assert_eq!(got[key], expected[key], "{key}");
    }
    for key in ["area_km2", "patches", "cells"] {
        assert!(got[key].as_f64().unwrap() > 0.0, "{key}");
    }
    // Area of the header box (24.93518..24.95341 E, 60.16416..60.17911 N): ~1.01 km × 1.66 km.
    let area = got["area_km2"].as_f64().unwrap();
    assert!((area - 1.69).abs() < 0.02, "{area}");
    // A lattice of 73 m patches at 36.5 m stride, and cells of a quarter patch on it: 2 per
    // stride plus 2, so that each patch covers exactly 4 × 4 cells.
    assert_eq!(got["patches"], 27 * 45);
    assert_eq!(got["cells"], (2 * 26 + 4) * (2 * 44 + 4));
}

#[test]
fn paths_and_runs_write_their_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("h.lmap");
    let paths = dir.path().join("p.json");
    let out = dir.path().join("run");
    ok(&["map", "build", s(&pbf()), "-o", s(&map)]);
    ok(&[
        "paths",
        "--map",
        s(&map),
        "-o",
        s(&paths),
        "--count",
        "6",
        "--length-m",
        "1000",
    ]);
    ok(&[
        "run",
        "--map",
        s(&map),
        "--paths",
        s(&paths),
        "-o",
        s(&out),
        "--observations",
        "oracle",
    ]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["paths"], 6);
    // A 50 m position fix localises: the final error is a fraction of the fix's σ.
    let fe = summary["final_error_m"]["mean"].as_f64().unwrap();
    assert!(fe < 30.0, "final error {fe}");
    let csv = std::fs::read_to_string(out.join("paths.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);
    assert!(csv.starts_with("path_id,steps,length_m,final_error_m,edc_25_m,edc_50_m,edc_100_m"));
    let steps = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    // A header, then per path the prior's row (step −1) and one row per pose.
    assert_eq!(steps.lines().count(), 1 + 6 * (1 + 101));
    assert!(steps.lines().nth(1).unwrap().starts_with("0,-1,0,"));
    // paths.csv's EDC columns are the right-endpoint sums over steps.csv's post-observation
    // rows (the acceptance check's rule), to 1e-6 relative.
    let mut rows: std::collections::BTreeMap<usize, Vec<(f64, [f64; 3])>> = Default::default();
    for line in steps.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f[1] == "-1" {
            continue;
        }
        let m = [f[3], f[4], f[5]].map(|x| x.parse::<f64>().unwrap());
        rows.entry(f[0].parse().unwrap())
            .or_default()
            .push((f[2].parse().unwrap(), m));
    }
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let r = &rows[&f[0].parse::<usize>().unwrap()];
        for (i, col) in [4, 5, 6].into_iter().enumerate() {
            let want: f64 = r
                .windows(2)
                .map(|w| (1.0 - w[1].1[i]) * (w[1].0 - w[0].0))
                .sum();
            let got: f64 = f[col].parse().unwrap();
            assert!(
                (got - want).abs() <= 1e-6 * want.abs().max(1e-9),
                "path {}: edc column {col} {got} vs {want}",
                f[0]
            );
        }
    }
    assert!(
        std::fs::read_to_string(out.join("mass_within.svg"))
            .unwrap()
            .starts_with("<svg")
    );
}

#[test]
fn bad_pbf_files_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(pbf()).unwrap();
    let cut = dir.path().join("cut.osm.pbf");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let map = dir.path().join("m.lmap");
    let err = fails(&["map", "build", s(&cut), "-o", s(&map)]);
    assert!(
        err.contains("cut.osm.pbf") && err.contains("truncated"),
        "{err}"
    );
    assert!(!map.exists());

    let mut garbled = bytes.clone();
    for b in &mut garbled[2000..6000] {
        *b ^= 0x5a;
    }
    let bad = dir.path().join("garbled.osm.pbf");
    std::fs::write(&bad, &garbled).unwrap();
    let err = fails(&["map", "build", s(&bad), "-o", s(&map)]);
    assert!(err.contains("garbled.osm.pbf"), "{err}");
    assert!(!map.exists());

    let with_bbox = |bbox: &str| fails(&["map", "build", s(&pbf()), "-o", s(&map), "--bbox", bbox]);
    // A region with no data: the Gulf of Bothnia.
    let err = with_bbox("20.0,62.0,20.1,62.1");
    assert!(err.contains("no landmarks in region"), "{err}");
    assert!(!map.exists());
    let err = with_bbox("25,60,24,61");
    assert!(err.contains("--bbox"), "{err}");
    // Nothing but the inputs is left in the directory.
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(left.len(), 2);
}

#[test]
fn bad_maps_trajectories_and_paths_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("h.lmap");
    ok(&["map", "build", s(&pbf()), "-o", s(&map)]);

    let mut bytes = std::fs::read(&map).unwrap();
    bytes[8] = 7;
    let v7 = dir.path().join("v7.lmap");
    std::fs::write(&v7, &bytes).unwrap();
    let err = fails(&["map", "stats", s(&v7)]);
    assert!(
        err.contains("v7.lmap") && err.contains("version 7"),
        "{err}"
    );

    let csv = dir.path().join("traj.csv");
    std::fs::write(
        &csv,
        "lat,lon\n60.170,24.940\n60.171,24.941\nnorth,24.942\n",
    )
    .unwrap();
    let out = dir.path().join("windows.json");
    let err = fails(&[
        "paths",
        "--map",
        s(&map),
        "-o",
        s(&out),
        "--trajectory",
        s(&csv),
    ]);
    assert!(err.contains("traj.csv") && err.contains("row 3"), "{err}");
    assert!(!out.exists());

    // Paths made for this map, then moved off its grid.
    let paths = dir.path().join("p.json");
    ok(&[
        "paths",
        "--map",
        s(&map),
        "-o",
        s(&paths),
        "--count",
        "2",
        "--length-m",
        "500",
    ]);
    let mut set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&paths).unwrap()).unwrap();
    set["paths"][1]["positions_m"][3] = serde_json::json!([50000.0, 0.0]);
    let off = dir.path().join("off.json");
    std::fs::write(&off, set.to_string()).unwrap();
    let run_out = dir.path().join("run");
    let err = fails(&[
        "run",
        "--map",
        s(&map),
        "--paths",
        s(&off),
        "-o",
        s(&run_out),
    ]);
    assert!(
        err.contains("off.json") && err.contains("path 1 pose 3"),
        "{err}"
    );
    assert!(!run_out.exists());
}

/// The simulator's annotations written to the annotation format and replayed give exactly
/// the metrics of the simulator run; a panorama missing from the file is an error unless
/// `--missing-annotations empty`.
#[test]
fn simulated_annotations_replay_identically_and_missing_ones_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_owned();
    let (map, paths, ann, gap_file) = (p("h.lmap"), p("p.json"), p("ann.jsonl"), p("gap.jsonl"));
    let (sim_out, replay_out, gap_out) = (p("sim"), p("replay"), p("gap"));
    ok(&["map", "build", s(&pbf()), "-o", &map]);
    ok(&[
        "paths",
        "--map",
        &map,
        "-o",
        &paths,
        "--count",
        "3",
        "--length-m",
        "600",
    ]);
    ok(&["simulate", "--map", &map, "--paths", &paths, "-o", &ann]);
    let run = |out: &str, extra: &[&str]| {
        let mut a = vec![
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "--observations",
            "msm",
            "-o",
            out,
        ];
        a.extend_from_slice(extra);
        loci(&a)
    };
    assert!(run(&sim_out, &[]).status.success());
    assert!(
        run(
            &replay_out,
            &["--extractor", "replay", "--annotations", &ann]
        )
        .status
        .success()
    );
    let read = |d: &str| std::fs::read_to_string(Path::new(d).join("steps.csv")).unwrap();
    assert_eq!(read(&sim_out), read(&replay_out));
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&sim_out).join("summary.json")).unwrap(),
    )
    .unwrap();
    assert!(summary["config"]["observed_steps"].as_u64().unwrap() > 100);

    // Drop the first record: its panorama is now missing.
    let text = std::fs::read_to_string(&ann).unwrap();
    let rest: String = text.lines().skip(1).map(|l| format!("{l}\n")).collect();
    std::fs::write(&gap_file, rest).unwrap();
    let out = run(
        &gap_out,
        &["--extractor", "replay", "--annotations", &gap_file],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("gap.jsonl") && err.contains("path0-step0"),
        "{err}"
    );
    let out = run(
        &gap_out,
        &[
            "--extractor",
            "replay",
            "--annotations",
            &gap_file,
            "--missing-annotations",
            "empty",
        ],
    );
    assert!(out.status.success());

    // σ fitting on the labelled file prints both fits.
    let out = ok(&[
        "fit-sigma",
        "--map",
        &map,
        "--extractor",
        "replay",
        "--annotations",
        &ann,
        "--json",
    ]);
    let fit: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    let all = fit["sigma_l"].as_f64().unwrap();
    let nz = fit["sigma_l_excluding_zero"].as_f64().unwrap();
    assert!(nz > 0.0 && nz < all && all < 1.0, "{fit}");
}
