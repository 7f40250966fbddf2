//! Far-field landmarks end to end on a real map (docs/far-field.md): the simulator's far
//! reports through `loci run`, the MSM expert alone vs MSM × the far-field expert on the same
//! paths, the same near annotations and the same odometry.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::ok;

/// `a` then `b`.
fn cat<'a>(a: &[&'a str], b: &[&'a str]) -> Vec<&'a str> {
    a.iter().chain(b).copied().collect()
}

fn summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// `loci run` on `map` and `paths` into `out` with `extra` flags; returns `out`.
fn run_into(map: &str, paths: &str, out: std::path::PathBuf, extra: &[&str]) -> std::path::PathBuf {
    let o = out.to_str().unwrap().to_owned();
    ok(&cat(
        &["run", "--map", map, "--paths", paths, "-o", &o],
        extra,
    ));
    out
}

fn steps_of(dir: &std::path::Path) -> String {
    std::fs::read_to_string(dir.join("steps.csv")).unwrap()
}

#[test]
fn far_field_localization_on_a_real_map_beats_near_only() {
    let dir = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 12, 1500.0, 7);
    let run = |name: &str, extra: &[&str]| run_into(&map, &paths, dir.path().join(name), extra);
    let near_dir = run("near", &["--observations", "msm", "--sim-far"]);
    let (near, far) = (
        summary(&near_dir),
        summary(&run("far", &["--observations", "msm,bearing", "--sim-far"])),
    );
    // The near annotations are the same with far reports on: MSM alone equals the run
    // without them, step for step.
    let plain = run("plain", &["--observations", "msm"]);
    assert_eq!(steps_of(&near_dir), steps_of(&plain));
    let m = |s: &serde_json::Value, k: &str| s[k]["mean"].as_f64().unwrap();
    eprintln!(
        "near-only: EDC100 {:.1} m, EDC50 {:.1} m, final {:.1} m; with far: {:.1}, {:.1}, {:.1}",
        m(&near, "edc_100_m"),
        m(&near, "edc_50_m"),
        m(&near, "final_error_m"),
        m(&far, "edc_100_m"),
        m(&far, "edc_50_m"),
        m(&far, "final_error_m")
    );
    assert!(m(&far, "edc_50_m") < m(&near, "edc_50_m"));
    assert!(m(&far, "edc_100_m") < m(&near, "edc_100_m"));
    // The far run used the far-field expert.
    assert!(
        far["config"]["experiment"]["experts"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["type"] == "bearing")
    );
}

#[test]
fn far_annotations_replay_from_a_file_and_feed_the_fit_and_the_benchmark() {
    let dir = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 4, 800.0, 11);
    let ann = dir.path().join("far.jsonl");
    let ann_s = ann.to_str().unwrap();
    ok(&[
        "simulate",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        ann_s,
        "--sim-far",
    ]);
    let text = std::fs::read_to_string(&ann).unwrap();
    assert!(
        text.contains(r#""range":"far""#) && text.contains("bearing_deg"),
        "no far annotation written"
    );
    let steps = |name: &str, extra: &[&str]| {
        steps_of(&run_into(&map, &paths, dir.path().join(name), extra))
    };
    let replay = ["--extractor", "replay", "--annotations", ann_s];
    // The far-field expert on the replayed file gives the live simulator's steps.
    let live_far = steps("live-far", &["--observations", "msm,bearing", "--sim-far"]);
    let replay_far = steps(
        "replay-far",
        &cat(&["--observations", "msm,bearing"], &replay),
    );
    assert_eq!(live_far, replay_far);
    // `--observations msm` alone ignores the file's far annotations: the near-only run.
    let replay_msm = steps("replay-msm", &cat(&["--observations", "msm"], &replay));
    assert_eq!(replay_msm, steps("live-msm", &["--observations", "msm"]));
    assert_ne!(replay_msm, replay_far);
    // κ and the floor from the file's positions.
    let out = ok(&cat(
        &["fit-sigma", "--map", &map, "--expert", "bearing", "--json"],
        &replay,
    ));
    let fit: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert!(fit["matched"].as_u64().unwrap() > 0, "{fit}");
    let (kappa, floor) = (
        fit["kappa"].as_f64().unwrap(),
        fit["floor"].as_f64().unwrap(),
    );
    assert!(kappa > 1.0 && floor > 0.0 && floor < 1.0, "{fit}");
    // The benchmark's JSON.
    let out = ok(&[
        "bench",
        "bearing",
        "--map",
        &map,
        "--annotations",
        "3",
        "--json",
    ]);
    let b: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert!(b["ms_per_annotation"].as_f64().unwrap() > 0.0, "{b}");
    assert!(b["far_visible_landmarks"].as_u64().unwrap() > 0, "{b}");
    assert_eq!(b["annotations"], 3);
}
