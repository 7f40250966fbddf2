//! Trajectories out and runs compared (issue 19): `steps.csv` carries the mean, mode and
//! true positions (metres and lat/lon), `loci export-trajectory` writes them as TUM and
//! KITTI files evo reads, and `loci compare` tabulates two runs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::ok;
use std::path::Path;

fn steps(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &header[9..],
        [
            "mean_x_m",
            "mean_y_m",
            "mode_x_m",
            "mode_y_m",
            "true_x_m",
            "true_y_m",
            "mean_lat_deg",
            "mean_lon_deg",
            "mode_lat_deg",
            "mode_lon_deg",
            "true_lat_deg",
            "true_lon_deg",
            "time_s"
        ]
    );
    lines
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

#[test]
fn trajectories_export_to_tum_and_kitti_and_runs_compare() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 3, 300.0, 8);
    let d = |n: &str| tmp.path().join(n).display().to_string();
    ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &d("msm"),
        "--observations",
        "msm",
    ]);
    ok(&["run", "--map", &map, "--paths", &paths, "-o", &d("odo")]);
    let rows = steps(Path::new(&d("msm")));
    // The true positions in lat/lon are the path file's.
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&paths).unwrap()).unwrap();
    let f = |s: &str| s.parse::<f64>().unwrap();
    for r in rows.iter().filter(|r| r[1] != "-1") {
        let (id, k) = (
            r[0].parse::<usize>().unwrap(),
            r[1].parse::<usize>().unwrap(),
        );
        let ll = &set["paths"][id]["latlon_deg"][k];
        assert!((f(&r[19]) - ll[0].as_f64().unwrap()).abs() < 1e-9, "{r:?}");
        assert!((f(&r[20]) - ll[1].as_f64().unwrap()).abs() < 1e-9, "{r:?}");
        let xy = &set["paths"][id]["positions_m"][k];
        assert_eq!(f(&r[13]), xy[0].as_f64().unwrap());
    }
    // Per-step wall time per stage, beside steps.csv (which stays deterministic): a row per
    // observed step, the stages inside the step's total, the expert named in timing.json.
    let text = std::fs::read_to_string(tmp.path().join("msm/timings.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "path_id,step,extract_s,experts_s,fusion_s,cells_s,filter_update_s,metrics_s,logging_s,filter_predict_s,step_s"
    );
    let timed: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(timed.len(), rows.iter().filter(|r| r[1] != "-1").count());
    for t in &timed {
        let parts: f64 = t[2..10].iter().sum();
        assert!(t[2..].iter().all(|v| *v >= 0.0) && parts <= t[10], "{t:?}");
    }
    assert!(timed.iter().any(|t| t[3] > 0.0), "no expert time recorded");
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("msm/timing.json")).unwrap())
            .unwrap();
    assert_eq!(timing["timed_steps"], timed.len());
    let stages = timing["per_step_s"].as_object().unwrap();
    assert!(
        stages.keys().any(|k| k.starts_with("expert:msm")),
        "{stages:?}"
    );
    assert!(stages["step"].as_f64().unwrap() > 0.0);
    ok(&[
        "export-trajectory",
        &d("msm"),
        "--format",
        "tum",
        "-o",
        &d("tum"),
    ]);
    ok(&[
        "export-trajectory",
        &d("msm"),
        "--format",
        "kitti",
        "-o",
        &d("kitti"),
        "--estimate",
        "mode",
    ]);
    for id in 0..3 {
        let of = |r: &Vec<String>| r[0] == id.to_string() && r[1] != "-1";
        let mine: Vec<&Vec<String>> = rows.iter().filter(|r| of(r)).collect();
        let read = |p: String| -> Vec<Vec<f64>> {
            std::fs::read_to_string(p)
                .unwrap()
                .lines()
                .map(|l| l.split(' ').map(f).collect())
                .collect()
        };
        let est = read(d(&format!("tum/est_{id}.tum")));
        let gt = read(d(&format!("tum/gt_{id}.tum")));
        assert_eq!(est.len(), mine.len());
        for ((e, g), r) in est.iter().zip(&gt).zip(&mine) {
            // t x y z qx qy qz qw: time = distance, the mean and the truth, identity rotation.
            assert_eq!(e.len(), 8);
            assert_eq!(e[0], f(&r[2]));
            assert_eq!((e[1], e[2]), (f(&r[9]), f(&r[10])));
            assert_eq!((g[1], g[2]), (f(&r[13]), f(&r[14])));
            assert_eq!(&e[3..], [0.0, 0.0, 0.0, 0.0, 1.0]);
        }
        let kest = read(d(&format!("kitti/est_{id}.kitti")));
        let times = read(d(&format!("kitti/times_{id}.txt")));
        assert_eq!(kest.len(), mine.len());
        for ((k, t), r) in kest.iter().zip(&times).zip(&mine) {
            // 3×4 [R|t] row-major with the mode.
            assert_eq!(k.len(), 12);
            assert_eq!((k[3], k[7], k[11]), (f(&r[11]), f(&r[12]), 0.0));
            assert_eq!((k[0], k[5], k[10]), (1.0, 1.0, 1.0));
            assert_eq!(t[0], f(&r[2]));
        }
    }
    // Two runs in one table.
    let out = ok(&[
        "compare",
        &d("msm"),
        &d("odo"),
        "-o",
        &d("cmp"),
        "--labels",
        "loci,odometry",
    ]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("| loci | 3 |"));
    let csv = std::fs::read_to_string(d("cmp/compare.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "label",
        "edc_100_m_mean",
        "edc_100_m_ci95",
        "final_error_m_mean",
    ] {
        assert!(header.contains(&col), "{header:?}");
    }
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2);
    assert_eq!(
        (rows[0][col("label")], rows[1][col("label")]),
        ("loci", "odometry")
    );
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&d("msm")).join("summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        f(rows[0][col("edc_100_m_mean")]),
        summary["edc_100_m"]["mean"].as_f64().unwrap()
    );
    for f in [
        "compare.md",
        "compare.tex",
        "convergence.svg",
        "convergence.png",
        "convergence.pdf",
    ] {
        assert!(tmp.path().join("cmp").join(f).is_file(), "{f}");
    }
    // A folder that is not a run is named.
    let e = common::fails(&["compare", &d("tum"), "-o", &d("cmp2")]);
    assert!(e.contains("neither a run's output"), "{e}");
    // A file that is not a run's summary is refused, not taken for its folder's runs.
    let e = common::fails(&["compare", &d("msm/timing.json"), "-o", &d("cmp2")]);
    assert!(e.contains("timing.json: not a run's summary.json"), "{e}");
    // Runs over different path sets are marked (path_set column, a warning in the table and
    // on stderr); the same path file is not.
    let same = std::fs::read_to_string(d("cmp/compare.md")).unwrap();
    assert!(!same.contains("different path sets"), "{same}");
    let mut other: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("odo/summary.json")).unwrap()).unwrap();
    for f in other["provenance"]["files"].as_array_mut().unwrap() {
        if f["role"] == "paths" {
            f["fnv1a64"] = "0123456789abcdef".into();
        }
    }
    std::fs::create_dir_all(d("other")).unwrap();
    std::fs::write(d("other/summary.json"), other.to_string()).unwrap();
    let out = ok(&["compare", &d("msm"), &d("other"), "-o", &d("cmp4")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("2 different path sets"), "{err}");
    let md = std::fs::read_to_string(d("cmp4/compare.md")).unwrap();
    assert!(md.contains("2 different path sets"), "{md}");
    let csv = std::fs::read_to_string(d("cmp4/compare.csv")).unwrap();
    assert!(
        csv.lines().next().unwrap().ends_with(",path_set") && csv.contains(",0123456789abcdef\n"),
        "{csv}"
    );
    // export-trajectory wants a finished run (its summary.json) and refuses numbers that are
    // not finite or out of range, naming the file, path and step; nothing is written.
    let e = common::fails(&[
        "export-trajectory",
        &d("tum"),
        "--format",
        "tum",
        "-o",
        &d("x"),
    ]);
    assert!(
        e.contains("no steps.csv") || e.contains("no summary.json"),
        "{e}"
    );
    std::fs::create_dir_all(d("torn")).unwrap();
    for f in ["paths.csv", "steps.csv"] {
        std::fs::copy(d(&format!("msm/{f}")), d(&format!("torn/{f}"))).unwrap();
    }
    let e = common::fails(&[
        "export-trajectory",
        &d("torn"),
        "--format",
        "tum",
        "-o",
        &d("x"),
    ]);
    assert!(e.contains("no summary.json"), "{e}");
    std::fs::copy(d("msm/summary.json"), d("torn/summary.json")).unwrap();
    let steps = std::fs::read_to_string(d("torn/steps.csv")).unwrap();
    let mut lines: Vec<String> = steps.lines().map(str::to_owned).collect();
    let mut cells: Vec<String> = lines[3].split(',').map(str::to_owned).collect();
    let (path, step) = (cells[0].clone(), cells[1].clone());
    cells[9] = "1e308".into();
    lines[3] = cells.join(",");
    std::fs::write(d("torn/steps.csv"), lines.join("\n") + "\n").unwrap();
    let e = common::fails(&[
        "export-trajectory",
        &d("torn"),
        "--format",
        "tum",
        "-o",
        &d("x"),
    ]);
    assert!(
        e.contains("steps.csv")
            && e.contains(&format!("path {path}, step {step}: the mean x is 1e308")),
        "{e}"
    );
    assert!(!Path::new(&d("x")).exists());
    // Experiments sharing a name (one base script) are told apart by their folders.
    for (run, folder) in [("msm", "same-a"), ("odo", "same-b")] {
        let mut s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(tmp.path().join(run).join("summary.json")).unwrap(),
        )
        .unwrap();
        s["config"]["experiment"]["name"] = "city".into();
        std::fs::create_dir_all(tmp.path().join(folder)).unwrap();
        std::fs::write(tmp.path().join(folder).join("summary.json"), s.to_string()).unwrap();
    }
    ok(&["compare", &d("same-a"), &d("same-b"), "-o", &d("cmp3")]);
    let table = std::fs::read_to_string(tmp.path().join("cmp3/compare.csv")).unwrap();
    assert!(
        table.contains("\ncity (same-a),") && table.contains("\ncity (same-b),"),
        "{table}"
    );
}

