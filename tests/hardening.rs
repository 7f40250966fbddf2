//! Hostile-but-fair inputs (issue 17), one test per class of defect. Each of these destroyed
//! data or misbehaved before its fix.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
#[path = "../extractors/ocr/tests/common/mod.rs"]
mod signs;

use common::{fails, ok};
use std::path::Path;

/// An output that is one of the command's inputs — by the same path, another spelling or a
/// link — is refused before anything is written, and the input is left byte for byte.
#[test]
fn outputs_never_overwrite_their_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let pbf = d("h.osm.pbf");
    std::fs::copy("data/helsinki.osm.pbf", &pbf).unwrap();
    let (map, paths) = (d("h.lmap"), d("paths.json"));
    ok(&["map", "build", &pbf, "-o", &map]);
    ok(&[
        "paths",
        "--map",
        &map,
        "-o",
        &paths,
        "--count",
        "1",
        "--length-m",
        "100",
    ]);
    let link = tmp.path().join("link.lmap");
    std::os::unix::fs::symlink(&map, &link).unwrap();
    let link = link.display().to_string();
    let dotted = tmp
        .path()
        .join(".")
        .join("paths.json")
        .display()
        .to_string();
    let before: Vec<Vec<u8>> = [&pbf, &map, &paths]
        .iter()
        .map(|f| std::fs::read(f).unwrap())
        .collect();
    for (args, flag) in [
        (vec!["map", "build", &pbf, "-o", &pbf], "the PBF argument"),
        (vec!["paths", "--map", &map, "-o", &map], "--map"),
        (vec!["paths", "--map", &map, "-o", &link], "--map"),
        (
            vec!["simulate", "--map", &map, "--paths", &paths, "-o", &dotted],
            "--paths",
        ),
        (
            vec!["simulate", "--map", &map, "--paths", &paths, "-o", &link],
            "--map",
        ),
        (vec!["matcher", "pairs", "--map", &map, "-o", &map], "--map"),
    ] {
        let e = fails(&args);
        assert!(
            e.contains("refusing to overwrite an input") && e.contains(flag),
            "{args:?}: {e}"
        );
    }
    let after: Vec<Vec<u8>> = [&pbf, &map, &paths]
        .iter()
        .map(|f| std::fs::read(f).unwrap())
        .collect();
    assert!(before == after, "an input was modified");
}

