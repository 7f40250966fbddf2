//! Honest evaluation end to end (issue 26): the truth gate — only simulators are handed the
//! ground truth and every `summary.json` says where its observations came from and who saw the
//! truth —, the refusal of simulators on recorded paths and the flag that allows them, live
//! panorama encoding with the bundled backbone on real pictures, paired statistics against a
//! hand computation, and `models/fetch.sh` refusing a file whose SHA-256 is not the pinned one.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{fails, ok};
use std::path::Path;

fn summary(dir: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(Path::new(dir).join("summary.json")).unwrap())
        .unwrap()
}

fn strings(v: &serde_json::Value) -> Vec<String> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_owned())
        .collect()
}

/// The poses of the first path of `walk` as a recorded trajectory CSV with panorama ids
/// `img<k>`; returns the number of rows.
fn trajectory_from_walk(walk: &str, csv: &str) -> usize {
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(walk).unwrap()).unwrap();
    let mut text = String::from("lat,lon,id\n");
    let poses = set["paths"][0]["latlon_deg"].as_array().unwrap();
    for (k, ll) in poses.iter().enumerate() {
        text += &format!("{},{},img{k}\n", ll[0], ll[1]);
    }
    std::fs::write(csv, text).unwrap();
    poses.len()
}

/// Two windows (forward and backward) of `length_m` of the trajectory `csv` into `out`.
fn windows_of(map: &str, csv: &str, out: &str, length_m: f64) {
    ok(&[
        "paths",
        "--map",
        map,
        "-o",
        out,
        "--trajectory",
        csv,
        "--count",
        "2",
        "--length-m",
        &length_m.to_string(),
    ]);
}

