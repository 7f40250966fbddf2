//! `loci extract` against a VLM server on loopback (tests/vlm_server): the exact requests of
//! both APIs, faults on a fixed fraction of requests, a kill -9 in the middle of a batch and
//! a restart, bad panoramas, and a key that never leaves its header.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
mod vlm_server;

use base64::Engine;
use image::{Rgb, RgbImage};
use loci_extractor_vlm::extract::{ViewOptions, encode_views};
use loci_extractor_vlm::pinhole::Panorama;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;
use vlm_server::{Api, Fault, Server};

const KEY: &str = "sk-loci-test-8c1f3a77";
const KEY_VAR: &str = "LOCI_TEST_VLM_KEY";
const MODEL: &str = "test-vlm-1";
const VIEW_PX: u32 = 16;

fn loci_cmd(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_loci"));
    c.args(args)
        .env(KEY_VAR, KEY)
        .current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn run(args: &[&str]) -> Output {
    loci_cmd(args).output().unwrap()
}

/// A small panorama that shows `i` in binary: 8 black or white stripes a row, two rows, so
/// that no two differ only by what JPEG quantisation erases.
fn striped(i: usize, tint: u8) -> RgbImage {
    RgbImage::from_fn(64, 32, |x, y| {
        let bit = (y as usize / 16) * 8 + x as usize / 8;
        let on = (i >> bit) & 1 == 1;
        Rgb([if on { 230 } else { 20 }, tint, if on { 200 } else { 40 }])
    })
}

/// `n` small distinct panoramas in the VIGOR naming, and the server's key for each (its
/// four views, rendered exactly as `loci extract` renders them).
fn panoramas(dir: &Path, n: usize) -> (Vec<String>, HashMap<String, usize>) {
    std::fs::create_dir_all(dir).unwrap();
    let mut ids = Vec::new();
    let mut keys = HashMap::new();
    for i in 0..n {
        let id = format!("pano{i:04}");
        let img = RgbImage::from_fn(64, 32, |x, y| {
            Rgb([
                (i % 256) as u8,
                (i / 256 * 60) as u8,
                ((x * 4 + y * 2) % 256) as u8,
            ])
        });
        let path = dir.join(format!(
            "{id},{:.6},{:.6},.jpg",
            60.17 + i as f64 * 1e-4,
            24.94
        ));
        img.save(&path).unwrap();
        ids.push(id);
        assert!(
            keys.insert(views_key(&path), i).is_none(),
            "two panoramas look alike"
        );
    }
    (ids, keys)
}

fn views_key(path: &Path) -> String {
    let pano = Panorama::open(path).unwrap();
    let views = encode_views(
        &pano,
        &ViewOptions {
            side_px: Some(VIEW_PX),
            ..ViewOptions::default()
        },
    )
    .unwrap();
    views
        .iter()
        .map(|v| base64::engine::general_purpose::STANDARD.encode(&v.bytes))
        .collect::<Vec<_>>()
        .join("|")
}

/// A valid extraction answer with one out-of-vocabulary tag (`wifi`).
fn answer(_: usize, _: &str) -> serde_json::Value {
    serde_json::json!({
        "location_type": "urban street",
        "landmarks": [{
            "primary_tag": {"key": "amenity", "value": "cafe"},
            "additional_tags": [{"key": "name", "value": "Kahvila Sävy"}, {"key": "wifi", "value": "yes"}],
            "confidence": "high",
            "bounding_boxes": [{"yaw_angle": 90, "ymin": 100, "xmin": 200, "ymax": 600, "xmax": 500}],
            "description": "a café with a green awning"
        }, {
            "primary_tag": {"key": "highway", "value": "residential"},
            "additional_tags": [{"key": "name", "value": "Annankatu"}],
            "confidence": "medium", "bounding_boxes": [], "description": "street sign"
        }]
    })
}

fn records(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

const ALWAYS_500: usize = 11;
const ALWAYS_INVALID: usize = 23;
const UNAUTHORIZED: usize = 35;
const ALWAYS_HTML: usize = 47;

/// Faults on 7 of every 12 panoramas' first request, and four that never succeed.
fn plan(i: usize, attempt: u32) -> Fault {
    match i {
        ALWAYS_500 => return Fault::ServerError,
        ALWAYS_INVALID => return Fault::SchemaViolation,
        UNAUTHORIZED => return Fault::Unauthorized,
        ALWAYS_HTML => return Fault::Html,
        2 if attempt == 0 => return Fault::TooMany(1),
        _ => {}
    }
    if attempt > 0 {
        return Fault::None;
    }
    match i % 12 {
        1 => Fault::ServerError,
        2 => Fault::TooMany(0),
        3 => Fault::Hang(2.5),
        4 => Fault::Truncated,
        5 => Fault::SchemaViolation,
        6 => Fault::Drop,
        7 => Fault::Html,
        _ => Fault::None,
    }
}

fn extract_args<'a>(
    dir: &'a str,
    base_url: &'a str,
    out: &'a str,
    backend: &'a str,
) -> Vec<&'a str> {
    vec![
        "extract",
        "--panoramas",
        dir,
        "--backend",
        backend,
        "--base-url",
        base_url,
        "--model",
        MODEL,
        "--api-key-env",
        KEY_VAR,
        "--view-px",
        "16",
        "--timeout-s",
        "1",
        "--max-in-flight",
        "8",
        "--max-retries",
        "3",
        "--backoff-initial-s",
        "0.05",
        "--max-answer-retries",
        "2",
        "--price-input-per-mtok",
        "0.5",
        "--price-output-per-mtok",
        "3",
        "-o",
        out,
    ]
}