/// An appending output (`extract`, `label`) that exists and is not a JSONL record file — a
/// map given by mistake — is refused, naming it, and left as it was (it used to be cut at
/// its last newline).
#[test]
fn appending_outputs_must_be_record_files() {
    signs::models();
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let map = d("h.lmap");
    ok(&["map", "build", "data/helsinki.osm.pbf", "-o", &map]);
    let pano = tmp.path().join("panoramas");
    std::fs::create_dir_all(&pano).unwrap();
    std::fs::copy("data/city-panorama.png", pano.join("p1.png")).unwrap();
    let before = std::fs::read(&map).unwrap();
    let p = pano.display().to_string();
    let e = fails(&["extract", "--backend", "ocr", "--panoramas", &p, "-o", &map]);
    assert!(
        e.contains("refusing to append") && e.contains("h.lmap"),
        "{e}"
    );
    assert!(
        std::fs::read(&map).unwrap() == before,
        "the map was modified"
    );
    // A text file that is not JSONL: the same.
    let notes = d("notes.txt");
    std::fs::write(&notes, "my notes\nmore notes\nunfinished").unwrap();
    let e = fails(&[
        "extract",
        "--backend",
        "ocr",
        "--panoramas",
        &p,
        "-o",
        &notes,
    ]);
    assert!(e.contains("notes.txt:1") && e.contains("not JSON"), "{e}");
    assert_eq!(
        std::fs::read_to_string(&notes).unwrap(),
        "my notes\nmore notes\nunfinished"
    );
    // Issue 28 item 7: a path file as `json.dump` writes it (one JSON document, no final
    // newline) is not a torn record, and another command's JSONL is not ours: `extract -o`
    // and `label -o` refuse both, and leave them as they were (the path file used to be cut
    // to nothing, the JSONL appended to).
    let path_file = d("paths.json");
    let dumped = r#"{"frame": {"origin_deg": [60.17, 24.94]}, "paths": [{"id": 0}]}"#;
    std::fs::write(&path_file, dumped).unwrap();
    let other = d("other.jsonl");
    std::fs::write(&other, "{\"id\": 1}\n{\"id\": 2}\n").unwrap();
    let annotations = d("a.jsonl");
    std::fs::write(
        &annotations,
        "{\"panorama_id\":\"p1\",\"lat_deg\":60.1699,\"lon_deg\":24.9384,\"status\":\"done\",\"annotations\":[]}\n",
    )
    .unwrap();
    for target in [&path_file, &other] {
        let before = std::fs::read(target).unwrap();
        let e = fails(&[
            "extract",
            "--backend",
            "ocr",
            "--panoramas",
            &p,
            "-o",
            target,
        ]);
        assert!(
            e.contains("refusing to append") && e.contains(target.as_str()),
            "{e}"
        );
        let e = fails(&[
            "label",
            "--annotations",
            &annotations,
            "--map",
            &map,
            "--backend",
            "openai-compatible",
            "--base-url",
            "http://127.0.0.1:9/v1",
            "--model",
            "m",
            "-o",
            target,
        ]);
        assert!(
            e.contains("refusing to append") && e.contains("matcher pairs"),
            "{e}"
        );
        assert_eq!(
            std::fs::read(target).unwrap(),
            before,
            "{target} was modified"
        );
    }
}

/// Path files are validated whole at load: duplicate ids, per-pose arrays of the wrong
/// length, non-finite or off-Earth values and odometry longer than the grid are errors naming
/// the path (they panicked, ran on silently or hung the run before).
#[test]
fn path_files_are_validated_whole_and_motion_is_bounded_by_the_grid() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 2, 200.0, 5);
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&paths).unwrap()).unwrap();
    let variant = |name: &str, f: &dyn Fn(&mut serde_json::Value)| {
        let mut v = set.clone();
        f(&mut v);
        let p = tmp.path().join(name);
        std::fs::write(&p, v.to_string()).unwrap();
        p.display().to_string()
    };
    let cases = [
        (
            variant("dup.json", &|v| v["paths"][1]["id"] = 0.into()),
            "appears twice",
        ),
        (
            variant("short.json", &|v| {
                let l = v["paths"][0]["latlon_deg"].as_array().unwrap()[..3].to_vec();
                v["paths"][0]["latlon_deg"] = l.into();
            }),
            "latlon_deg has 3 entries",
        ),
        (
            variant("odometry.json", &|v| {
                v["paths"][0]["odometry_m"][1][0] = 1e300.into()
            }),
            "more than the grid's diagonal",
        ),
        (
            variant("lat.json", &|v| {
                v["paths"][0]["latlon_deg"][2][0] = 95.0.into()
            }),
            "not a position on Earth",
        ),
        (
            variant("sigma.json", &|v| v["sigma_n_m_per_sqrt_m"] = (-1.0).into()),
            "sigma_n_m_per_sqrt_m",
        ),
    ];
    for (file, says) in &cases {
        let out = tmp.path().join("out").display().to_string();
        let e = fails(&[
            "run",
            "--map",
            &map,
            "--paths",
            file,
            "-o",
            &out,
            "--observations",
            "oracle",
        ]);
        assert!(e.contains(says) && e.contains(file.as_str()), "{file}: {e}");
        let sim = tmp.path().join("sim.jsonl").display().to_string();
        let e = fails(&["simulate", "--map", &map, "--paths", file, "-o", &sim]);
        assert!(e.contains(says), "simulate {file}: {e}");
    }
    // A motion blur wider than the grid is refused at the first step, once, not hung on.
    let out = tmp.path().join("blur").display().to_string();
    for sigma in ["1e9", "1e300"] {
        let e = fails(&[
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            &out,
            "--sigma-n-m-per-sqrt-m",
            sigma,
        ]);
        assert!(e.contains("motion blur wider than the grid"), "{e}");
        assert_eq!(
            e.matches("out of range").count(),
            1,
            "the cause is repeated: {e}"
        );
        assert!(e.len() < 400, "{e}");
    }
}

