//! The paper's key ablations on the bundled Helsinki extract, end to end through the binary:
//! instance-level semantics — with the shipped learned matcher (`loci-landmarks-only`) and
//! with the tag-similarity matcher (`loci-baseline`) — must converge clearly faster than
//! coarse classes (`coarse`) and than odometry alone; and Table IV's structure: the image
//! expert multiplied with LOCI's MSM expert (`loci`) beats the image expert alone (`wag`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use std::process::Command;

#[test]
fn loci_converges_faster_than_coarse_classes_and_odometry_on_helsinki() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_loci"))
        .args([
            "demo",
            "--map",
            "data/helsinki.osm.pbf",
            "--paths",
            "12",
            "--length-m",
            "1500",
            "--seed",
            "1",
            "--out",
        ])
        .arg(dir.path())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("EDC100"), "{stdout}");
    // This reduced configuration is a committed result summary (docs/results/README.md): the
    // run reproduces it exactly, every method's metrics, paired differences and the
    // provenance of its observations.
    let collected = Command::new("python3")
        .arg("scripts/results.py")
        .arg("collect")
        .arg(dir.path())
        .args(["demo-helsinki-test", "--command", "test", "-o", "-"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        collected.status.success(),
        "{}",
        String::from_utf8_lossy(&collected.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&collected.stdout).unwrap();
    let want: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("docs/results/demo-helsinki-test.json"),
        )
        .unwrap(),
    )
    .unwrap();
    for key in [
        "methods",
        "map",
        "paths",
        "length_m",
        "seed",
        "sim_style",
        "reference",
    ] {
        assert_eq!(
            got[key], want[key],
            "docs/results/demo-helsinki-test.json `{key}` no longer reproduces (regenerate it with the command it records)"
        );
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    let edc = |m: &str, k: &str| s["methods"][m][k]["mean"].as_f64().unwrap();
    let (loci, coarse, odo) = (
        edc("loci-landmarks-only", "edc_100_m"),
        edc("coarse", "edc_100_m"),
        edc("odometry", "edc_100_m"),
    );
    // Seeds 1–3 gave loci/coarse ratios of 0.44–0.50 when this test was written.
    assert!(
        loci < 0.75 * coarse,
        "EDC100 loci {loci} vs coarse {coarse}"
    );
    assert!(loci < 0.1 * odo, "EDC100 loci {loci} vs odometry {odo}");
    assert!(edc("loci-landmarks-only", "edc_50_m") < edc("coarse", "edc_50_m"));
    let baseline = edc("loci-baseline", "edc_100_m");
    assert!(
        baseline < 0.75 * coarse,
        "EDC100 loci-baseline {baseline} vs coarse {coarse}"
    );
    assert!(edc("loci-landmarks-only", "final_error_m") < 0.2 * edc("odometry", "final_error_m"));
    // Table IV's structure: the product of experts beats either alone (seed 1: wag 55 m,
    // wag+coarse 13 m, loci 5 m, loci-landmarks-only 22 m when this test was written).
    let (wag, full) = (edc("wag", "edc_100_m"), edc("loci", "edc_100_m"));
    assert!(full < 0.5 * wag, "EDC100 loci {full} vs wag {wag}");
    assert!(
        full < loci,
        "EDC100 loci {full} vs loci-landmarks-only {loci}"
    );
    assert!(edc("wag+coarse", "edc_100_m") < wag);
    // The documented shape of summary.json.
    // The particle filter on the same observations localizes too.
    assert!(edc("loci-particles", "edc_100_m") < 0.5 * edc("odometry", "edc_100_m"));
    assert_eq!(
        s["config"]["experiments"]["loci-particles"]["filter"]["type"],
        "particle"
    );
    for m in [
        "wag",
        "wag+coarse",
        "loci",
        "loci-particles",
        "loci-landmarks-only",
        "loci-baseline",
        "coarse",
        "odometry",
    ] {
        assert!(s["methods"][m]["edc_100_m"]["ci95"].is_number());
        let curve = s["methods"][m]["mass_within"]["mean"][2]
            .as_array()
            .unwrap();
        assert_eq!(curve.len(), s["distance_m"].as_array().unwrap().len());
        // One schema (issue 19): the entry is the method's own run summary, plus the demo's
        // description and wall time.
        let mut entry = s["methods"][m].clone();
        let extras = entry.as_object_mut().unwrap();
        assert!(extras.remove("description").unwrap().is_string());
        assert!(extras.remove("seconds").unwrap().is_number());
        let own: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(m).join("summary.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(entry, own, "{m}");
        assert!(own["provenance"]["map"].is_object(), "{m}");
    }
    assert_eq!(s["map"]["landmarks"], 9039);
    assert_eq!(s["config"]["paths"], 12);
    for f in [
        "loci/paths.csv",
        "wag/steps.csv",
        "loci-landmarks-only/summary.json",
        "coarse/steps.csv",
        "loci-baseline/paths.csv",
        "odometry/summary.json",
        "convergence.png",
        "convergence.svg",
        "convergence.pdf",
        "compare/compare.md",
        "compare/compare.tex",
    ] {
        assert!(dir.path().join(f).exists(), "{f}");
    }
    // The demo tables its methods with `loci compare`: one row per method, labelled by name.
    let table = std::fs::read_to_string(dir.path().join("compare/compare.csv")).unwrap();
    assert!(table.lines().any(|l| l.starts_with("loci,")), "{table}");
    assert!(table.lines().any(|l| l.starts_with("odometry,")), "{table}");
    // Odometry alone observes nothing: neither real nor simulated.
    let odo: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("odometry/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(odo["evaluation"]["observations"], "none", "{odo}");
    let loci: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("loci/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(loci["evaluation"]["observations"], "simulated");
    // `loci plot` redraws the figure from the summary; a file that is not a summary is an
    // error naming it.
    let svg = dir.path().join("again.svg");
    let out = Command::new(env!("CARGO_BIN_EXE_loci"))
        .arg("plot")
        .arg(dir.path().join("summary.json"))
        .arg("-o")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    for m in [
        "loci-baseline",
        "coarse",
        "odometry",
        "within 50 m",
        "within 100 m",
    ] {
        assert!(text.contains(m), "{m}");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_loci"))
        .arg("plot")
        .arg(dir.path().join("paths.json"))
        .arg("-o")
        .arg(dir.path().join("bad.png"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("not a `loci demo` or `loci run` summary")
    );
    assert!(!dir.path().join("bad.png").exists());
}

#[test]
fn demo_on_a_city_without_landmarks_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_loci"))
        .args([
            "demo",
            "--map",
            "osm/tests/fixtures/no-landmarks.osm.pbf",
            "--out",
        ])
        .arg(dir.path())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no-landmarks.osm.pbf") && err.contains("no landmarks in region"),
        "{err}"
    );
}

/// One experiment, four front ends: the demo's methods, the same runs from flags, from Lua
/// scripts and from the JSON configurations the demo records give byte-identical steps.
#[test]
fn the_demo_flags_lua_and_json_front_ends_give_identical_runs() {
    let dir = tempfile::tempdir().unwrap();
    let d = |p: &str| dir.path().join(p).display().to_string();
    // The reduced demo into `out`, with `extra` flags.
    let run_demo = |out: &str, extra: &[&str]| {
        let o = d(out);
        let mut args = vec![
            "demo",
            "--map",
            "data/helsinki.osm.pbf",
            "--paths",
            "3",
            "--length-m",
            "600",
            "--seed",
            "2",
            "-o",
            &o,
        ];
        args.extend_from_slice(extra);
        common::ok(&args);
    };
    run_demo("demo", &[]);
    let (map, paths) = (d("demo/map.lmap"), d("demo/paths.json"));
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("demo/summary.json")).unwrap(),
    )
    .unwrap();
    let steps = |p: &str| std::fs::read(dir.path().join(p).join("steps.csv")).unwrap();
    for (method, image, matcher) in [
        ("loci", true, Some("learned")),
        ("wag", true, None),
        ("loci-landmarks-only", false, Some("learned")),
        ("loci-baseline", false, Some("tag-similarity")),
        ("coarse", false, Some("coarse")),
        ("odometry", false, None),
    ] {
        let demo = steps(&format!("demo/{method}"));
        assert!(demo.len() > 100, "{method}");
        // Flags.
        let out = d(&format!("flags-{method}"));
        let mut args = vec![
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            &out,
            "--sim-seed",
            "2",
        ];
        match (image, matcher) {
            (true, Some(m)) => args.extend(["--observations", "wag-sim,msm", "--matcher", m]),
            (true, None) => args.extend(["--observations", "wag-sim"]),
            (false, Some(m)) => args.extend(["--observations", "msm", "--matcher", m]),
            (false, None) => {}
        }
        common::ok(&args);
        assert!(demo == steps(&format!("flags-{method}")), "{method}: flags");
        // Lua.
        let image_expert = if image {
            r#"{ type = "wag-sim", seed = 2 }, "#
        } else {
            ""
        };
        let experts = match matcher {
            Some(m) => {
                format!(r#"{{ {image_expert}{{ type = "msm", matcher = {{ type = "{m}" }} }} }}"#)
            }
            None => format!("{{ {image_expert} }}"),
        };
        let script = d(&format!("{method}.lua"));
        std::fs::write(
            &script,
            format!(
                r#"return {{ map = "{map}", paths = "{paths}", output = "{}",
  extractor = {{ type = "simulated", seed = 2 }}, experts = {experts} }}"#,
                d(&format!("lua-{method}"))
            ),
        )
        .unwrap();
        common::ok(&["run", &script]);
        assert!(demo == steps(&format!("lua-{method}")), "{method}: Lua");
        // The resolved configuration the demo recorded, as a JSON experiment file.
        let mut config = summary["config"]["experiments"][method].clone();
        config["output"] = serde_json::json!(d(&format!("json-{method}")));
        let json = d(&format!("{method}.json"));
        std::fs::write(&json, serde_json::to_string_pretty(&config).unwrap()).unwrap();
        common::ok(&["run", &json]);
        assert!(demo == steps(&format!("json-{method}")), "{method}: JSON");
        // The flags' printed configuration is the demo's (up to the output folder and name).
        let mut printed: serde_json::Value =
            serde_json::from_slice(&common::ok(&[&args[..], &["--print-config"]].concat()).stdout)
                .unwrap();
        printed["output"] = config["output"].clone();
        printed["name"] = config["name"].clone();
        assert_eq!(printed, config, "{method}: printed configuration");
    }
    // The demo's methods run together (sharing one extraction and one scoring per expert
    // configuration per pose); a subset chosen with --methods, and each method alone, gives
    // the full demo's steps, bit for bit.
    run_demo("subset", &["--methods", "loci-particles,coarse"]);
    run_demo("alone", &["--methods", "loci-landmarks-only"]);
    for (dir, method) in [
        ("subset", "loci-particles"),
        ("subset", "coarse"),
        ("alone", "loci-landmarks-only"),
    ] {
        assert!(
            steps(&format!("demo/{method}")) == steps(&format!("{dir}/{method}")),
            "{method} in --methods run `{dir}`"
        );
    }
    assert!(!dir.path().join("subset/loci").exists());
    let timing: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("subset/timing.json")).unwrap(),
    )
    .unwrap();
    assert!(timing["wall_s"].as_f64().unwrap() >= timing["methods_wall_s"].as_f64().unwrap());
    assert_eq!(timing["paths"], 3);
    let shares = timing["methods_s"].as_object().unwrap();
    assert_eq!(shares.len(), 2);
    let total: f64 = shares.values().map(|v| v.as_f64().unwrap()).sum();
    // The shares split the time the paths took, part of the methods' wall time.
    assert!(total > 0.0 && total <= timing["methods_wall_s"].as_f64().unwrap() + 1e-9);
    let e = common::fails(&["demo", "--methods", "loci,lcoi", "-o", &d("bad")]);
    assert!(
        e.contains("unknown method `lcoi`") && e.contains("loci-landmarks-only"),
        "{e}"
    );
}