#[test]
fn a_faulty_openai_compatible_batch_survives_a_kill_and_ends_with_one_record_per_panorama() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("panoramas");
    let n = 240;
    let (ids, keys) = panoramas(&dir, n);
    // Two bad inputs: not an image, and not 2:1.
    std::fs::write(dir.join("broken,60.1,24.9,.jpg"), b"not a jpeg").unwrap();
    RgbImage::new(90, 30)
        .save(dir.join("wide,60.1,24.9,.jpg"))
        .unwrap();
    let server = Server::start(
        Api::Openai,
        KEY,
        MODEL,
        keys,
        Box::new(plan),
        Box::new(answer),
    );
    let base = server.base_url();
    let out = tmp.path().join("annotations.jsonl");
    let (d, o) = (dir.display().to_string(), out.display().to_string());
    let args = extract_args(&d, &base, &o, "openai-compatible");

    // A run killed (SIGKILL) once 80 records are written.
    let mut child = loci_cmd(&args)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    loop {
        let lines = std::fs::read_to_string(&out).map_or(0, |t| t.lines().count());
        if lines >= 80 || t0.elapsed() > Duration::from_secs(120) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = std::fs::read_to_string(&out).unwrap();
    assert!(
        before.lines().count() >= 80 && before.lines().count() < n,
        "the kill came too late"
    );

    // The restart finishes the batch; a third run has nothing to do.
    let second = run(&args);
    let stderr = String::from_utf8_lossy(&second.stderr).into_owned();
    assert!(second.status.success(), "{stderr}");
    let after = std::fs::read_to_string(&out).unwrap();
    let whole_before = &before[..before.rfind('\n').map_or(0, |i| i + 1)];
    assert!(
        after.starts_with(whole_before),
        "nothing written before the kill is lost"
    );
    let third = run(&args);
    assert!(third.status.success());
    assert!(String::from_utf8_lossy(&third.stderr).contains("0 to do"));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), after);

    // Exactly one record per panorama, done or failed.
    let recs = records(&out);
    let mut by_id: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    for r in &recs {
        let id = r["panorama_id"].as_str().unwrap().to_owned();
        assert!(by_id.insert(id.clone(), r.clone()).is_none(), "{id} twice");
    }
    assert_eq!(by_id.len(), n + 2);
    let failed: HashSet<String> = by_id
        .iter()
        .filter(|(_, r)| r["status"] == "failed")
        .map(|(id, _)| id.clone())
        .collect();
    let expected: HashSet<String> = ["broken", "wide"]
        .iter()
        .map(|s| s.to_string())
        .chain([ALWAYS_500, ALWAYS_INVALID, UNAUTHORIZED, ALWAYS_HTML].map(|i| ids[i].clone()))
        .collect();
    assert_eq!(failed, expected);
    for r in by_id.values() {
        assert!(r["status"] == "done" || r["status"] == "failed");
        assert_eq!(r["model"], MODEL);
        assert!(
            r["prompt_version"]
                .as_str()
                .unwrap()
                .starts_with("extraction-v1+")
        );
    }
    let err = |id: &str| by_id[id]["error"].as_str().unwrap_or("").to_owned();
    assert!(
        err("broken").contains("cannot read the panorama image"),
        "{}",
        err("broken")
    );
    assert!(
        err("wide").contains("90×30 px is not 2:1"),
        "{}",
        err("wide")
    );
    let e500 = &by_id[&ids[ALWAYS_500]];
    assert!(err(&ids[ALWAYS_500]).contains("HTTP 500"));
    assert_eq!(e500["http_attempts"], 4, "1 try + 3 retries");
    let invalid = &by_id[&ids[ALWAYS_INVALID]];
    assert_eq!(invalid["answer_attempts"], 3, "1 answer + 2 sent back");
    assert!(err(&ids[ALWAYS_INVALID]).contains("rejected"));
    assert!(err(&ids[UNAUTHORIZED]).contains("HTTP 401"));
    assert_eq!(
        by_id[&ids[UNAUTHORIZED]]["http_attempts"], 1,
        "401 is not retried"
    );
    let html = err(&ids[ALWAYS_HTML]);
    assert!(
        html.contains("HTTP 200") && html.contains("<html><head><title>502"),
        "{html}"
    );

    // Done records: annotations pruned to the vocabulary, the drop reported, usage kept.
    let ok = &by_id["pano0000"];
    assert_eq!(
        ok["annotations"],
        serde_json::json!([{"amenity": "cafe", "name": "Kahvila Sävy"}, {"highway": "residential", "name": "Annankatu"}])
    );
    assert_eq!(ok["dropped_tags"], serde_json::json!(["wifi=yes"]));
    assert_eq!(ok["usage"]["input_tokens"], 1200);
    assert_eq!(ok["lat_deg"], 60.17);

    // The server saw only well-formed requests, with feedback exactly after rejected
    // answers — except where the kill cut a panorama between its rejection and its retry.
    let seen = server.state.seen.lock().unwrap();
    assert_eq!(seen.unknown, 0);
    let mut restarted = HashSet::new();
    for v in &seen.violations {
        let cut = v.contains("no feedback after a rejected answer");
        assert!(cut, "{v}");
        let idx: usize = v["panorama ".len()..]
            .split(':')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        restarted.insert(idx);
    }
    assert!(restarted.len() <= 16, "{restarted:?}");
    for i in (5..n).step_by(12) {
        let r = &by_id[&ids[i]];
        // One answer attempt is right after a restart: either the kill cut the panorama between
        // its rejection and its retry (a violation above), or it came after the valid retry was
        // served but before the record was written, so the rerun asked afresh (the server then
        // saw more than the two requests one run needs).
        let served = seen.requests.get(&i).map_or(0, Vec::len);
        assert!(
            r["answer_attempts"] == 2
                || ((restarted.contains(&i) || served > 2) && r["answer_attempts"] == 1),
            "panorama {i} ({served} requests served): {r}"
        );
    }
    // Retry-After: 1 is honoured.
    let p2 = &seen.requests[&2];
    assert!(p2.len() >= 2);
    assert!(
        p2[1].0 - p2[0].0 >= Duration::from_millis(950),
        "{:?}",
        p2[1].0 - p2[0].0
    );
    // Every fault class was served.
    let served: HashSet<String> = seen
        .requests
        .values()
        .flatten()
        .map(|(_, f)| format!("{f:?}").split('(').next().unwrap().to_owned())
        .collect();
    for f in [
        "ServerError",
        "TooMany",
        "Hang",
        "Truncated",
        "SchemaViolation",
        "Drop",
        "Html",
        "Unauthorized",
    ] {
        assert!(served.contains(f), "{f} never served: {served:?}");
    }
    drop(seen);

    // The key is nowhere but in the request headers.
    let summary = std::fs::read_to_string(format!("{o}.summary.json")).unwrap();
    for text in [&after, &summary, &stderr] {
        assert!(!text.contains(KEY), "the key leaked");
    }
    let s: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(s["this_run"]["done"], 0, "the third run had nothing to do");
    let s = &s["file"];
    assert_eq!(s["done"], n - 4);
    assert_eq!(s["failed"], 6);
    assert_eq!(s["tokens_per_panorama_median"], 1350.0);
    assert_eq!(s["annotations_per_panorama_mean"], 2.0);
    assert!(s["latency_median_s"].as_f64().unwrap() > 0.0);
    assert!(s["latency_p90_s"].as_f64().unwrap() >= s["latency_median_s"].as_f64().unwrap());
    assert!(
        stderr.contains("latency per panorama median") && stderr.contains("wifi ×"),
        "{stderr}"
    );
}