/// Sizes that would allocate beyond reason are refused with the count before anything is
/// allocated (they aborted with a capacity overflow before).
#[test]
fn grids_and_path_sets_beyond_reason_are_refused_with_their_size() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 1, 100.0, 5);
    let out = tmp.path().join("out").display().to_string();
    for (flag, value, says) in [
        ("--cell-size-m", "1e-9", "cells, more than the 268435456"),
        ("--patch-side-m", "1e-6", "patches, more than the 268435456"),
    ] {
        let e = fails(&[
            "run", "--map", &map, "--paths", &paths, "-o", &out, flag, value,
        ]);
        assert!(e.contains(says), "{flag} {value}: {e}");
    }
    let p = tmp.path().join("p.json").display().to_string();
    let e = fails(&[
        "paths",
        "--map",
        &map,
        "-o",
        &p,
        "--count",
        "18446744073709551615",
    ]);
    assert!(e.contains("at most 1000000 paths"), "{e}");
    let e = fails(&["paths", "--map", &map, "-o", &p, "--length-m", "1e12"]);
    assert!(e.contains("poses per path"), "{e}");
    assert!(!Path::new(&p).exists());
    // Training for no epoch is refused before anything is written.
    let model = tmp.path().join("m.safetensors");
    let pairs = tmp.path().join("pairs.jsonl");
    std::fs::write(&pairs, "").unwrap();
    for flag in ["--epochs", "--batch-size"] {
        let e = fails(&[
            "matcher",
            "train",
            "--train",
            &pairs.display().to_string(),
            "-o",
            &model.display().to_string(),
            flag,
            "0",
        ]);
        assert!(e.contains(&format!("{flag} must be at least 1")), "{e}");
    }
    assert!(!model.exists() && !model.with_extension("json").exists());
}

/// `loci extract` exits 1 when every panorama it tried failed (it exited 0), keeping the
/// failed records with their reasons.
#[test]
fn an_extraction_where_everything_failed_exits_1() {
    signs::models();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("panoramas");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("a.png"), b"not a png").unwrap();
    std::fs::write(dir.join("b.jpg"), b"").unwrap();
    let out = tmp.path().join("ocr.jsonl").display().to_string();
    let d = dir.display().to_string();
    let e = fails(&["extract", "--backend", "ocr", "--panoramas", &d, "-o", &out]);
    assert!(e.contains("every one of the 2 panoramas"), "{e}");
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), 2);
    assert!(text.lines().all(|l| l.contains("\"status\":\"failed\"")));
}

