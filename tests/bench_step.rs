//! `loci map compose` and `loci bench step` through the binary: the composite's targets and
//! tiles, the benchmarked step being exactly `loci run`'s, and the refusals.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{fails, ok};

#[test]
fn the_benchmarked_step_is_exactly_the_runs() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let out = ok(&[
        "bench",
        "step",
        "--map",
        "data/helsinki.osm.pbf",
        "--panoramas",
        "150",
        "--write-paths",
        &p("paths.json"),
        "--timings",
        &p("timings.csv"),
        "--json",
    ]);
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in [
        "ms_per_step",
        "p95_ms",
        "stages",
        "cells",
        "patches",
        "landmarks",
        "bundles",
        "peak_rss_mb",
        "setup_s",
    ] {
        assert!(!r[k].is_null(), "{k} missing: {r}");
    }
    for s in [
        "extract",
        "expert:wag-sim",
        "expert:msm",
        "fusion",
        "cells",
        "filter_update",
        "metrics",
        "logging",
        "filter_predict",
    ] {
        assert!(r["stages"][s].as_f64().unwrap() >= 0.0, "stage {s}: {r}");
        assert!(
            r["stages_p95"][s].as_f64().unwrap() >= r["stages"][s].as_f64().unwrap(),
            "stage {s}: {r}"
        );
    }
    // What no stage holds is reported, and is small (the stages are the step).
    let rest = r["stages"]["remainder"].as_f64().unwrap();
    assert!(rest.abs() < 0.5 * r["ms_per_step"].as_f64().unwrap(), "{r}");
    // --timings: one row per timed step, its stages and the total, which the stages and the
    // remainder add up to.
    let csv = std::fs::read_to_string(dir.path().join("timings.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.first(), Some(&"step"));
    assert_eq!(header.last(), Some(&"total"));
    assert!(header.contains(&"expert:msm") && header.contains(&"remainder"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 150);
    for row in &rows {
        let parts: f64 = row[1..row.len() - 1].iter().sum();
        assert!((parts - row[row.len() - 1]).abs() < 1e-2, "{row:?}");
    }
    assert_eq!(r["landmarks"], 9039);
    assert_eq!(r["panoramas"], 150);
    // The same walks through `loci run`: identical final errors, bit for bit.
    ok(&["map", "build", "data/helsinki.osm.pbf", "-o", &p("h.lmap")]);
    ok(&[
        "run",
        "--map",
        &p("h.lmap"),
        "--paths",
        &p("paths.json"),
        "--observations",
        "wag-sim,msm",
        "-o",
        &p("run"),
    ]);
    let csv = std::fs::read_to_string(dir.path().join("run/paths.csv")).unwrap();
    let run: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    let bench: Vec<f64> = r["final_error_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(run.len(), 2);
    assert_eq!(bench, run);
    // A map without roads is named.
    let err = fails(&[
        "bench",
        "step",
        "--map",
        "osm/tests/fixtures/no-landmarks.osm.pbf",
    ]);
    assert!(
        err.contains("no road") || err.contains("no landmarks"),
        "{err}"
    );
}

#[test]
fn compose_reaches_its_targets_with_tiles_that_do_not_overlap() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    ok(&[
        "map",
        "compose",
        "--target-km2",
        "320",
        "--target-landmarks",
        "60000",
        "--target-bundles",
        "12000",
        "-o",
        &p("c.lmap"),
    ]);
    let stats: serde_json::Value =
        serde_json::from_slice(&ok(&["map", "stats", &p("c.lmap"), "--json"]).stdout).unwrap();
    assert!(stats["area_km2"].as_f64().unwrap() >= 320.0, "{stats}");
    assert!(stats["landmarks"].as_u64().unwrap() >= 60_000);
    assert!(stats["unique_tag_bundles"].as_u64().unwrap() >= 12_000);
    let tiles: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("c.tiles.json")).unwrap())
            .unwrap();
    let sum: u64 = tiles.iter().map(|t| t["landmarks"].as_u64().unwrap()).sum();
    assert_eq!(sum, stats["landmarks"].as_u64().unwrap());
    let e = |t: &serde_json::Value, i: usize| t["extent_m"][i].as_f64().unwrap();
    for (i, a) in tiles.iter().enumerate() {
        for b in &tiles[i + 1..] {
            let apart = e(a, 2) <= e(b, 0)
                || e(b, 2) <= e(a, 0)
                || e(a, 3) <= e(b, 1)
                || e(b, 3) <= e(a, 1);
            assert!(apart, "{a} overlaps {b}");
        }
    }
    // A target beyond the machine's memory is refused up front with the estimate.
    let err = fails(&[
        "map",
        "compose",
        "--target-km2",
        "90000",
        "--target-landmarks",
        "900000000",
        "-o",
        &p("huge.lmap"),
    ]);
    assert!(err.contains("needs about") && err.contains("GB"), "{err}");
    assert!(!dir.path().join("huge.lmap").exists());
}