#[test]
fn gemini_requests_carry_inline_images_the_schema_and_the_key_header() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p");
    let (ids, keys) = panoramas(&dir, 24);
    let plan = |i: usize, attempt: u32| match (i, attempt) {
        (3, _) => Fault::Html,
        (5, 0) => Fault::SchemaViolation,
        (7, 0) => Fault::TooMany(0),
        _ => Fault::None,
    };
    let server = Server::start(
        Api::Gemini,
        KEY,
        MODEL,
        keys,
        Box::new(plan),
        Box::new(answer),
    );
    let base = server.base_url();
    let out = tmp.path().join("g.jsonl");
    let (d, o) = (dir.display().to_string(), out.display().to_string());
    let out_ = run(&extract_args(&d, &base, &o, "gemini"));
    let stderr = String::from_utf8_lossy(&out_.stderr).into_owned();
    assert!(out_.status.success(), "{stderr}");
    let recs = records(&out);
    assert_eq!(recs.len(), 24);
    let seen = server.state.seen.lock().unwrap();
    assert!(seen.violations.is_empty(), "{:?}", seen.violations);
    let by_id: HashMap<&str, &serde_json::Value> = recs
        .iter()
        .map(|r| (r["panorama_id"].as_str().unwrap(), r))
        .collect();
    assert_eq!(by_id[ids[5].as_str()]["answer_attempts"], 2);
    assert_eq!(
        by_id[ids[0].as_str()]["usage"]["output_tokens"],
        150,
        "thinking tokens count"
    );
    let e = by_id[ids[3].as_str()]["error"].as_str().unwrap();
    assert!(
        e.contains("HTTP 200") && e.contains("502 Bad Gateway") && !e.contains(KEY),
        "{e}"
    );
    assert!(!std::fs::read_to_string(&out).unwrap().contains(KEY));
}