/// Inputs that were accepted silently, misreported or refused for no reason (defect 9): a
/// directory given as a PBF, an empty path set, a UTF-8 byte-order mark, bytes that are not
/// UTF-8, and outputs made private whatever the umask.
#[test]
fn loose_inputs_get_a_precise_answer() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let e = fails(&["map", "build", &d(""), "-o", &d("m.lmap")]);
    assert!(e.contains("is a directory"), "{e}");
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 1, 100.0, 2);
    let mut set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&paths).unwrap()).unwrap();
    let first = set["paths"][0].clone();
    set["paths"] = serde_json::json!([]);
    std::fs::write(d("empty.json"), set.to_string()).unwrap();
    let e = fails(&[
        "run",
        "--map",
        &map,
        "--paths",
        &d("empty.json"),
        "-o",
        &d("o1"),
    ]);
    assert!(e.contains("no path"), "{e}");
    // A byte-order mark is read past; bytes that are not UTF-8 name their line.
    set["paths"] = serde_json::json!([first]);
    let mut bom = b"\xef\xbb\xbf".to_vec();
    bom.extend_from_slice(set.to_string().as_bytes());
    std::fs::write(d("bom.json"), &bom).unwrap();
    ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &d("bom.json"),
        "-o",
        &d("o2"),
    ]);
    let sim = d("sim.jsonl");
    ok(&[
        "simulate",
        "--map",
        &map,
        "--paths",
        &d("bom.json"),
        "-o",
        &sim,
    ]);
    let mut text = std::fs::read(&sim).unwrap();
    let mut with_bom = b"\xef\xbb\xbf".to_vec();
    with_bom.append(&mut text.clone());
    std::fs::write(d("bom.jsonl"), &with_bom).unwrap();
    ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &d("bom.json"),
        "-o",
        &d("o3"),
        "--observations",
        "msm",
        "--matcher",
        "tag-similarity",
        "--extractor",
        "replay",
        "--annotations",
        &d("bom.jsonl"),
    ]);
    text.extend_from_slice(b"{\"panorama_id\": \"x\xff\"}\n");
    std::fs::write(d("bad.jsonl"), &text).unwrap();
    let lines = text.iter().filter(|&&b| b == b'\n').count();
    let e = fails(&[
        "run",
        "--map",
        &map,
        "--paths",
        &d("bom.json"),
        "-o",
        &d("o4"),
        "--observations",
        "msm",
        "--matcher",
        "tag-similarity",
        "--extractor",
        "replay",
        "--annotations",
        &d("bad.jsonl"),
    ]);
    assert!(e.contains(&format!("line {lines}: not UTF-8")), "{e}");
    // Outputs have the mode of any new file (the umask decides), not 0600.
    use std::os::unix::fs::PermissionsExt;
    let plain = d("plain");
    std::fs::write(&plain, b"x").unwrap();
    let mode = |p: &str| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&map), mode(&plain));
    assert_eq!(mode(&d("o2/summary.json")), mode(&plain));
}

/// A damaged map is refused by its checksum, an extent no local frame can hold is refused
/// with its size, and a PBF header box that clips away much of the data is a loud warning
/// with the `--bbox` that keeps it (defects 7, 9 and 11).
#[test]
fn damaged_maps_and_clipped_or_impossible_extents_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let pbf = Path::new(env!("CARGO_MANIFEST_DIR")).join("osm/tests/fixtures/small-header.osm.pbf");
    let pbf = pbf.display().to_string();
    let out = ok(&["map", "build", &pbf, "-o", &d("m.lmap")]);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        err.contains("WARNING: the PBF header's bounding box")
            && err.contains("leaves out 3 of 5 landmark candidates (60 %)")
            && err.contains("--bbox 25.00000,60.00000,25.00400,60.00400"),
        "{err}"
    );
    let out = ok(&[
        "map",
        "build",
        &pbf,
        "-o",
        &d("all.lmap"),
        "--bbox",
        "25.00000,60.00000,25.00400,60.00400",
    ]);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("WARNING"));
    let stats = ok(&["map", "stats", &d("all.lmap"), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&stats.stdout).unwrap();
    assert_eq!(v["landmarks"], 4);
    let e = fails(&[
        "map",
        "build",
        &pbf,
        "-o",
        &d("globe.lmap"),
        "--bbox",
        "-180,-90,180,90",
    ]);
    assert!(
        e.contains("at most 1000 km a side") && e.contains("--bbox"),
        "{e}"
    );
    assert!(!Path::new(&d("globe.lmap")).exists());
    // One flipped bit anywhere is refused, by name.
    let mut bytes = std::fs::read(d("all.lmap")).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x04;
    std::fs::write(d("flip.lmap"), &bytes).unwrap();
    let e = fails(&["map", "stats", &d("flip.lmap")]);
    assert!(
        e.contains("flip.lmap") && e.contains("checksum mismatch"),
        "{e}"
    );
}

