//! `loci serve` end to end on the real Helsinki map, with annotations the VLM simulator wrote
//! for real paths (fed as data: the session itself never sees a true position): a path fed
//! through the protocol gives `loci run`'s `steps.csv` estimates bit for bit; hostile lines
//! are answered and leave the belief as it was; resets; a session killed with SIGKILL after
//! a checkpoint and restored ends where an uninterrupted one does; a kidnapped robot is
//! reported lost while an agreeing one is not; two TCP sessions are independent.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
#[path = "../extractors/ocr/tests/common/mod.rs"]
mod signs;

use serde_json::{Value, json};
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};

struct Fixture {
    _tmp: tempfile::TempDir,
    dir: std::path::PathBuf,
    map: String,
    paths: Value,
    records: HashMap<String, Value>,
    sim: String,
}

fn fixture(count: usize, length_m: f64, seed: u64) -> Fixture {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_owned();
    let (map, paths) = common::helsinki_map_and_paths(&dir, count, length_m, seed);
    let sim = dir.join("sim.jsonl").display().to_string();
    common::ok(&["simulate", "--map", &map, "--paths", &paths, "-o", &sim]);
    let records = std::fs::read_to_string(&sim)
        .unwrap()
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            (v["panorama_id"].as_str().unwrap().to_owned(), v)
        })
        .collect();
    let paths: Value = serde_json::from_str(&std::fs::read_to_string(&paths).unwrap()).unwrap();
    Fixture {
        _tmp: tmp,
        dir,
        map,
        paths,
        records,
        sim,
    }
}

/// The protocol lines of path `i`: each pose's annotations, then its odometry to the next.
fn path_lines(f: &Fixture, i: usize) -> Vec<String> {
    let p = &f.paths["paths"][i];
    let n = p["positions_m"].as_array().unwrap().len();
    let id = p["id"].as_u64().unwrap();
    let mut out = Vec::new();
    for k in 0..n {
        let pid = format!("path{id}-step{k}");
        out.push(
            json!({"type": "annotations", "id": pid, "annotations": f.records[&pid]["annotations"]})
                .to_string(),
        );
        if k + 1 < n {
            let o = &p["odometry_m"][k];
            out.push(json!({"type": "odometry", "dx_m": o[0], "dy_m": o[1]}).to_string());
        }
    }
    out
}

const SERVE: [&str; 6] = [
    "--observations",
    "msm",
    "--extractor",
    "replay",
    "--annotations",
    "",
];

fn serve_args<'a>(f: &'a Fixture, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec!["serve", "--map", &f.map, "--stdio"];
    a.extend_from_slice(&SERVE[..5]);
    a.push(&f.sim);
    a.extend_from_slice(extra);
    a
}