#[test]
fn a_missing_key_variable_or_backend_fails_before_any_request() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p");
    let (_, keys) = panoramas(&dir, 3);
    let server = Server::start(
        Api::Openai,
        KEY,
        MODEL,
        keys,
        Box::new(|_, _| Fault::None),
        Box::new(answer),
    );
    let base = server.base_url();
    let out = tmp.path().join("x.jsonl");
    let (d, o) = (dir.display().to_string(), out.display().to_string());
    let mut args = extract_args(&d, &base, &o, "openai-compatible");
    let i = args.iter().position(|a| *a == KEY_VAR).unwrap();
    args[i] = "LOCI_TEST_UNSET_VARIABLE";
    let err = common::fails(&args);
    assert!(
        err.contains("LOCI_TEST_UNSET_VARIABLE") && err.contains("not set"),
        "{err}"
    );
    let mut args = extract_args(&d, &base, &o, "claude");
    args.truncate(args.len());
    let err = common::fails(&args);
    assert!(
        err.contains("unknown backend `claude`") && err.contains("gemini"),
        "{err}"
    );
    // A config file, given as `--backend FILE.json` or `--config`: strict keys.
    let cfg = tmp.path().join("b.json");
    std::fs::write(
        &cfg,
        serde_json::json!({"backend": "gemini", "base_url": base, "model": MODEL,
            "api_key_env": "LOCI_TEST_UNSET_VARIABLE"})
        .to_string(),
    )
    .unwrap();
    let c = cfg.display().to_string();
    let err = common::fails(&["extract", "--panoramas", &d, "--backend", &c, "-o", &o]);
    assert!(err.contains("LOCI_TEST_UNSET_VARIABLE"), "{err}");
    std::fs::write(
        &cfg,
        r#"{"backend": "gemini", "model": "m", "max_in_fligth": 2}"#,
    )
    .unwrap();
    let err = common::fails(&["extract", "--panoramas", &d, "--config", &c, "-o", &o]);
    assert!(
        err.contains("unknown field `max_in_fligth`") && err.contains("b.json"),
        "{err}"
    );
    assert_eq!(server.state.seen.lock().unwrap().total, 0);
    assert!(!out.exists());
    let _ = PathBuf::new();
}