/// A run's outputs are one set: a second run to a folder being written is refused at once
/// (two runs mixed their files before), and a run killed while writing (here by the file-size
/// limit, as on a full disk) leaves the previous complete set untouched (defect 8).
#[test]
fn run_folders_are_locked_and_published_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 2, 200.0, 3);
    let out = tmp.path().join("out");
    let o = out.display().to_string();
    let run = |extra: &[&str]| {
        let mut a = vec!["run", "--map", &map, "--paths", &paths, "-o", &o];
        a.extend_from_slice(extra);
        a.into_iter().map(str::to_owned).collect::<Vec<_>>()
    };
    let args: Vec<String> = run(&[]);
    ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let before: Vec<Vec<u8>> = ["summary.json", "steps.csv", "paths.csv"]
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();
    // Held by another process (this one): refused, exit 1, nothing touched.
    let held = loci_core::io::OutputDir::lock(&out).unwrap();
    let args = run(&["--cell-size-m", "36.5"]);
    let e = fails(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(e.contains("being written by another loci process"), "{e}");
    drop(held);
    // Killed while writing its outputs (SIGXFSZ past a 1 KiB file-size limit).
    let status = std::process::Command::new("bash")
        .arg("-c")
        .arg(format!(
            "ulimit -f 1; exec \"$0\" {}",
            args.iter()
                .map(|a| format!("'{a}'"))
                .collect::<Vec<_>>()
                .join(" ")
        ))
        .arg(env!("CARGO_BIN_EXE_loci"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .unwrap();
    assert!(!status.success());
    let after: Vec<Vec<u8>> = ["summary.json", "steps.csv", "paths.csv"]
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();
    assert!(
        before == after,
        "a killed run changed the published outputs"
    );
    // The next run clears the killed run's staging folder and publishes its own set.
    ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["config"]["cell_size_m"], 36.5, "{summary}");
    assert!(
        std::fs::read_dir(&out).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .starts_with(".loci-partial")),
        "a staging folder was left behind"
    );
}

/// Every other size a flag turns into an allocation is checked against a limit before
/// anything is allocated, and the refusal names the flag, the estimate and the limit (defect
/// 5; each of these aborted or ran out of memory before), and counts that mean nothing are
/// refused as such (defect 9).
#[test]
fn sizes_from_flags_are_estimated_before_allocating() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 1, 100.0, 5);
    let out = tmp.path().join("out").display().to_string();
    for (extra, says) in [
        (
            &["--curve-step-m", "1e-9"][..],
            "more than the 1e7 a curve may have",
        ),
        (
            &["--cell-size-m", "1e9"][..],
            "`cell_size_m` = 1e9 m is larger than the map's whole extent",
        ),
        (
            &["--patch-side-m", "1e9"][..],
            "`patch_side_m` = 1e9 m is larger than the map's whole extent",
        ),
        (
            &[
                "--observations",
                "msm",
                "--extractor",
                "simulated",
                "--sim-mean-annotations",
                "1e9",
            ][..],
            "mean_annotations_per_panorama must be in 0..=1000",
        ),
    ] {
        let mut args = vec!["run", "--map", &map, "--paths", &paths, "-o", &out];
        args.extend_from_slice(extra);
        let e = fails(&args);
        assert!(e.contains(says), "{extra:?}: {e}");
    }
    assert!(!Path::new(&out).join("summary.json").exists());
    let pairs = tmp.path().join("pairs.jsonl").display().to_string();
    for (n, says) in [
        ("1000000000", "at most 5000000"),
        ("0", "--positives must be at least 1"),
    ] {
        let e = fails(&[
            "matcher",
            "pairs",
            "--map",
            &map,
            "-o",
            &pairs,
            "--positives",
            n,
        ]);
        assert!(e.contains(says), "--positives {n}: {e}");
    }
    assert!(!Path::new(&pairs).exists());
    // A panorama off the globe is named with its line, not "no informative observation".
    let ann = tmp.path().join("a.jsonl");
    std::fs::write(
        &ann,
        "{\"panorama_id\":\"p1\",\"lat_deg\":95.0,\"lon_deg\":24.94,\"annotations\":[]}\n",
    )
    .unwrap();
    let e = fails(&[
        "fit-sigma",
        "--map",
        &map,
        "--annotations",
        &ann.display().to_string(),
    ]);
    assert!(e.contains("a.jsonl:1") && e.contains("lat_deg 95"), "{e}");
}

