//! The particle filter end to end: `--filter particle` and Lua `filter = { type = "particle" }`
//! on the bundled Helsinki extract, against the histogram filter on the same paths; the
//! same steps from its plugin; its bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{fails, ok};
use std::collections::BTreeMap;
use std::path::Path;

/// Per path: (error of the mean estimate at the last step — the final error —, mass within
/// 100 m at the last step).
fn last_rows(dir: &Path) -> BTreeMap<usize, (f64, f64)> {
    let steps = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    let mut out = BTreeMap::new();
    for line in steps.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let id: usize = f[0].parse().unwrap();
        out.insert(id, (f[6].parse().unwrap(), f[5].parse().unwrap()));
    }
    out
}

#[test]
fn particles_and_histogram_agree_under_an_informative_oracle_and_runs_are_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 6, 800.0, 4);
    let run = |out: &str, extra: &[&str]| {
        let mut args = vec![
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            out,
            "--observations",
            "oracle",
        ];
        args.extend_from_slice(extra);
        ok(&args);
    };
    run(&p("hist"), &[]);
    run(
        &p("pf"),
        &[
            "--filter",
            "particle",
            "--particles",
            "20000",
            "--filter-seed",
            "7",
        ],
    );
    let (h, f) = (
        last_rows(Path::new(&p("hist"))),
        last_rows(Path::new(&p("pf"))),
    );
    assert_eq!(h.len(), 6);
    for (id, (err_h, m_h)) in &h {
        let (err_p, m_p) = f[id];
        // Both converge onto the truth (the oracle's σ is 50 m) …
        assert!(
            *err_h < 25.0 && err_p < 25.0,
            "path {id}: errors {err_h} / {err_p}"
        );
        // … and agree: means within a cell (18.25 m) of each other's distance to the truth,
        // mass within 100 m within 0.1 (the particle estimate of a mass near 0.9 has a
        // standard error ≈ √(0.09/ESS) < 0.01 at ESS ≥ 1000; the rest is the filters'
        // different motion diffusion: the grid's bilinear shift spreads the belief more).
        assert!(
            (err_h - err_p).abs() < 18.25,
            "path {id}: {err_h} vs {err_p}"
        );
        assert!(
            (m_h - m_p).abs() < 0.1,
            "path {id}: mass within 100 m {m_h} vs {m_p}"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("pf/summary.json")).unwrap()).unwrap();
    assert_eq!(
        summary["config"]["experiment"]["filter"]["type"],
        "particle"
    );
    assert_eq!(
        summary["config"]["experiment"]["filter"]["options"]["particles"],
        20000
    );
    assert_eq!(
        summary["config"]["experiment"]["filter"]["options"]["seed"],
        7
    );

    // The same seed gives the same bytes, from flags and from Lua; another seed does not.
    run(
        &p("pf2"),
        &[
            "--filter",
            "particle",
            "--particles",
            "20000",
            "--filter-seed",
            "7",
        ],
    );
    let steps = |d: &str| std::fs::read_to_string(Path::new(&p(d)).join("steps.csv")).unwrap();
    assert_eq!(steps("pf"), steps("pf2"));
    let lua = p("pf.lua");
    std::fs::write(
        &lua,
        format!(
            r#"return {{ map = "{map}", paths = "{paths}", output = "{}",
                 filter = {{ type = "particle", particles = 20000, seed = 7 }},
                 experts = {{ {{ type = "oracle" }} }} }}"#,
            p("pf-lua")
        ),
    )
    .unwrap();
    ok(&["run", &lua]);
    assert_eq!(steps("pf"), steps("pf-lua"));
    run(
        &p("pf3"),
        &[
            "--filter",
            "particle",
            "--particles",
            "20000",
            "--filter-seed",
            "8",
        ],
    );
    assert_ne!(steps("pf"), steps("pf3"));
}

#[test]
fn bad_particle_options_are_refused_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 2, 300.0, 1);
    let base = ["run", "--map", &map, "--paths", &paths, "-o"];
    let with = |out: &str, extra: &[&str]| {
        let mut a: Vec<&str> = base.to_vec();
        a.push(out);
        a.extend_from_slice(extra);
        a.iter().map(|s| s.to_string()).collect::<Vec<String>>()
    };
    let run_fails = |out: &str, extra: &[&str]| {
        let a = with(out, extra);
        let r: Vec<&str> = a.iter().map(String::as_str).collect();
        let e = fails(&r);
        assert!(!Path::new(out).join("steps.csv").exists());
        e
    };
    let e = run_fails(&p("a"), &["--filter", "particle", "--particles", "0"]);
    assert!(e.contains("filter.particles = 0"), "{e}");
    // A billion particles per path in flight: refused with the memory estimate.
    let e = run_fails(
        &p("b"),
        &["--filter", "particle", "--particles", "1000000000"],
    );
    assert!(
        e.contains("filter.particles = 1000000000")
            && e.contains("this process may still allocate"),
        "{e}"
    );
    // Issue 28 item 13: the limit is what the process may really allocate, not the machine's
    // RAM: 2^27 particles under a 6 GB address-space limit (as under Slurm `--mem` or
    // `ulimit -v`) are refused up front, naming the limit, instead of aborting mid-run.
    let a = with(
        &p("e"),
        &["--filter", "particle", "--particles", "134217728"],
    );
    let quoted: Vec<String> = a.iter().map(|s| format!("'{s}'")).collect();
    let out = std::process::Command::new("bash")
        .arg("-c")
        .arg(format!(
            "ulimit -v 6000000 && exec '{}' {}",
            env!("CARGO_BIN_EXE_loci"),
            quoted.join(" ")
        ))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{e}");
    assert!(
        e.contains("filter.particles = 134217728") && e.contains("RLIMIT_AS (ulimit -v)"),
        "{e}"
    );
    assert!(!Path::new(&p("e")).join("steps.csv").exists());
    let e = run_fails(
        &p("c"),
        &["--filter", "particle", "--uniform-fraction", "1.5"],
    );
    assert!(e.contains("uniform_fraction"), "{e}");
    let e = run_fails(&p("d"), &["--particles", "100"]);
    assert!(e.contains("apply to --filter particle"), "{e}");
    let e = run_fails(
        &p("e"),
        &[
            "--filter",
            "particle",
            "--filter-options",
            r#"{"particle": 5}"#,
        ],
    );
    assert!(
        e.contains("is built in and takes its options from flags"),
        "{e}"
    );
}