/// The VLM extractor's plugin library, built.
fn vlm_plugin() -> String {
    common::plugin_lib("loci-plugin-vlm")
}

/// An extraction answer for stored annotations: each annotation's first tag with a primary
/// key becomes its primary tag (annotations without one cannot be expressed).
fn answer_for(annotations: &[serde_json::Value]) -> serde_json::Value {
    use loci_extractor_vlm::answer::PRIMARY_KEYS;
    let landmarks: Vec<serde_json::Value> = annotations
        .iter()
        .filter_map(|a| {
            let tags = a["tags"].as_object()?;
            let primary = PRIMARY_KEYS.iter().find(|k| tags.contains_key(**k))?;
            let additional: Vec<serde_json::Value> = tags
                .iter()
                .filter(|(k, _)| k.as_str() != *primary)
                .map(|(k, v)| serde_json::json!({"key": k, "value": v}))
                .collect();
            Some(serde_json::json!({
                "primary_tag": {"key": primary, "value": tags[*primary]},
                "additional_tags": additional,
                "confidence": "high",
                "bounding_boxes": [],
                "description": ""
            }))
        })
        .collect();
    serde_json::json!({"location_type": "street", "landmarks": landmarks})
}

#[test]
fn annotations_extracted_through_the_server_feed_loci_run_and_the_msm_expert() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 2, 400.0, 7);
    // What the panoramas of these paths show: the simulator's annotations.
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
    let sim_records = records(&sim);
    // One panorama image per pose, in the VIGOR naming; the server answers for each the
    // annotations the simulator gave it.
    let dir = tmp.path().join("panoramas");
    std::fs::create_dir_all(&dir).unwrap();
    let mut keys = HashMap::new();
    let mut answers = Vec::new();
    let mut expressible = Vec::new();
    for (i, r) in sim_records.iter().enumerate() {
        let img = striped(i, 150);
        let path = dir.join(format!(
            "{},{},{},.jpg",
            r["panorama_id"].as_str().unwrap(),
            r["lat_deg"],
            r["lon_deg"]
        ));
        img.save(&path).unwrap();
        assert!(
            keys.insert(views_key(&path), i).is_none(),
            "two panoramas look alike"
        );
        let anns = r["annotations"].as_array().cloned().unwrap_or_default();
        answers.push(answer_for(&anns));
        // The same annotations as a replay file, restricted to those an answer can carry.
        let kept: Vec<serde_json::Value> = anns
            .into_iter()
            .filter(|a| {
                loci_extractor_vlm::answer::PRIMARY_KEYS
                    .iter()
                    .any(|k| a["tags"].get(*k).is_some())
            })
            .collect();
        let mut r = r.clone();
        r["annotations"] = serde_json::Value::Array(kept);
        expressible.push(r.to_string());
    }
    let kept_file = tmp.path().join("expressible.jsonl");
    std::fs::write(&kept_file, expressible.join("\n") + "\n").unwrap();
    let answers = std::sync::Arc::new(answers);
    let a2 = answers.clone();
    let server = Server::start(
        Api::Openai,
        KEY,
        MODEL,
        keys,
        Box::new(|_, _| Fault::None),
        Box::new(move |i, _| a2[i].clone()),
    );
    let base = server.base_url();
    let out = tmp.path().join("extracted.jsonl");
    let (d, o) = (dir.display().to_string(), out.display().to_string());
    let r = run(&extract_args(&d, &base, &o, "openai-compatible"));
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(records(&out).len(), sim_records.len());
    assert!(server.state.seen.lock().unwrap().violations.is_empty());

    // loci run with the MSM expert on the extracted annotations equals the run on the
    // annotations they came from.
    let run_on = |anns: &Path, name: &str| {
        let o = tmp.path().join(name).display().to_string();
        common::ok(&[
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
            "--extractor",
            "replay",
            "--annotations",
            &anns.display().to_string(),
        ]);
        std::fs::read_to_string(Path::new(&o).join("steps.csv")).unwrap()
    };
    let from_vlm = run_on(&out, "from-vlm");
    let from_sim = run_on(&kept_file, "from-sim");
    assert_eq!(from_vlm, from_sim);

    // The same VLM asked live during the run: the built-in `vlm` extractor, and its
    // plugin build loaded through the plugin ABI.
    let cfg = tmp.path().join("vlm.json");
    let backend = serde_json::json!({
        "backend": "openai-compatible", "base_url": base, "model": MODEL, "api_key_env": KEY_VAR,
        "max_in_flight": 2
    });
    std::fs::write(&cfg, backend.to_string()).unwrap();
    let live = |name: &str, extractor: &[&str]| {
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
        args.extend_from_slice(extractor);
        let r = run(&args);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        std::fs::read_to_string(Path::new(&o).join("steps.csv")).unwrap()
    };
    let c = cfg.display().to_string();
    let built_in = live(
        "live",
        &[
            "--extractor",
            "vlm",
            "--vlm-config",
            &c,
            "--panorama-dir",
            &d,
            "--vlm-view-px",
            "16",
        ],
    );
    assert_eq!(built_in, from_vlm);
    let plugin = vlm_plugin();
    let options =
        serde_json::json!({"backend": backend, "panoramas": d, "view_px": 16}).to_string();
    let from_plugin = live(
        "live-plugin",
        &[
            "--extractor",
            "plugin",
            "--extractor-plugin",
            &plugin,
            "--extractor-plugin-options",
            &options,
        ],
    );
    assert_eq!(from_plugin, from_vlm);
    assert!(server.state.seen.lock().unwrap().violations.is_empty());
    // …and the expert observed something.
    let observed = from_vlm
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(8) == Some("1"))
        .count();
    assert!(observed > 10, "{observed} observed steps:\n{from_vlm}");
}

