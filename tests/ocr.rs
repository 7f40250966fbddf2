//! The OCR extractor end to end: real Helsinki names and house numbers (from the simulator's
//! annotations of a real path) are composited as signs into the real panorama, one
//! panorama per pose; `loci extract --backend ocr` reads them; `loci run` replaying that file
//! equals `loci run` asking the OCR extractor live — built in, from a Lua configuration, and
//! as the plugin library.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
#[path = "../extractors/ocr/tests/common/mod.rs"]
mod signs;

use std::path::{Path, PathBuf};

fn records(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The OCR extractor's plugin library, built.
fn ocr_plugin() -> String {
    common::plugin_lib("loci-plugin-ocr")
}

/// The text a sign shows for an annotation: its house number or its (Latin) name.
fn sign_text(tags: &serde_json::Map<String, serde_json::Value>) -> Option<(String, &'static str)> {
    if let Some(n) = tags.get("addr:housenumber").and_then(|v| v.as_str()) {
        return Some((n.to_owned(), "addr:housenumber"));
    }
    let name = tags.get("name").and_then(|v| v.as_str())?;
    let latin = name.chars().all(|c| c.is_ascii() || "äöåÄÖÅéü".contains(c));
    (latin && (4..=24).contains(&name.chars().count())).then(|| (name.to_owned(), "name"))
}

#[test]
fn ocr_annotations_feed_loci_run_and_live_extraction_equals_their_replay() {
    signs::models();
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 1, 150.0, 11);
    let sim = tmp.path().join("sim.jsonl");
    common::ok(&[
        "simulate",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &sim.display().to_string(),
    ]);
    let dir = tmp.path().join("panoramas");
    std::fs::create_dir_all(&dir).unwrap();
    let mut shown: Vec<(String, String, &'static str)> = Vec::new();
    let sim_records = records(&sim);
    assert!(sim_records.len() >= 8, "{} poses", sim_records.len());
    for r in &sim_records {
        let id = r["panorama_id"].as_str().unwrap();
        let mut pano = signs::panorama();
        let texts: Vec<(String, &'static str)> = r["annotations"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|a| a["tags"].as_object().or(a.as_object()).and_then(sign_text))
            .take(2)
            .collect();
        for ((text, key), az) in texts.iter().zip([20.0, 200.0]) {
            let t: &'static str = Box::leak(text.clone().into_boxed_str());
            signs::composite(
                &mut pano,
                &signs::Sign {
                    text: t,
                    azimuth_deg: az,
                    elevation_deg: 4.0,
                    size_px: 14.0,
                    ink: [245, 245, 245],
                    paper: [25, 60, 130],
                },
            );
            shown.push((id.to_owned(), text.clone(), key));
        }
        pano.save(dir.join(format!("{id},{},{},.png", r["lat_deg"], r["lon_deg"])))
            .unwrap();
    }
    assert!(
        shown.len() >= 5,
        "only {} signs to show: {sim_records:?}",
        shown.len()
    );

    // Extraction: resumable records; the composited texts are read back. The signs sit inside
    // the four views (20° and 200°), so the seam views are left out throughout (half the
    // reading time); the next test covers them.
    let out = tmp.path().join("ocr.jsonl");
    let (d, o) = (dir.display().to_string(), out.display().to_string());
    let extract = || {
        common::ok(&[
            "extract",
            "--backend",
            "ocr",
            "--ocr-no-seam-views",
            "--panoramas",
            &d,
            "-o",
            &o,
        ])
    };
    extract();
    let recs = records(&out);
    assert_eq!(recs.len(), sim_records.len());
    assert!(
        recs.iter()
            .all(|r| r["status"] == "done" && r["backend"] == "ocr")
    );
    let mut read = 0;
    for (id, text, key) in &shown {
        let rec = recs
            .iter()
            .find(|r| r["panorama_id"] == id.as_str())
            .unwrap();
        // OCR annotations carry their bearing, so they are written in the tags form.
        let hit = rec["annotations"].as_array().unwrap().iter().any(|a| {
            a["bearing_deg"].is_number()
                && a["tags"][*key]
                    .as_str()
                    .is_some_and(|v| signs::edit_distance(v, text) <= 1)
        });
        if hit {
            read += 1;
        } else {
            eprintln!("not read: {id} {key}={text:?}: {}", rec["texts"]);
        }
    }
    eprintln!("{read} of {} signs read", shown.len());
    assert!(
        read * 10 >= shown.len() * 8,
        "{read} of {} signs read",
        shown.len()
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{o}.summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["backend"], "ocr");
    assert_eq!(summary["file"]["done"], sim_records.len());
    assert!(summary["file"]["latency_median_s"].as_f64().unwrap() > 0.0);
    assert!(
        summary["file"]["annotations_per_panorama_mean"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    // A second run reads nothing again.
    let again = extract();
    assert!(String::from_utf8_lossy(&again.stderr).contains("0 to do"));
    assert_eq!(records(&out).len(), sim_records.len());

    let run = |name: &str, extra: &[&str]| -> String {
        let o = tmp.path().join(name).display().to_string();
        let mut args = vec![
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            &o,
            "--observations",
            "msm",
            "--matcher",
            "tag-similarity",
        ];
        args.extend_from_slice(extra);
        common::ok(&args);
        std::fs::read_to_string(Path::new(&o).join("steps.csv")).unwrap()
    };
    let replayed = run("replay", &["--extractor", "replay", "--annotations", &o]);
    let live = run(
        "live",
        &[
            "--extractor",
            "ocr",
            "--ocr-no-seam-views",
            "--panorama-dir",
            &d,
        ],
    );
    assert_eq!(live, replayed);
    // The expert saw the annotations (observed steps are marked 1 in the `observed` column, the ninth).
    let observed = replayed
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(8) == Some("1"))
        .count();
    assert!(observed >= 3, "{observed} observed steps:\n{replayed}");

    // The same from a Lua configuration (`extractor = { type = "ocr", … }`).
    let lua = tmp.path().join("ocr.lua");
    let lua_out = tmp.path().join("lua");
    std::fs::write(
        &lua,
        format!(
            "return {{\n  map = {map:?},\n  paths = {paths:?},\n  output = {:?},\n  extractor = {{ type = \"ocr\", panoramas = {d:?}, min_text_score = 0.8, seam_views = false }},\n  experts = {{ {{ type = \"msm\", matcher = {{ type = \"tag-similarity\" }} }} }},\n}}\n",
            lua_out.display().to_string()
        ),
    )
    .unwrap();
    common::ok(&["run", &lua.display().to_string()]);
    assert_eq!(
        std::fs::read_to_string(lua_out.join("steps.csv")).unwrap(),
        replayed
    );
    // An unknown option is refused, naming it and the known ones.
    std::fs::write(
        &lua,
        format!(
            "return {{ map = {map:?}, paths = {paths:?}, output = {:?}, extractor = {{ type = \"ocr\", min_score = 0.8 }}, experts = {{ {{ type = \"msm\" }} }} }}\n",
            lua_out.display().to_string()
        ),
    )
    .unwrap();
    let e = common::fails(&["run", &lua.display().to_string()]);
    assert!(
        e.contains("min_score") && e.contains("min_text_score"),
        "{e}"
    );

    // The plugin build gives the same steps.
    let plugin = ocr_plugin();
    let models = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models");
    let options = serde_json::json!({
        "panoramas": d,
        "models_dir": models.join("pp-ocrv4"),
        "onnx_runtime": models.join("onnxruntime/libonnxruntime.so"),
        "seam_views": false,
    })
    .to_string();
    let from_plugin = run(
        "plugin",
        &[
            "--extractor",
            "plugin",
            "--extractor-plugin",
            &plugin,
            "--extractor-plugin-options",
            &options,
        ],
    );
    assert_eq!(from_plugin, replayed);
}

/// Issue 28 item 2: a sign centred on the seam between two views (225°, between the 180° and
/// 270° views; 45°, between 0° and 90°) comes back whole through `loci extract --backend
/// ocr`, from the view turned by 45°; with `--ocr-no-seam-views` (the four views only) the
/// same sign is not read whole, so the test would fail without the seam views.
#[test]
fn a_sign_on_a_view_seam_is_read_whole() {
    signs::models();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("panoramas");
    std::fs::create_dir_all(&dir).unwrap();
    let words = [("PANETTERIA", 225.0), ("KIRJASTO", 45.0)];
    let mut pano = signs::panorama();
    for (text, az) in words {
        signs::composite(
            &mut pano,
            &signs::Sign {
                text,
                azimuth_deg: az,
                elevation_deg: 4.0,
                size_px: 14.0,
                ink: [20, 20, 20],
                paper: [240, 240, 230],
            },
        );
    }
    pano.save(dir.join("seam,60.17,24.94,.png")).unwrap();
    let d = dir.display().to_string();
    let read = |out: &str, extra: &[&str]| -> Vec<(String, i64)> {
        let o = tmp.path().join(out).display().to_string();
        let mut args = vec!["extract", "--backend", "ocr", "--panoramas", &d, "-o", &o];
        args.extend_from_slice(extra);
        common::ok(&args);
        let r = &records(Path::new(&o))[0];
        r["texts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| {
                (
                    t["text"].as_str().unwrap().to_owned(),
                    t["bounding_box"]["yaw_angle"].as_i64().unwrap(),
                )
            })
            .collect()
    };
    let whole = |texts: &[(String, i64)], word: &str| {
        texts
            .iter()
            .any(|(t, _)| signs::edit_distance(t, word) <= 1)
    };
    let texts = read("seams.jsonl", &[]);
    for (word, az) in words {
        assert!(whole(&texts, word), "{word} at {az}°: {texts:?}");
        // Read once, from the view centred on it; no fragment of it is left from the views
        // it straddles.
        let pieces: Vec<&(String, i64)> = texts
            .iter()
            .filter(|(t, _)| {
                let t = t.to_uppercase();
                t.len() >= 3 && (word.contains(&t) || t.contains(word))
            })
            .collect();
        assert_eq!(pieces.len(), 1, "{word}: {texts:?}");
        assert_eq!(pieces[0].1, az as i64, "{word}: {texts:?}");
    }
    let four = read("four.jsonl", &["--ocr-no-seam-views"]);
    eprintln!("four views only: {four:?}");
    assert!(
        words.iter().any(|(w, _)| !whole(&four, w)),
        "the four views alone read both seam signs whole: {four:?}"
    );
}