#[test]
fn truth_reaches_simulators_only_and_every_summary_says_where_observations_came_from() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 2, 300.0, 5);
    let run = |out: &str, p: &str, extra: &[&str]| {
        let mut a = vec!["run", "--map", &map, "--paths", p, "-o", out];
        a.extend_from_slice(extra);
        ok(&a)
    };
    // Simulated observations on simulated walks: the simulators are named.
    run(
        &d("sim"),
        &paths,
        &[
            "--observations",
            "wag-sim,msm",
            "--matcher",
            "tag-similarity",
        ],
    );
    let s = summary(&d("sim"));
    assert_eq!(s["evaluation"]["observations"], "simulated", "{s}");
    assert_eq!(
        strings(&s["evaluation"]["truth_seen_by"]),
        ["extractor:simulated", "experts[1]:wag-sim"]
    );
    assert_eq!(s["evaluation"]["paths"], "random-walk");
    // A start prior hands the filter the true start: recorded as an oracle input.
    run(
        &d("start"),
        &paths,
        &["--observations", "oracle", "--prior", "start"],
    );
    assert_eq!(
        strings(&summary(&d("start"))["evaluation"]["truth_seen_by"]),
        ["experts[1]:oracle", "filter:histogram (start pose)"]
    );

    // Replay sees no truth. Annotations the simulator wrote still count as simulated…
    ok(&[
        "simulate",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &d("sim.jsonl"),
    ]);
    let replay = |out: &str, file: &str| {
        run(
            out,
            &paths,
            &[
                "--observations",
                "msm",
                "--matcher",
                "tag-similarity",
                "--extractor",
                "replay",
                "--annotations",
                file,
            ],
        )
    };
    replay(&d("replay-sim"), &d("sim.jsonl"));
    let s = summary(&d("replay-sim"));
    assert!(strings(&s["evaluation"]["truth_seen_by"]).is_empty(), "{s}");
    assert_eq!(s["evaluation"]["observations"], "simulated");
    // … and the same annotations, not marked as the simulator's (as a VLM run writes them),
    // are real observations; the metrics are the same: replay is exact.
    let unmarked: String = std::fs::read_to_string(d("sim.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("model");
            v.to_string() + "\n"
        })
        .collect();
    std::fs::write(d("vlm.jsonl"), unmarked).unwrap();
    replay(&d("replay-vlm"), &d("vlm.jsonl"));
    let r = summary(&d("replay-vlm"));
    assert_eq!(r["evaluation"]["observations"], "real", "{r}");
    assert!(strings(&r["evaluation"]["truth_seen_by"]).is_empty());
    assert_eq!(r["edc_100_m"], s["edc_100_m"]);
    // Mixed: a simulator beside real annotations.
    run(
        &d("mixed"),
        &paths,
        &[
            "--observations",
            "wag-sim,msm",
            "--matcher",
            "tag-similarity",
            "--extractor",
            "replay",
            "--annotations",
            &d("vlm.jsonl"),
        ],
    );
    let m = summary(&d("mixed"));
    assert_eq!(m["evaluation"]["observations"], "mixed", "{m}");
    assert_eq!(
        strings(&m["evaluation"]["truth_seen_by"]),
        ["experts[1]:wag-sim"]
    );
    // `loci compare` shows where each row's observations came from.
    ok(&[
        "compare",
        &d("sim"),
        &d("replay-vlm"),
        "-o",
        &d("cmp"),
        "--labels",
        "sim,vlm",
    ]);
    let csv = std::fs::read_to_string(d("cmp/compare.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "observations").unwrap();
    let obs: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap())
        .collect();
    assert_eq!(obs, ["simulated", "real"]);

    // Recorded paths: simulators are refused unless allowed, naming the flag.
    let rows = trajectory_from_walk(&paths, &d("traj.csv"));
    assert!(rows > 20);
    windows_of(&map, &d("traj.csv"), &d("windows.json"), 150.0);
    for obs in ["wag-sim", "msm", "oracle"] {
        let err = fails(&[
            "run",
            "--map",
            &map,
            "--paths",
            &d("windows.json"),
            "-o",
            &d("refused"),
            "--observations",
            obs,
        ]);
        assert!(
            err.contains("--allow-simulated-on-recorded") && err.contains("windows.json"),
            "{obs}: {err}"
        );
        assert!(!Path::new(&d("refused")).exists());
    }
    run(
        &d("allowed"),
        &d("windows.json"),
        &["--observations", "wag-sim", "--allow-simulated-on-recorded"],
    );
    let a = summary(&d("allowed"));
    assert_eq!(
        strings(&a["evaluation"]["truth_seen_by"]),
        ["experts[1]:wag-sim"]
    );
    assert!(
        a["evaluation"]["paths"]
            .as_str()
            .unwrap()
            .starts_with("trajectory")
    );
    assert_eq!(
        a["config"]["experiment"]["allow_simulated_on_recorded"],
        true
    );
    // The same from JSON: the resolved configuration carries the key and runs again.
    let printed = ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &d("windows.json"),
        "-o",
        &d("allowed-json"),
        "--observations",
        "wag-sim",
        "--allow-simulated-on-recorded",
        "--print-config",
    ]);
    std::fs::write(d("allowed.json"), &printed.stdout).unwrap();
    ok(&["run", &d("allowed.json")]);
    assert_eq!(
        summary(&d("allowed-json"))["edc_100_m"],
        summary(&d("allowed"))["edc_100_m"]
    );
    // Real observations on recorded paths need no flag: replay by the trajectory's ids.
    let ids: String = (0..rows)
        .map(|k| format!("{{\"panorama_id\":\"img{k}\",\"annotations\":[]}}\n"))
        .collect();
    std::fs::write(d("empty.jsonl"), ids).unwrap();
    run(
        &d("recorded-real"),
        &d("windows.json"),
        &[
            "--observations",
            "msm",
            "--extractor",
            "replay",
            "--annotations",
            &d("empty.jsonl"),
        ],
    );
    let rr = summary(&d("recorded-real"));
    assert_eq!(rr["evaluation"]["observations"], "real");
    assert!(strings(&rr["evaluation"]["truth_seen_by"]).is_empty());
}