/// A trajectory with a `time` column: its forward windows keep the recorded times
/// (`times_s` in the path file, `time_s` in steps.csv) and the TUM export uses them; the
/// reversed window has none and exports distance travelled.
#[test]
fn recorded_times_reach_the_tum_export() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, walk) = common::helsinki_map_and_paths(tmp.path(), 1, 400.0, 3);
    let d = |n: &str| tmp.path().join(n).display().to_string();
    // The walk's poses as a recorded trajectory, 2 s apart.
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&walk).unwrap()).unwrap();
    let mut csv = String::from("time,lat,lon\n");
    for (k, ll) in set["paths"][0]["latlon_deg"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        csv += &format!("{},{},{}\n", 1.7e9 + 2.0 * k as f64, ll[0], ll[1]);
    }
    std::fs::write(d("traj.csv"), csv).unwrap();
    ok(&[
        "paths",
        "--map",
        &map,
        "-o",
        &d("windows.json"),
        "--trajectory",
        &d("traj.csv"),
        "--count",
        "2",
        "--length-m",
        "300",
    ]);
    let windows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("windows.json")).unwrap()).unwrap();
    let times = windows["paths"][0]["times_s"].as_array().unwrap();
    assert!(times.len() > 10 && times[0].as_f64().unwrap() >= 1.7e9);
    assert_eq!(windows["paths"][1]["reversed"], true);
    assert!(windows["paths"][1].get("times_s").is_none());
    ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &d("windows.json"),
        "-o",
        &d("run"),
    ]);
    ok(&[
        "export-trajectory",
        &d("run"),
        "--format",
        "tum",
        "-o",
        &d("tum"),
    ]);
    let first_col = |p: String| -> Vec<f64> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(|l| l.split(' ').next().unwrap().parse().unwrap())
            .collect()
    };
    let t0 = first_col(d("tum/est_0.tum"));
    let want: Vec<f64> = times.iter().map(|t| t.as_f64().unwrap()).collect();
    assert_eq!(t0, want);
    assert_eq!(first_col(d("tum/gt_0.tum")), want);
    let t1 = first_col(d("tum/est_1.tum"));
    assert_eq!(t1[0], 0.0);
    assert!(t1.windows(2).all(|w| w[0] < w[1]) && *t1.last().unwrap() < 400.0);
    // steps.csv carries the time (the last column), empty on the reversed window.
    let text = std::fs::read_to_string(d("run/steps.csv")).unwrap();
    assert!(text.lines().next().unwrap().ends_with(",time_s"));
    assert!(
        text.lines()
            .any(|l| l.starts_with("1,") && l.ends_with(','))
    );
}