/// The sets of a teacher prompt: the numbered lines under `# Set 1` and `# Set 2`.
fn teacher_sets(prompt: &str) -> (Vec<String>, Vec<String>) {
    let section = |title: &str| -> Vec<String> {
        let start = prompt.find(title).unwrap() + title.len();
        let rest = &prompt[start..];
        let end = rest.find("\n# ").unwrap_or(rest.len());
        rest[..end]
            .lines()
            .filter_map(|l| l.split_once(". ").map(|(_, t)| t.to_owned()))
            .collect()
    };
    (section("# Set 1 (panorama)"), section("# Set 2 (map)"))
}

/// A teacher that matches identical tag lines and lists one easy negative (an entry that
/// shares no key) and one hard negative (same first key, other value).
fn oracle_teacher(_: usize, prompt: &str) -> serde_json::Value {
    let (s1, s2) = teacher_sets(prompt);
    let keys = |t: &str| -> Vec<String> {
        t.split("; ")
            .map(|kv| kv.split('=').next().unwrap().to_owned())
            .collect()
    };
    let matches: Vec<serde_json::Value> = s1
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let m: Vec<usize> = (0..s2.len()).filter(|&j| &s2[j] == a).map(|j| j + 1).collect();
            let ka = keys(a);
            let mut negatives = Vec::new();
            if let Some(j) = (0..s2.len()).find(|&j| keys(&s2[j]).iter().all(|k| !ka.contains(k))) {
                negatives.push(serde_json::json!({"set_2_id": j + 1, "difficulty": "easy"}));
            }
            if let Some(j) = (0..s2.len()).find(|&j| {
                &s2[j] != a && keys(&s2[j]).first() == ka.first() && !m.contains(&(j + 1))
            }) {
                negatives.push(serde_json::json!({"set_2_id": j + 1, "difficulty": "hard"}));
            }
            serde_json::json!({"set_1_id": i + 1, "set_2_matches": m, "uniqueness_score": 3, "negatives": negatives})
        })
        .collect();
    serde_json::json!({ "matches": matches })
}