/// `--trajectory` with `--protocol paper`: the paths are windows of the recorded trajectory,
/// half forward and half reversed (the paper's protocol for its recorded datasets), the
/// simulators observe the recorded track (allowed in the demo, said in the output), and the
/// summary names the protocol and the trajectory.
#[test]
fn the_demo_on_a_recorded_trajectory_cuts_forward_and_backward_windows() {
    let tmp = tempfile::tempdir().unwrap();
    let (_map, walk) = common::helsinki_map_and_paths(tmp.path(), 1, 900.0, 4);
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&walk).unwrap()).unwrap();
    let mut csv = String::from("lat,lon\n");
    for ll in set["paths"][0]["latlon_deg"].as_array().unwrap() {
        csv += &format!("{},{}\n", ll[0], ll[1]);
    }
    std::fs::write(d("traj.csv"), csv).unwrap();
    let out = common::ok(&[
        "demo",
        "--map",
        "data/helsinki.osm.pbf",
        "--trajectory",
        &d("traj.csv"),
        "--protocol",
        "paper",
        "--paths",
        "4",
        "--length-m",
        "300",
        "--methods",
        "coarse,odometry",
        "-o",
        &d("demo"),
    ]);
    let printed = String::from_utf8_lossy(&out.stdout);
    assert!(
        printed.contains("windows of the recorded trajectory"),
        "{printed}"
    );
    let paths: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("demo/paths.json")).unwrap()).unwrap();
    let reversed: Vec<bool> = paths["paths"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["reversed"].as_bool().unwrap())
        .collect();
    assert_eq!(reversed.len(), 4);
    assert_eq!(reversed.iter().filter(|&&r| r).count(), 2, "{reversed:?}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("demo/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["config"]["protocol"], "paper");
    assert_eq!(summary["config"]["paths"], 4);
    assert!(
        summary["config"]["trajectory"]
            .as_str()
            .unwrap()
            .ends_with("traj.csv")
    );
    for m in ["coarse", "odometry"] {
        assert!(tmp.path().join("demo").join(m).join("steps.csv").is_file());
    }
    // The trajectory is an input: the output folder may not be it.
    let e = common::fails(&[
        "demo",
        "--map",
        "data/helsinki.osm.pbf",
        "--trajectory",
        &d("traj.csv"),
        "-o",
        &d("traj.csv"),
    ]);
    assert!(e.contains("--trajectory"), "{e}");
}
