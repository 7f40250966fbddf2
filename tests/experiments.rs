//! Lua experiment files: every script under `scripts/` dry-runs; strict keys, unknown
//! component types, includes (relative, cyclic), syntax errors and wrong shapes give clear
//! messages; a real run with per-expert weights and a Lua fusion rule.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{fails, ok};
use std::path::{Path, PathBuf};

fn lua_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            lua_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "lua") {
            out.push(p);
        }
    }
}

#[test]
fn every_script_under_scripts_dry_runs_and_prints_its_config() {
    let mut files = Vec::new();
    lua_files(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts"),
        &mut files,
    );
    assert!(files.len() >= 15, "{files:?}");
    for f in &files {
        let f = f.display().to_string();
        ok(&["run", &f, "--dry-run"]);
        let out = ok(&["print-config", &f]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(
            v["run"]["output"].as_str().unwrap().starts_with("out/"),
            "{f}"
        );
    }
    // The deltas resolve as intended.
    let cfg = |f: &str| -> serde_json::Value {
        serde_json::from_slice(&ok(&["print-config", f]).stdout).unwrap()
    };
    let c = cfg("scripts/helsinki/coarse.lua");
    assert_eq!(c["run"]["observations"]["msm"]["matcher"], "coarse");
    assert_eq!(c["run"]["grid"]["cell_size_m"], 20.0);
    let r = cfg("scripts/helsinki/loci-road-prior.lua");
    assert_eq!(
        r["run"]["observations"]["weights"],
        serde_json::json!([1.0, 0.5])
    );
    assert_eq!(r["sources"].as_array().unwrap().len(), 3);
    let m = cfg("scripts/monaco/loci.lua");
    assert_eq!(m["run"]["map"], "out/monaco/map.lmap");
    assert_eq!(m["run"]["observations"]["msm"]["matcher"], "learned");
    let o = cfg("scripts/helsinki/odometry.lua");
    assert_eq!(o["run"]["observations"]["observations"], "none");
}

#[test]
fn bad_scripts_fail_with_messages_naming_what_and_where() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let base = write(
        "base.lua",
        r#"return { map = "m.lmap", paths = "p.json", output = "out/x", experts = {} }"#,
    );
    let _ = base;
    // Unknown top-level key.
    let f = write(
        "top.lua",
        r#"return merge(include "base.lua", { outptu = "x" })"#,
    );
    let err = fails(&["print-config", &f]);
    assert!(
        err.contains("unknown field `outptu`") && err.contains("top.lua"),
        "{err}"
    );
    // Misspelt option deep inside, with its place (Lua's 1-based index).
    let f = write(
        "deep.lua",
        r#"return merge(include "base.lua", { experts = { { type = "msm", treshold = 0.5 } } })"#,
    );
    let err = fails(&["run", &f, "--dry-run"]);
    assert!(
        err.contains("experts[1]")
            && err.contains("unknown field `treshold`")
            && err.contains("deep.lua:1"),
        "{err}"
    );
    // Unknown component type lists the known ones.
    let f = write(
        "type.lua",
        r#"return merge(include "base.lua", { experts = { { type = "msn" } } })"#,
    );
    let err = fails(&["print-config", &f]);
    assert!(
        err.contains("msn") && err.contains("msm") && err.contains("plugin"),
        "{err}"
    );
    // Bad choice values name the option and the known values.
    let f = write(
        "agg.lua",
        r#"return merge(include "base.lua", { experts = { { type = "msm", aggregation = "mean" } } })"#,
    );
    let err = fails(&["print-config", &f]);
    assert!(
        err.contains("aggregation") && err.contains("log-odds"),
        "{err}"
    );
    // Syntax error: file and line.
    let f = write("syntax.lua", "return {\n  map = \"m\",\n  paths = = 3\n}\n");
    let err = fails(&["print-config", &f]);
    assert!(err.contains("syntax.lua:3"), "{err}");
    // Wrong shape.
    let f = write("shape.lua", "return 42");
    let err = fails(&["print-config", &f]);
    assert!(
        err.contains("must return a table") && err.contains("integer"),
        "{err}"
    );
    // Missing include, cyclic include.
    let f = write("missing.lua", r#"return include "nope.lua""#);
    let err = fails(&["print-config", &f]);
    assert!(err.contains("nope.lua"), "{err}");
    write("a.lua", r#"return include "b.lua""#);
    write("b.lua", r#"return include "a.lua""#);
    let err = fails(&[
        "print-config",
        &dir.path().join("a.lua").display().to_string(),
    ]);
    assert!(
        err.contains("cyclic include") && err.contains("a.lua → ") && err.contains("b.lua"),
        "{err}"
    );
    // Two built-in experts.
    let f = write(
        "two.lua",
        r#"return merge(include "base.lua", { experts = { { type = "msm" }, { type = "oracle" } } })"#,
    );
    let err = fails(&["print-config", &f]);
    assert!(
        err.contains("experts[2]") && err.contains("only one built-in expert"),
        "{err}"
    );
    // Includes resolve relative to the including file, from any working directory.
    std::fs::create_dir_all(dir.path().join("sub")).unwrap();
    let f = write(
        "sub/child.lua",
        r#"return merge(include "../base.lua", { output = "out/child" })"#,
    );
    let out = ok(&["print-config", &f]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["run"]["output"], "out/child");
}

#[test]
fn a_lua_experiment_runs_with_weights_and_a_fusion_rule() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 3, 500.0, 5);
    let script = |name: &str, body: &str| {
        let f = p(name);
        std::fs::write(
            &f,
            format!(
                r#"return {{ map = "{map}", paths = "{paths}", output = "{}", {body} }}"#,
                p(name.trim_end_matches(".lua"))
            ),
        )
        .unwrap();
        f
    };
    // The Lua experiment equals the same run from flags.
    let lua = script(
        "msm.lua",
        r#"experts = { { type = "msm", matcher = { type = "tag-similarity" } } }"#,
    );
    ok(&["run", &lua]);
    ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &p("flags"),
        "--observations",
        "msm",
        "--matcher",
        "tag-similarity",
    ]);
    let steps = |d: &str| std::fs::read_to_string(dir.path().join(d).join("steps.csv")).unwrap();
    assert_eq!(steps("msm"), steps("flags"));
    // A rule that silences the only expert: no step is observed.
    let silent = script(
        "silent.lua",
        r#"experts = { { type = "msm", matcher = { type = "tag-similarity" } } },
           fusion = { rule = function(step) return { msm = 0 } end }"#,
    );
    ok(&["run", &silent]);
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("silent/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(s["config"]["observed_steps"], 0);
    // Tempering changes the result; a rule naming an unknown expert is an error.
    let tempered = script(
        "tempered.lua",
        r#"experts = { { type = "msm", matcher = { type = "tag-similarity" }, weight = 0.5 } }"#,
    );
    ok(&["run", &tempered]);
    assert_ne!(steps("tempered"), steps("msm"));
    let bad = script(
        "bad-rule.lua",
        r#"experts = { { type = "msm", matcher = { type = "tag-similarity" } } },
           fusion = { rule = function(step) return { road = 1 } end }"#,
    );
    let err = fails(&["run", &bad]);
    assert!(
        err.contains("`road`") && err.contains("experts: msm"),
        "{err}"
    );
}