#[test]
fn the_teacher_turns_located_annotations_into_matcher_pairs_resumably() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 2, 300.0, 11);
    let sim = tmp.path().join("sim.jsonl").display().to_string();
    common::ok(&["simulate", "--map", &map, "--paths", &paths, "-o", &sim]);
    let plan = |i: usize, attempt: u32| match (i, attempt) {
        (1, 0) => Fault::ServerError,
        (2, _) => Fault::SchemaViolation,
        (3, 0) => Fault::SchemaViolation,
        (4, 0) => Fault::TooMany(0),
        _ => Fault::None,
    };
    let server = Server::start(
        Api::Gemini,
        KEY,
        MODEL,
        HashMap::new(),
        Box::new(plan),
        Box::new(oracle_teacher),
    );
    let base = server.base_url();
    let pairs = tmp.path().join("pairs.jsonl");
    let p = pairs.display().to_string();
    let args = [
        "label",
        "--annotations",
        &sim,
        "--map",
        &map,
        "--backend",
        "gemini",
        "--base-url",
        &base,
        "--model",
        MODEL,
        "--api-key-env",
        KEY_VAR,
        "--max-retries",
        "3",
        "--backoff-initial-s",
        "0.05",
        "--max-answer-retries",
        "2",
        "-o",
        &p,
    ];
    let first = run(&args);
    let stderr = String::from_utf8_lossy(&first.stderr).into_owned();
    assert!(first.status.success(), "{stderr}");
    let log = records(&tmp.path().join("pairs.jsonl.log.jsonl"));
    let labelled = records(Path::new(&sim))
        .iter()
        .filter(|r| r["annotations"].as_array().is_some_and(|a| !a.is_empty()))
        .count();
    assert_eq!(log.len(), labelled);
    // The always-invalid teacher answer (panoramas with the same two sets share it).
    let failed: Vec<_> = log.iter().filter(|r| r["status"] == "failed").collect();
    assert!(!failed.is_empty());
    for f in failed {
        assert_eq!(f["answer_attempts"], 3, "{f}");
        assert!(f["error"].as_str().unwrap().contains("rejected"), "{f}");
    }
    assert!(
        log.iter().any(|r| r["answer_attempts"] == 2),
        "an answer sent back once"
    );
    // The pairs are the matcher's training format; positives are identical tag sets here.
    let file = loci_matcher_learned::pairs::read_pairs(
        &pairs,
        loci_matcher_learned::pairs::BadLines::Fail,
    )
    .unwrap();
    let pos: Vec<_> = file.pairs.iter().filter(|p| p.label == 1).collect();
    assert!(pos.len() > 20, "{} positives", pos.len());
    assert!(pos.iter().all(|p| p.pano_tags == p.map_tags));
    assert!(
        file.pairs
            .iter()
            .any(|p| p.difficulty == loci_matcher_learned::pairs::Difficulty::Easy)
    );
    assert!(
        file.pairs
            .iter()
            .any(|p| p.difficulty == loci_matcher_learned::pairs::Difficulty::Hard)
    );
    let total: u64 = log.iter().map(|r| r["positives"].as_u64().unwrap()).sum();
    assert_eq!(total as usize, pos.len());
    assert!(
        file.pairs[0].extra["map_osm"]
            .as_array()
            .is_some_and(|a| !a.is_empty())
    );
    let seen = server.state.seen.lock().unwrap();
    assert!(seen.violations.is_empty(), "{:?}", seen.violations);
    drop(seen);
    // A rerun has nothing to do and changes nothing.
    let before = std::fs::read_to_string(&pairs).unwrap();
    let again = run(&args);
    assert!(again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("0 to do"));
    assert_eq!(std::fs::read_to_string(&pairs).unwrap(), before);
    assert!(!before.contains(KEY) && !stderr.contains(KEY));
}