/// Issue 28 items 4 and 12: the bundled data and the shipped model are found from the
/// binary's install root, not the working directory, and a `models/fetch.sh` in the working
/// directory is never run. From a folder holding a hostile `models/fetch.sh` (it would write
/// a marker) and no data, `loci bench matcher` (default `--pbf data/helsinki.osm.pbf`, the
/// shipped model) runs on the repository's files and the script stays untouched.
#[test]
fn bundled_files_are_found_from_the_binary_and_no_script_runs_from_the_working_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let models = tmp.path().join("models");
    std::fs::create_dir_all(&models).unwrap();
    let marker = tmp.path().join("ran");
    std::fs::write(
        models.join("fetch.sh"),
        format!("touch {}\n", marker.display()),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_loci"))
        .args([
            "bench",
            "matcher",
            "--bundles",
            "50",
            "--annotations",
            "2",
            "--repeats",
            "1",
            "--json",
        ])
        .current_dir(tmp.path())
        .env_remove("LOCI_MODELS_DIR")
        .env_remove("LOCI_DATA_DIR")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let model = v["model"].as_str().unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .canonicalize()
        .unwrap();
    assert!(
        model.starts_with(root.to_str().unwrap())
            && model.ends_with("models/loci-matcher-helsinki.safetensors"),
        "{model}"
    );
    assert!(!marker.exists(), "the working directory's fetch.sh ran");
}

