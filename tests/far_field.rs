//! Far-field landmarks end to end on a real map (docs/far-field.md): the simulator's far
//! reports through `loci run`, the MSM expert alone vs MSM × the far-field expert on the same
//! paths, the same near annotations and the same odometry.

mod common;

use common::ok;

fn summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn far_field_localization_on_a_real_map_beats_near_only() {
    let dir = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 12, 1500.0, 7);
    let run = |name: &str, observations: &str| {
        let out = dir.path().join(name);
        ok(&[
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            out.to_str().unwrap(),
            "--observations",
            observations,
            "--sim-far",
        ]);
        summary(&out)
    };
    let near = run("near", "msm");
    let far = run("far", "msm,bearing");
    // The near annotations are the same with far reports on: MSM alone equals the run
    // without them, step for step.
    let plain = dir.path().join("plain");
    ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        plain.to_str().unwrap(),
        "--observations",
        "msm",
    ]);
    let steps = |d: &std::path::Path| std::fs::read_to_string(d.join("steps.csv")).unwrap();
    assert_eq!(steps(&dir.path().join("near")), steps(&plain));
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