/// `loci compare --paired`: the mean per-path difference, its 1.96·SEM and the wins, equal to
/// the computation by hand from the two runs' paths.csv; runs on other paths are refused.
#[test]
fn paired_differences_equal_the_hand_computation() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 4, 400.0, 2);
    for (out, matcher) in [("a", "tag-similarity"), ("b", "coarse")] {
        ok(&[
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            &d(out),
            "--observations",
            "msm",
            "--matcher",
            matcher,
        ]);
    }
    ok(&["compare", &d("a"), &d("b"), "-o", &d("cmp"), "--paired"]);
    let per_path = |run: &str, col: usize| -> Vec<f64> {
        std::fs::read_to_string(Path::new(&d(run)).join("paths.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
            .collect()
    };
    let text = std::fs::read_to_string(d("cmp/paired.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "a,b,metric,mean_diff,ci95,wins_a,paths"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // paths.csv: path_id,steps,length_m,final_error_m,edc_25_m,edc_50_m,edc_100_m
    for (metric, col) in [("final_error_m", 3), ("edc_100_m", 6), ("edc_50_m", 5)] {
        let (a, b) = (per_path("a", col), per_path("b", col));
        let diff: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x - y).collect();
        let n = diff.len() as f64;
        let mean = diff.iter().sum::<f64>() / n;
        let sd = (diff.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let wins = a.iter().zip(&b).filter(|(x, y)| x < y).count();
        let row = rows
            .iter()
            .find(|r| r[2] == metric)
            .unwrap_or_else(|| panic!("{metric}: {text}"));
        assert_eq!((row[0], row[1]), ("a", "b"));
        let f = |s: &str| s.parse::<f64>().unwrap();
        assert!(
            (f(row[3]) - mean).abs() < 1e-9,
            "{metric}: {row:?} vs {mean}"
        );
        assert!((f(row[4]) - 1.96 * sd / n.sqrt()).abs() < 1e-9, "{row:?}");
        assert_eq!(row[5], wins.to_string());
        assert_eq!(row[6], "4");
    }
    // Runs on other paths cannot be paired.
    let other = tempfile::tempdir().unwrap();
    let (map2, paths2) = common::helsinki_map_and_paths(other.path(), 3, 400.0, 9);
    ok(&["run", "--map", &map2, "--paths", &paths2, "-o", &d("c")]);
    let err = fails(&["compare", &d("a"), &d("c"), "-o", &d("cmp2"), "--paired"]);
    assert!(err.contains("--paired") && err.contains("paths"), "{err}");
}

/// `models/fetch.sh` checks every file it produces against a pinned SHA-256: a file already
/// there that is not the pinned one is refused, named, before anything is fetched.
#[test]
fn fetch_refuses_a_model_file_whose_hash_is_not_the_pinned_one() {
    let tmp = tempfile::tempdir().unwrap();
    let script = tmp.path().join("fetch.sh");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models/fetch.sh"),
        &script,
    )
    .unwrap();
    std::fs::create_dir_all(tmp.path().join("dinov2-vits14")).unwrap();
    std::fs::write(
        tmp.path().join("dinov2-vits14/backbone.onnx"),
        b"not the backbone",
    )
    .unwrap();
    let out = std::process::Command::new("bash")
        .arg(&script)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("SHA-256 mismatch") && err.contains("dinov2-vits14/backbone.onnx"),
        "{err}"
    );
    // The file is left for the user to remove; nothing was fetched beside it.
    assert!(!tmp.path().join("minilm").exists());
}

/// The models folder with the ONNX runtime and the bundled backbone (fetched when missing).
fn backbone() -> (String, String) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let model = dir.join("dinov2-vits14/backbone.onnx");
    let runtime = dir.join("onnxruntime/libonnxruntime.so");
    if !model.is_file() || !runtime.is_file() {
        let status = std::process::Command::new("bash")
            .arg(dir.join("fetch.sh"))
            .status()
            .unwrap();
        assert!(status.success(), "models/fetch.sh failed");
    }
    (model.display().to_string(), runtime.display().to_string())
}