/// Issue 28 item 8: numbers without an upper bound are refused before anything runs, with
/// the flag or key and its range: clap's range for the bench sizes and `--rerun-beliefs`
/// (exit 2), the backend config's ranges and the view side for `loci extract` (exit 1,
/// nothing written).
#[test]
fn numeric_options_have_checked_ranges() {
    for (args, name) in [
        (
            vec!["bench", "filter", "--cells", "100000000000"],
            "--cells",
        ),
        (
            vec!["bench", "patches", "--landmarks", "1000000000"],
            "--landmarks",
        ),
        (vec!["bench", "matcher", "--repeats", "0"], "--repeats"),
    ] {
        let out = common::loci(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(e.contains(name) && e.contains("not in"), "{e}");
    }
    let tmp = tempfile::tempdir().unwrap();
    let pano = tmp.path().join("p");
    std::fs::create_dir_all(&pano).unwrap();
    image::RgbImage::new(64, 32)
        .save(pano.join("a,60.17,24.94,.jpg"))
        .unwrap();
    let out = tmp.path().join("out.jsonl");
    let (p, o) = (pano.display().to_string(), out.display().to_string());
    let base = [
        "extract",
        "--panoramas",
        p.as_str(),
        "--backend",
        "openai-compatible",
        "--base-url",
        "http://127.0.0.1:9",
        "--model",
        "m",
        "-o",
        o.as_str(),
    ];
    for (extra, want) in [
        (vec!["--view-px", "100000"], "16–8192"),
        (vec!["--timeout-s", "1e300"], "timeout_s = "),
        (
            vec!["--max-in-flight", "18446744073709551615"],
            "max_in_flight = ",
        ),
        (
            vec!["--requests-per-minute", "1e-300"],
            "requests_per_minute = ",
        ),
        (vec!["--max-retries", "4294967295"], "max_retries = "),
    ] {
        let mut args: Vec<&str> = base.to_vec();
        args.extend(&extra);
        let e = common::fails(&args);
        assert!(e.contains(want), "{extra:?}: {e}");
        assert!(!out.exists(), "{extra:?} wrote {o}");
    }
    // A malformed base URL is refused up front, not retried per panorama.
    let mut args: Vec<&str> = base.to_vec();
    let at = args
        .iter()
        .position(|a| *a == "http://127.0.0.1:9")
        .unwrap();
    args[at] = "ht!tp//no-host";
    let e = common::fails(&args);
    assert!(e.contains("base_url") && e.contains("not an http"), "{e}");
    assert!(!out.exists());
}

/// Issue 28 item 7 (part): outputs that used to be written over inputs are refused before
/// anything is read or written: `run --rerun` onto `--paths`, `wag embed --npy` onto `--map`
/// (and its `<npy>.csv` onto the store), `wag embed-panoramas -o` onto a panorama.
#[test]
fn extra_outputs_never_land_on_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 1, 200.0, 3);
    let before = std::fs::read(&paths).unwrap();
    let out = tmp.path().join("run").display().to_string();
    let e = common::fails(&[
        "run", "--map", &map, "--paths", &paths, "-o", &out, "--rerun", &paths,
    ]);
    assert!(e.contains("paths") && e.contains("input"), "{e}");
    assert_eq!(std::fs::read(&paths).unwrap(), before);
    // A hard link to an input is that input.
    let link = tmp.path().join("link.json");
    std::fs::hard_link(&paths, &link).unwrap();
    let link = link.display().to_string();
    let e = common::fails(&[
        "run", "--map", &map, "--paths", &paths, "-o", &out, "--rerun", &link,
    ]);
    assert!(e.contains("refusing to overwrite an input"), "{e}");
    assert_eq!(std::fs::read(&paths).unwrap(), before);
    // Folder outputs too: `compare -o` onto one of its runs, `export-trajectory -o` onto
    // the run it exports.
    let e = common::fails(&["compare", &map, "-o", &map]);
    assert!(e.contains("refusing to overwrite an input"), "{e}");
    let e = common::fails(&["export-trajectory", &out, "--format", "tum", "-o", &out]);
    assert!(e.contains("refusing to overwrite an input"), "{e}");
    let store = tmp.path().join("s.wag").display().to_string();
    let map_bytes = std::fs::read(&map).unwrap();
    let e = common::fails(&[
        "wag",
        "embed",
        "--map",
        &map,
        "--model",
        "none.onnx",
        "--imagery",
        "data/imagery",
        "-o",
        &store,
        "--npy",
        &map,
    ]);
    assert!(e.contains("--map"), "{e}");
    assert_eq!(std::fs::read(&map).unwrap(), map_bytes);
    let csv_over_store = format!("{}.csv", tmp.path().join("e.npy").display());
    std::fs::write(&csv_over_store, b"mine").unwrap();
    let e = common::fails(&[
        "wag",
        "embed",
        "--map",
        &map,
        "--model",
        "none.onnx",
        "--imagery",
        "data/imagery",
        "-o",
        &csv_over_store,
        "--npy",
        &tmp.path().join("e.npy").display().to_string(),
    ]);
    assert!(e.contains("-o (the store)"), "{e}");
    assert_eq!(std::fs::read(&csv_over_store).unwrap(), b"mine");
    let panos = tmp.path().join("panos");
    std::fs::create_dir_all(&panos).unwrap();
    let pano = panos.join("a.jpg");
    image::RgbImage::new(8, 4).save(&pano).unwrap();
    let e = common::fails(&[
        "wag",
        "embed-panoramas",
        "--panoramas",
        &panos.display().to_string(),
        "--model",
        "none.onnx",
        "-o",
        &pano.display().to_string(),
    ]);
    assert!(e.contains("replace a file of --panoramas"), "{e}");
    assert!(image::open(&pano).is_ok());
}