/// Starts `loci` with `args` from the repository root, its standard streams piped.
fn spawn(args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_loci"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Runs `loci serve` on `lines`; returns the answers.
fn serve(f: &Fixture, extra: &[&str], lines: &[String]) -> Vec<Value> {
    let mut child = spawn(&serve_args(f, extra));
    let mut stdin = child.stdin.take().unwrap();
    let input = lines.join("\n") + "\n";
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(input.as_bytes());
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn estimates(replies: &[Value]) -> Vec<&Value> {
    replies.iter().filter(|r| r["type"] == "estimate").collect()
}

#[test]
fn a_served_path_gives_the_runs_estimates_and_bad_lines_change_nothing() {
    let f = fixture(2, 300.0, 4);
    let out = f.dir.join("run").display().to_string();
    common::ok(&[
        "run",
        "--map",
        &f.map,
        "--paths",
        &f.dir.join("paths.json").display().to_string(),
        "-o",
        &out,
        "--observations",
        "msm",
        "--extractor",
        "replay",
        "--annotations",
        &f.sim,
    ]);
    let steps = std::fs::read_to_string(Path::new(&out).join("steps.csv")).unwrap();
    let mut lines = steps.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let rows: Vec<Vec<&str>> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[0] == "1" && r[1] != "-1")
        .collect();
    let mut input = path_lines(&f, 1);
    let (good, _) = (input.len(), ());
    // Hostile lines after the path: each answered with an error, the belief untouched.
    let huge = format!(
        "{{\"type\":\"annotations\",\"id\":\"x\",\"annotations\":[{{\"tags\":{{\"name\":\"{}\"}}}}]}}",
        "a".repeat(10 << 20)
    );
    let many: Vec<Value> = (0..1001)
        .map(|_| json!({"tags": {"amenity": "cafe"}}))
        .collect();
    for bad in [
        "not json".to_owned(),
        r#"{"type":"odometry","dx_m":NaN,"dy_m":0}"#.to_owned(),
        r#"{"type":"teleport"}"#.to_owned(),
        r#"{"type":"odometry","dx_m":1e9,"dy_m":0}"#.to_owned(),
        r#"{"type":"odometry","dx_m":1}"#.to_owned(),
        huge,
        json!({"type": "annotations", "id": "y", "annotations": many}).to_string(),
        r#"{"type":"reset","prior":{"circle":{"lat_deg":0,"lon_deg":0,"radius_m":10}}}"#.to_owned(),
    ] {
        input.push(bad);
    }
    input.push(r#"{"type":"estimate"}"#.to_owned());
    let replies = serve(&f, &[], &input);
    let est = estimates(&replies);
    assert_eq!(est.len(), rows.len() + 1);
    for (e, r) in est.iter().zip(&rows) {
        let x: f64 = r[col("mean_x_m")].parse().unwrap();
        let y: f64 = r[col("mean_y_m")].parse().unwrap();
        assert_eq!(
            (
                e["mean_x_m"].as_f64().unwrap(),
                e["mean_y_m"].as_f64().unwrap()
            ),
            (x, y),
            "step {}",
            r[1]
        );
        assert_eq!(e["id"], format!("path1-step{}", r[1]));
    }
    let errors: Vec<&str> = replies
        .iter()
        .filter(|r| r["type"] == "error")
        .map(|r| r["message"].as_str().unwrap())
        .collect();
    assert_eq!(errors.len(), 8, "{errors:?}");
    for (e, says) in errors.iter().zip([
        "not a message",
        "not a message",
        "unknown variant `teleport`",
        "at most 10000 m",
        "missing field `dy_m`",
        "more than the 1048576 a message may have",
        "more than the 1000 a message may carry",
        "holds no cell centre",
    ]) {
        assert!(e.contains(says), "{e} (wanted {says})");
    }
    // The belief after the bad lines is the one before them.
    let (last, after) = (est[est.len() - 2], est[est.len() - 1]);
    for k in [
        "mean_x_m",
        "mean_y_m",
        "cov_m2",
        "entropy_nats",
        "mass_within_50_m",
    ] {
        assert_eq!(last[k], after[k], "{k}");
    }
    assert_eq!(after["messages"].as_u64().unwrap(), good as u64 + 1);
    assert_eq!(last["converged"], true, "{last}");
}

#[test]
fn resets_replace_the_belief() {
    let f = fixture(1, 200.0, 2);
    let p = &f.paths["paths"][0]["latlon_deg"][0];
    let (lat, lon) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
    let mut input = path_lines(&f, 0);
    input.truncate(5);
    input.push(r#"{"type":"reset","prior":"uniform"}"#.to_owned());
    input.push(r#"{"type":"estimate"}"#.to_owned());
    input.push(
        json!({"type": "reset", "prior": {"circle": {"lat_deg": lat, "lon_deg": lon, "radius_m": 60.0}}})
            .to_string(),
    );
    input.push(r#"{"type":"estimate"}"#.to_owned());
    input.push(r#"{"type":"reset","prior":"gaussian"}"#.to_owned());
    let replies = serve(&f, &[], &input);
    let est = estimates(&replies);
    let uniform = est[est.len() - 2];
    let cells = 5152.0f64; // the Helsinki grid at the default 18.25 m cells (a test of its own)
    assert!(
        (uniform["entropy_nats"].as_f64().unwrap() - cells.ln()).abs() < 1e-3,
        "{uniform}"
    );
    assert_eq!(uniform["lost"], false);
    let circle = est[est.len() - 1];
    assert!(
        circle["mass_within_100_m"].as_f64().unwrap() > 0.999,
        "{circle}"
    );
    assert!(
        (circle["mean_lat_deg"].as_f64().unwrap() - lat).abs() < 3e-4,
        "{circle}"
    );
    assert!(
        replies.last().unwrap()["message"]
            .as_str()
            .unwrap()
            .contains("unknown prior `gaussian`")
    );
    // The particle filter draws its particles from the region.
    let circle_line = json!({"type": "reset", "prior": {"circle": {"lat_deg": lat, "lon_deg": lon, "radius_m": 60.0}}}).to_string();
    let replies = serve(
        &f,
        &["--filter", "particle", "--particles", "2000"],
        &[circle_line, r#"{"type":"estimate"}"#.to_owned()],
    );
    let e = &replies[0];
    assert!(e["mass_within_100_m"].as_f64().unwrap() > 0.99, "{e}");
    assert!(
        (e["mean_lat_deg"].as_f64().unwrap() - lat).abs() < 3e-4,
        "{e}"
    );
    // The caps are options.
    let three = json!({"type": "annotations", "id": "a", "annotations": [
        {"tags": {"amenity": "cafe"}}, {"tags": {"shop": "bakery"}}, {"tags": {"name": "X"}}]});
    let long = format!(r#"{{"type":"estimate","pad":"{}"}}"#, "x".repeat(5000));
    let replies = serve(
        &f,
        &["--max-annotations", "2", "--max-line-bytes", "4096"],
        &[three.to_string(), long],
    );
    assert!(
        replies[0]["message"]
            .as_str()
            .unwrap()
            .contains("more than the 2 a message")
    );
    assert!(
        replies[1]["message"]
            .as_str()
            .unwrap()
            .contains("more than the 4096")
    );
}

/// Reads answers from a running `loci serve` until `n` estimates came.
fn read_estimates(r: &mut impl BufRead, n: usize) -> Vec<Value> {
    let mut out = Vec::new();
    while out.len() < n {
        let mut l = String::new();
        assert!(r.read_line(&mut l).unwrap() > 0, "serve ended early");
        let v: Value = serde_json::from_str(&l).unwrap();
        if v["type"] == "estimate" {
            out.push(v);
        }
    }
    out
}

#[test]
fn a_session_killed_after_a_checkpoint_and_restored_ends_where_an_uninterrupted_one_does() {
    let f = fixture(1, 400.0, 6);
    killed_and_restored(&f, &[]);
    // The particle filter's state too (particles, weights, its draw counters).
    killed_and_restored(&f, &["--filter", "particle", "--particles", "3000"]);
}

fn killed_and_restored(f: &Fixture, filter: &[&str]) {
    let input = path_lines(f, 0);
    let whole = serve(f, filter, &input);
    let end = estimates(&whole).last().copied().unwrap().clone();
    let ckpt = f.dir.join("s.ckpt").display().to_string();
    // 20 messages (10 observations), a checkpoint every 5: the last after message 20.
    let mut extra = vec!["--checkpoint-every", "5", "--checkpoint", ckpt.as_str()];
    extra.extend_from_slice(filter);
    let mut child = spawn(&serve_args(f, &extra));
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    for l in &input[..20] {
        writeln!(stdin, "{l}").unwrap();
    }
    stdin.flush().unwrap();
    let seen = read_estimates(&mut stdout, 10);
    assert_eq!(seen.last().unwrap()["messages"], 19);
    // Message 20 (an odometry) has no answer: ask for one so that it surely was handled.
    writeln!(stdin, r#"{{"type":"estimate"}}"#).unwrap();
    stdin.flush().unwrap();
    let at = read_estimates(&mut stdout, 1);
    assert_eq!(at[0]["messages"], 21);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    // The checkpoint holds message 20; the restored session takes the rest.
    let mut extra = vec!["--restore", ckpt.as_str()];
    extra.extend_from_slice(filter);
    let rest = serve(f, &extra, &input[20..]);
    let restored_end = estimates(&rest).last().copied().unwrap().clone();
    assert_eq!(restored_end, end);
    // A damaged checkpoint is refused, naming it.
    let mut bytes = std::fs::read(&ckpt).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&ckpt, bytes).unwrap();
    let args = serve_args(f, &extra);
    let e = common::fails(&args);
    assert!(e.contains("s.ckpt") && e.contains("checksum"), "{e}");
}

#[test]
fn a_kidnapped_robot_is_lost_and_an_agreeing_one_is_not() {
    let f = fixture(6, 500.0, 9);
    // The two paths whose ends lie farthest apart.
    let pos = |i: usize, last: bool| {
        let p = f.paths["paths"][i]["positions_m"].as_array().unwrap();
        let q = if last { &p[p.len() - 1] } else { &p[0] };
        (q[0].as_f64().unwrap(), q[1].as_f64().unwrap())
    };
    let (mut a, mut b, mut far) = (0, 1, 0.0);
    for i in 0..6 {
        for j in 0..6 {
            let ((x0, y0), (x1, y1)) = (pos(i, true), pos(j, false));
            let d = (x0 - x1).hypot(y0 - y1);
            if i != j && d > far {
                (a, b, far) = (i, j, d);
            }
        }
    }
    assert!(far > 600.0, "{far}");
    // Path a, then (carried off) path b's observations with its odometry.
    let mut input = path_lines(&f, a);
    let split = estimates(&serve(&f, &[], &input)).len();
    input.push(json!({"type": "odometry", "dx_m": 0.0, "dy_m": 0.0}).to_string());
    input.extend(path_lines(&f, b));
    let est = serve(&f, &[], &input);
    let est = estimates(&est);
    let before = &est[..split];
    assert!(
        before.last().unwrap()["converged"] == true,
        "{:?}",
        before.last()
    );
    let lost_before: Vec<usize> = (0..split).filter(|&k| before[k]["lost"] == true).collect();
    assert!(
        lost_before.is_empty(),
        "lost while agreeing at {lost_before:?}"
    );
    let first_lost = est[split..]
        .iter()
        .position(|e| e["lost"] == true)
        .expect("never lost after the kidnapping");
    eprintln!(
        "kidnapped {far:.0} m: lost after {} observations (agreement {:?} → {:?})",
        first_lost + 1,
        before.last().unwrap()["agreement_nats"],
        est[split + first_lost]["agreement_nats"]
    );
    assert!(first_lost < 8, "{first_lost}");
}

#[test]
fn two_tcp_sessions_are_independent_and_a_connection_closed_mid_line_ends_only_itself() {
    let f = fixture(2, 200.0, 3);
    let mut args: Vec<&str> = serve_args(&f, &["--listen", "127.0.0.1:0"]);
    args.retain(|a| *a != "--stdio");
    let mut child = spawn(&args);
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let addr = loop {
        let mut l = String::new();
        assert!(err.read_line(&mut l).unwrap() > 0, "serve ended");
        if let Some(a) = l.trim().strip_prefix("serve: listening on ") {
            break a.to_owned();
        }
    };
    let run = |lines: Vec<String>| {
        let s = std::net::TcpStream::connect(&addr).unwrap();
        let mut w = s.try_clone().unwrap();
        let mut r = BufReader::new(s);
        let n = lines
            .iter()
            .filter(|l| l.contains("\"annotations\""))
            .count();
        for l in &lines {
            writeln!(w, "{l}").unwrap();
        }
        read_estimates(&mut r, n)
    };
    // A connection that sends half a line and closes.
    {
        let mut s = std::net::TcpStream::connect(&addr).unwrap();
        s.write_all(b"{\"type\":\"odometry\",\"dx_").unwrap();
    }
    let (l0, l1) = (path_lines(&f, 0), path_lines(&f, 1));
    let (e0, e1) = std::thread::scope(|sc| {
        let a = sc.spawn(|| run(l0.clone()));
        let b = sc.spawn(|| run(l1.clone()));
        (a.join().unwrap(), b.join().unwrap())
    });
    let alone0 = serve(&f, &[], &l0);
    let alone1 = serve(&f, &[], &l1);
    let strip = |v: &[Value]| -> Vec<Value> { v.to_vec() };
    assert_eq!(
        strip(&e0),
        estimates(&alone0).into_iter().cloned().collect::<Vec<_>>()
    );
    assert_eq!(
        strip(&e1),
        estimates(&alone1).into_iter().cloned().collect::<Vec<_>>()
    );
    child.kill().unwrap();
    child.wait().unwrap();
}

/// The example client (`examples/serve-client.py`, the standard library only) streams a path
/// through `loci serve --stdio` and ends converged near the path's true end.
#[test]
fn the_example_client_runs() {
    let f = fixture(1, 400.0, 6);
    let out = Command::new("python3")
        .arg("examples/serve-client.py")
        .args([
            &f.map,
            &f.dir.join("paths.json").display().to_string(),
            &f.sim,
        ])
        .env("LOCI_BIN", env!("CARGO_BIN_EXE_loci"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let last = lines.last().unwrap();
    let poses = last["poses"].as_u64().unwrap() as usize;
    assert_eq!(lines.len(), poses + 1);
    assert_eq!(lines[0]["header"]["frame_id"], "map");
    assert_eq!(lines[0]["pose"]["covariance"].as_array().unwrap().len(), 36);
    eprintln!("example client: {last}");
    assert!(
        last["converged"] == true && last["final_error_m"].as_f64().unwrap() < 50.0,
        "{last}"
    );
}

/// `loci bench serve` reports p50/p95 per message kind (speed is measured there, not here).
#[test]
fn bench_serve_reports_latency_per_message_kind() {
    let f = fixture(1, 100.0, 1);
    let out = common::ok(&[
        "bench",
        "serve",
        "--map",
        &f.map,
        "--panoramas",
        "10",
        "--seed",
        "3",
        "--json",
    ]);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["cells"], 5152);
    assert_eq!(v["messages"]["annotations"]["count"], 10);
    for kind in ["annotations", "odometry", "estimate"] {
        let m = &v["messages"][kind];
        assert!(
            m["p50_ms"].as_f64().unwrap() > 0.0
                && m["p95_ms"].as_f64().unwrap() >= m["p50_ms"].as_f64().unwrap(),
            "{kind}: {m}"
        );
    }
}

/// The input queue's policy: when pictures come faster than the extractor reads them, the
/// newest panorama wins — an older one still waiting is answered as dropped — and odometry
/// between them is never dropped. The OCR extractor reads the real panorama (about a second
/// each here), so three panoramas written at once cannot all be read before the third
/// arrives.
#[test]
fn the_newest_panorama_wins_and_odometry_is_never_dropped() {
    signs::models();
    let f = fixture(1, 100.0, 1);
    let pano = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/city-panorama-signs.png")
        .display()
        .to_string();
    let mut lines = Vec::new();
    for i in 0..3 {
        lines.push(json!({"type": "panorama", "id": format!("p{i}"), "path": pano}).to_string());
        lines.push(json!({"type": "odometry", "dx_m": 1.0, "dy_m": 0.0}).to_string());
    }
    lines.push(r#"{"type":"estimate"}"#.to_owned());
    let mut args = vec!["serve", "--map", &f.map, "--stdio", "--observations", "msm"];
    args.extend(["--extractor", "ocr"]);
    let mut child = spawn(&args);
    let mut stdin = child.stdin.take().unwrap();
    stdin
        .write_all((lines.join("\n") + "\n").as_bytes())
        .unwrap();
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let replies: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // One answer per panorama and one for the estimate request.
    assert_eq!(replies.len(), 4, "{replies:?}");
    let dropped = replies[..3]
        .iter()
        .filter(|r| r["type"] == "error" && r["message"].as_str().unwrap().contains("dropped"))
        .count();
    assert!(dropped >= 1, "{replies:?}");
    assert_eq!(replies[2]["type"], "estimate", "{replies:?}");
    assert_eq!(replies[2]["id"], "p2");
    // Every odometry was applied: 3 of them, and the panoramas read.
    let last = &replies[3];
    assert_eq!(
        last["messages"].as_u64().unwrap(),
        3 + (3 - dropped as u64) + 1,
        "{last}"
    );
}

/// A belief exported by one session (`belief`, `.npy`) seeds another (`reset` with `npy`):
/// the second starts where the first is (multi-robot hand-over); a file of another shape is
/// refused, naming both shapes.
#[test]
fn a_belief_written_by_one_session_seeds_another() {
    let f = fixture(1, 300.0, 5);
    let npy = f.dir.join("a.npy").display().to_string();
    let mut lines = path_lines(&f, 0);
    lines.push(json!({"type": "belief", "top_k": 3}).to_string());
    lines.push(json!({"type": "belief", "path": npy}).to_string());
    let a = serve(&f, &[], &lines);
    // The most probable cells, most probable first, near the estimate.
    let top = &a[a.len() - 2]["top_cells"];
    let top = top.as_array().unwrap();
    assert_eq!(top.len(), 3);
    let p: Vec<f64> = top
        .iter()
        .map(|c| c["probability"].as_f64().unwrap())
        .collect();
    assert!(p[0] >= p[1] && p[1] >= p[2] && p[0] > 0.0, "{p:?}");
    let told = a.last().unwrap();
    assert_eq!(told["type"], "belief", "{told}");
    let (rows, cols) = (
        told["rows"].as_u64().unwrap(),
        told["cols"].as_u64().unwrap(),
    );
    assert_eq!(rows * cols, 5152);
    let end = estimates(&a).last().copied().unwrap().clone();
    let b = serve(
        &f,
        &[],
        &[
            json!({"type": "reset", "prior": {"npy": {"path": npy}}}).to_string(),
            r#"{"type":"estimate"}"#.to_owned(),
        ],
    );
    let start = &b[0];
    for k in ["mean_x_m", "mean_y_m", "mass_within_50_m"] {
        let (x, y) = (end[k].as_f64().unwrap(), start[k].as_f64().unwrap());
        assert!((x - y).abs() < 1e-4, "{k}: {x} vs {y}");
    }
    let small = f.dir.join("small.npy");
    loci_expert_wag::npy::write(
        &small,
        &loci_expert_wag::npy::Array2 {
            rows: 2,
            dim: 2,
            data: vec![1.0; 4],
        },
    )
    .unwrap();
    let e = serve(
        &f,
        &[],
        &[json!({"type": "reset", "prior": {"npy": {"path": small}}}).to_string()],
    );
    let m = e[0]["message"].as_str().unwrap();
    assert!(m.contains("is 2 × 2, the grid"), "{m}");
}

/// An experiment file given first configures the session as its flags would (its `paths`
/// and `output` are not used), and `--checkpoint-every` is refused with `--listen`.
#[test]
fn an_experiment_file_serves_as_its_flags_do() {
    let f = fixture(1, 200.0, 8);
    let script = f.dir.join("live.lua");
    std::fs::write(
        &script,
        format!(
            "return {{ map = {:?}, paths = 'not-used.json', output = 'not-used', experts = {{ {{ type = 'msm' }} }}, extractor = {{ type = 'replay', annotations = {:?} }} }}",
            f.map, f.sim
        ),
    )
    .unwrap();
    let lines = path_lines(&f, 0);
    let by_flags = serve(&f, &[], &lines);
    let mut child = spawn(&["serve", &script.display().to_string(), "--stdio"]);
    let mut stdin = child.stdin.take().unwrap();
    let input = lines.join("\n") + "\n";
    let writer = std::thread::spawn(move || stdin.write_all(input.as_bytes()));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let by_file: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(by_file, by_flags);
    let e = common::fails(&[
        "serve",
        "--map",
        &f.map,
        "--listen",
        "127.0.0.1:0",
        "--checkpoint-every",
        "5",
        "--checkpoint",
        "x.ckpt",
    ]);
    assert!(
        e.contains("--checkpoint-every writes one session's checkpoints"),
        "{e}"
    );
}