/// Issue 28: a key that occurs inside every answer (here `k`, in `"landmarks"` and in
/// `Annankatu`) must not break parsing — the answer is parsed as the model wrote it — while
/// what is stored is redacted: every record is `done`, and the stored name reads
/// `Annan<redacted>atu`.
#[test]
fn a_key_inside_the_answer_is_redacted_in_the_records_never_before_parsing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p");
    let (_, keys) = panoramas(&dir, 4);
    let short_key = "k";
    let server = Server::start(
        Api::Openai,
        short_key,
        MODEL,
        keys,
        Box::new(|_, _| Fault::None),
        Box::new(answer),
    );
    let base = server.base_url();
    let out = tmp.path().join("k.jsonl");
    let (d, o) = (dir.display().to_string(), out.display().to_string());
    let output = loci_cmd(&extract_args(&d, &base, &o, "openai-compatible"))
        .env(KEY_VAR, short_key)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(output.status.success(), "{stderr}");
    let recs = records(&out);
    assert_eq!(recs.len(), 4);
    for r in &recs {
        assert_eq!(r["status"], "done", "{r}");
        let names: Vec<&str> = r["annotations"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|a| a["name"].as_str())
            .collect();
        assert!(names.contains(&"Annan<redacted>atu"), "{names:?}");
        assert!(!names.iter().any(|n| n.contains('k')), "{names:?}");
    }
}

/// Issue 28 item 8: a `Retry-After` of 10²⁰ s, `inf`, a negative or a malformed one neither
/// panics nor stalls the run: it is capped at `backoff_max_s` (here 1 s, from --config) or
/// ignored for the ordinary backoff, and every panorama is answered on its retry.
#[test]
fn absurd_retry_after_headers_are_capped_not_fatal() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p");
    let (ids, keys) = panoramas(&dir, 4);
    let plan = |i: usize, attempt: u32| match (i, attempt) {
        (0, 0) => Fault::RetryAfterText("1e20"),
        (1, 0) => Fault::RetryAfterText("inf"),
        (2, 0) => Fault::RetryAfterText("-3"),
        (3, 0) => Fault::RetryAfterText("Wed, 21 Oct 2015 07:28:00 GMT"),
        _ => Fault::None,
    };
    let server = Server::start(
        Api::Openai,
        KEY,
        MODEL,
        keys,
        Box::new(plan),
        Box::new(answer),
    );
    let base = server.base_url();
    let cfg = tmp.path().join("c.json");
    std::fs::write(&cfg, r#"{"backoff_max_s": 1.0}"#).unwrap();
    let out = tmp.path().join("r.jsonl");
    let (d, o, c) = (
        dir.display().to_string(),
        out.display().to_string(),
        cfg.display().to_string(),
    );
    let mut args = extract_args(&d, &base, &o, "openai-compatible");
    args.extend(["--config", &c]);
    let run_ = run(&args);
    let stderr = String::from_utf8_lossy(&run_.stderr).into_owned();
    assert!(run_.status.success(), "{stderr}");
    let recs = records(&out);
    assert_eq!(recs.len(), 4);
    assert!(recs.iter().all(|r| r["status"] == "done"), "{recs:?}");
    let seen = server.state.seen.lock().unwrap();
    let p0 = &seen.requests[&0];
    let waited = p0[1].0 - p0[0].0;
    // Capped at backoff_max_s = 1 s (not 10²⁰ s, not a panic).
    assert!(
        waited >= Duration::from_millis(900) && waited < Duration::from_secs(10),
        "{waited:?}"
    );
    assert_eq!(ids.len(), 4);
}