/// Live panorama encoding: each pose's picture comes from `--panorama-dir` (a CSV
/// `path,lat,lon,id`) and the bundled DINOv2-style backbone encodes it during the run. Every
/// step is observed, the model is in the provenance, and the run equals one with the same
/// pictures embedded beforehand (`loci wag embed-panoramas`).
#[test]
fn the_wag_expert_encodes_each_poses_picture_live_with_the_bundled_backbone() {
    let (model, _) = backbone();
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let (map, walk) = common::helsinki_map_and_paths(tmp.path(), 1, 300.0, 4);
    let rows = trajectory_from_walk(&walk, &d("traj.csv"));
    windows_of(&map, &d("traj.csv"), &d("windows.json"), 100.0);
    // Real pictures: the bundled street panorama and north-up crops of the Rotterdam
    // orthophoto, one per pose in turn.
    let mut pictures = vec![d("pano.png")];
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("data/city-panorama.png"),
        &pictures[0],
    )
    .unwrap();
    for (i, (lat, lon)) in [(51.8705, 4.3569), (51.8707, 4.3572)].iter().enumerate() {
        let out = d(&format!("crop{i}.png"));
        ok(&[
            "imagery",
            "crop",
            "--imagery",
            "data/imagery/pan1.tif",
            "--lat",
            &lat.to_string(),
            "--lon",
            &lon.to_string(),
            "--side-m",
            "73",
            "--px",
            "224",
            "-o",
            &out,
        ]);
        pictures.push(out);
    }
    let traj = std::fs::read_to_string(d("traj.csv")).unwrap();
    let folder = tmp.path().join("pictures");
    std::fs::create_dir_all(&folder).unwrap();
    let mut csv = String::from("path,lat,lon,id\n");
    for (k, line) in traj.lines().skip(1).enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let file = folder.join(format!("{}.png", f[2]));
        std::fs::copy(&pictures[k % pictures.len()], &file).unwrap();
        csv += &format!("{},{},{},{}\n", file.display(), f[0], f[1], f[2]);
    }
    assert_eq!(csv.lines().count(), rows + 1);
    std::fs::write(d("pictures.csv"), csv).unwrap();
    // Random unit patch embeddings of the backbone's dimension, in the run's patch order.
    ok(&["wag", "patches", "--map", &map, "-o", &d("centres.csv")]);
    let patches = std::fs::read_to_string(d("centres.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let dim = 384;
    let mut state = 7u64;
    let data: Vec<f32> = (0..patches * dim)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        })
        .collect();
    loci_expert_wag::npy::write(
        Path::new(&d("patches.npy")),
        &loci_expert_wag::npy::Array2 {
            rows: patches,
            dim,
            data,
        },
    )
    .unwrap();
    let run = |out: &str, panoramas: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            "run",
            &map,
            "--paths",
            &d("windows.json"),
            "-o",
            out,
            "--observations",
            "wag",
            "--wag-patch-embeddings",
            &d("patches.npy"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.insert(1, "--map".into());
        a.extend(panoramas.iter().map(|s| s.to_string()));
        a
    };
    fn strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    // Without pictures the encoder has nothing to encode, and says where pictures come from.
    let err = fails(&strs(&run(
        &d("no-pictures"),
        &["--wag-panorama-model", &model],
    )));
    assert!(err.contains("--panorama-dir"), "{err}");
    ok(&strs(&run(
        &d("live"),
        &[
            "--wag-panorama-model",
            &model,
            "--panorama-dir",
            &d("pictures.csv"),
        ],
    )));
    let s = summary(&d("live"));
    let steps = s["config"]["steps"].as_u64().unwrap();
    assert!(steps >= 10, "{s}");
    assert_eq!(s["config"]["observed_steps"].as_u64().unwrap(), steps);
    assert_eq!(s["evaluation"]["observations"], "real");
    assert!(strings(&s["evaluation"]["truth_seen_by"]).is_empty());
    let files = s["provenance"]["files"].as_array().unwrap();
    assert!(
        files.iter().any(|f| f["path"]
            .as_str()
            .unwrap()
            .ends_with("dinov2-vits14/backbone.onnx")),
        "{files:?}"
    );
    // The same pictures embedded beforehand give the same run.
    ok(&[
        "wag",
        "embed-panoramas",
        "--panoramas",
        &folder.display().to_string(),
        "--model",
        &model,
        "-o",
        &d("pictures.npy"),
    ]);
    ok(&strs(&run(
        &d("stored"),
        &["--wag-panorama-embeddings", &d("pictures.npy")],
    )));
    let mass = |run: &str| -> Vec<f64> {
        std::fs::read_to_string(Path::new(&d(run)).join("steps.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(5).unwrap().parse().unwrap())
            .collect()
    };
    let (live, stored) = (mass("live"), mass("stored"));
    assert_eq!(live.len(), stored.len());
    for (a, b) in live.iter().zip(&stored) {
        assert!((a - b).abs() < 1e-4, "live {a} vs stored {b}");
    }
}

/// The simulator's description styles and the out-of-sample calibration of `wag-sim`, end to
/// end: styles change what the simulator writes (verbatim copies map tags, verbose does not),
/// an unknown style lists the known ones, `matcher eval --style` reports the tag-similarity
/// baseline beside the learned model, and `loci wag calibrate-sim` fits σ per candidate on
/// calibration paths, picks the candidate nearest the target and refuses reported seeds.
#[test]
fn description_styles_and_the_out_of_sample_calibration_run_end_to_end() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 2, 300.0, 3);
    let annotations = |style: &str| -> Vec<serde_json::Value> {
        let out = d(&format!("{style}.jsonl"));
        ok(&[
            "simulate",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            &out,
            "--sim-style",
            style,
        ]);
        std::fs::read_to_string(&out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let (verbatim, verbose) = (annotations("verbatim"), annotations("verbose"));
    assert_eq!(verbatim.len(), verbose.len());
    assert_ne!(verbatim, verbose);
    let err = fails(&[
        "simulate",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &d("x.jsonl"),
        "--sim-style",
        "chatty",
    ]);
    assert!(err.contains("verbose, terse, verbatim"), "{err}");
    let eval = ok(&[
        "matcher",
        "eval",
        "--map",
        &map,
        "--style",
        "verbose",
        "--positives",
        "300",
        "--json",
    ]);
    let e: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    let (learned, baseline) = (
        e["roc_auc"].as_f64().unwrap(),
        e["tag_similarity_roc_auc"].as_f64().unwrap(),
    );
    assert!(learned > 0.9 && baseline > 0.5, "{e}");

    // Calibration: paths with seed 0 are refused (reported figures use it) …
    let err = fails(&[
        "wag",
        "calibrate-sim",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &d("cal0"),
    ]);
    assert!(err.contains("1000"), "{err}");
    // … calibration paths of seed 1000 run.
    let cal_paths = d("cal-paths.json");
    ok(&[
        "paths",
        "--map",
        &map,
        "-o",
        &cal_paths,
        "--count",
        "2",
        "--length-m",
        "300",
        "--seed",
        "1000",
    ]);
    ok(&[
        "wag",
        "calibrate-sim",
        "--map",
        &map,
        "--paths",
        &cal_paths,
        "-o",
        &d("cal"),
        "--peaks",
        "0.1,0.4",
        "--target-edc-100-m",
        "0",
    ]);
    let csv = std::fs::read_to_string(d("cal/calibration.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 2, "{csv}");
    // The fitted σ falls as the peak rises; the sharper expert converges faster and, with a
    // target of 0 m, is chosen.
    let f = |s: &str| s.parse::<f64>().unwrap();
    assert!(f(rows[0][1]) > f(rows[1][1]), "{csv}");
    assert!(f(rows[1][3]) <= f(rows[0][3]), "{csv}");
    assert_eq!((rows[0][6], rows[1][6]), ("0", "1"), "{csv}");
    let chosen: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("cal/calibration.json")).unwrap()).unwrap();
    assert_eq!(chosen["chosen"]["peak"], 0.4);
    assert_eq!(chosen["paths_seed"], 1000);
}
