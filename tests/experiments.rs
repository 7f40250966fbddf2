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

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dst = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_tree(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).unwrap();
        }
    }
}

/// `--dry-run` checks what a run needs without running a path: in a copy of `scripts/` with
/// the Helsinki inputs built (as scripts/README.md says) and the road-prior plugin where
/// its script names it, every Helsinki script passes, the fusion rule answers a synthetic
/// step, and the Monaco and far-field scripts, whose maps are not built here, fail naming the
/// missing file.
fn dry_runs_check_every_input(files: &[PathBuf]) {
    let tmp = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    copy_tree(&root.join("scripts"), &tmp.path().join("scripts"));
    let out = tmp.path().join("out/helsinki");
    std::fs::create_dir_all(&out).unwrap();
    let (map, paths) = (out.join("map.lmap"), out.join("paths.json"));
    ok(&[
        "map",
        "build",
        "data/helsinki.osm.pbf",
        "-o",
        map.to_str().unwrap(),
    ]);
    ok(&[
        "paths",
        "--map",
        map.to_str().unwrap(),
        "-o",
        paths.to_str().unwrap(),
        "--count",
        "2",
        "--length-m",
        "200",
    ]);
    let road = common::plugin_lib("loci-plugin-road-prior");
    let release = tmp.path().join("target/release");
    std::fs::create_dir_all(&release).unwrap();
    std::fs::copy(&road, release.join("libloci_plugin_road_prior.so")).unwrap();
    for f in files {
        let rel = f.strip_prefix(root).unwrap();
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_loci"))
            .args(["run", rel.to_str().unwrap(), "--dry-run"])
            .current_dir(tmp.path())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        let missing = if rel.to_string_lossy().contains("monaco") {
            Some("out/monaco/map.lmap")
        } else if rel.to_string_lossy().contains("far-field") {
            Some("out/demo/map.lmap")
        } else {
            None
        };
        if let Some(map) = missing {
            assert_eq!(o.status.code(), Some(1), "{}: {err}", rel.display());
            assert!(err.contains(map), "{}: {err}", rel.display());
        } else {
            assert!(o.status.success(), "{}: {err}", rel.display());
            assert!(
                err.contains(": ok (") && err.contains("2 paths inside"),
                "{err}"
            );
            if rel.ends_with("loci-fusion-rule.lua") {
                assert!(err.contains("the fusion rule answered"), "{err}");
            }
            if rel.ends_with("loci-road-prior.lua") {
                assert!(err.contains("(3 scripts; 2 experts;"), "{err}");
            }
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
    let tmp = tempfile::tempdir().unwrap();
    dry_runs_check_every_input(&files);
    for (i, f) in files.iter().enumerate() {
        let f = f.display().to_string();
        let out = ok(&["print-config", &f]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(v["output"].as_str().unwrap().starts_with("out/"), "{f}");
        // Round trips: the printed JSON and the printed Lua script resolve to the same
        // configuration (what runs is the resolved configuration).
        let json = tmp.path().join(format!("{i}.json"));
        std::fs::write(&json, &out.stdout).unwrap();
        let again = ok(&["print-config", &json.display().to_string()]);
        assert_eq!(
            serde_json::from_slice::<serde_json::Value>(&again.stdout).unwrap(),
            v,
            "{f} via JSON"
        );
        let lua = tmp.path().join(format!("{i}.lua"));
        std::fs::write(&lua, ok(&["print-config", &f, "--lua"]).stdout).unwrap();
        let again = ok(&["print-config", &lua.display().to_string()]);
        // (A fusion rule stays a reference to the script that holds the function.)
        let w: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
        assert_eq!(w, v, "{f} via Lua");
    }
    // The deltas resolve as intended.
    let cfg = |f: &str| -> serde_json::Value {
        serde_json::from_slice(&ok(&["print-config", f]).stdout).unwrap()
    };
    let c = cfg("scripts/helsinki/coarse.lua");
    assert_eq!(c["experts"][0]["type"], "msm");
    assert_eq!(c["experts"][0]["options"]["matcher"]["type"], "coarse");
    assert!(
        c["grid"]["cell_size_m"].is_null(),
        "the lattice-aligned default"
    );
    assert_eq!(c["experts"][0]["options"]["threshold"], 0.8);
    let r = cfg("scripts/helsinki/loci-road-prior.lua");
    assert_eq!(r["experts"][0]["weight"], 1.0);
    assert_eq!(r["experts"][1]["weight"], 0.5);
    let m = cfg("scripts/monaco/loci.lua");
    assert_eq!(m["map"], "out/monaco/map.lmap");
    assert_eq!(m["experts"][0]["options"]["matcher"]["type"], "learned");
    let o = cfg("scripts/helsinki/odometry.lua");
    assert_eq!(o["experts"], serde_json::json!([]));
    let rule = cfg("scripts/helsinki/loci-fusion-rule.lua");
    assert_eq!(
        rule["fusion"]["rule"]["script"],
        "scripts/helsinki/loci-fusion-rule.lua"
    );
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
    // Any experts multiply, built in or not; a bad weight names its expert.
    let f = write(
        "two.lua",
        r#"return merge(include "base.lua", { experts = { { type = "msm" }, { type = "oracle", weight = 0.5 } } })"#,
    );
    let two: serde_json::Value = serde_json::from_slice(&ok(&["print-config", &f]).stdout).unwrap();
    assert_eq!(two["experts"][1]["type"], "oracle");
    assert_eq!(two["experts"][1]["options"]["sigma_m"], 50.0);
    let f = write(
        "weight.lua",
        r#"return merge(include "base.lua", { experts = { { type = "msm" }, { type = "oracle", weight = -1 } } })"#,
    );
    let err = fails(&["print-config", &f]);
    assert!(
        err.contains("experts[2]") && err.contains("weight"),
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
    assert_eq!(v["output"], "out/child");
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
    // Provenance (issue 19): version, the map's checksum, the script and the path file with
    // their hashes (64-bit FNV-1a of the bytes); the flags run names no script.
    let summary = |d: &str| -> serde_json::Value {
        serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(d).join("summary.json")).unwrap(),
        )
        .unwrap()
    };
    let fnv = |path: &str| {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in std::fs::read(path).unwrap() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
        format!("{h:016x}")
    };
    let prov = &summary("msm")["provenance"];
    assert_eq!(prov["loci_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(prov["map"]["format_version"], 2);
    assert_eq!(prov["map"]["payload_crc32"].as_str().unwrap().len(), 8);
    let files = prov["files"].as_array().unwrap();
    let role = |r: &str| {
        files
            .iter()
            .find(|f| f["role"] == r)
            .unwrap_or_else(|| panic!("{r}: {files:?}"))
    };
    let canonical = std::fs::canonicalize(&lua).unwrap().display().to_string();
    assert_eq!(role("script")["path"], canonical.as_str());
    assert_eq!(role("script")["fnv1a64"], fnv(&lua).as_str());
    assert_eq!(role("paths")["fnv1a64"], fnv(&paths).as_str());
    let flags = &summary("flags")["provenance"]["files"];
    assert!(
        !flags
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["role"] == "script")
    );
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
    // The weights the rule actually used, per step: msm at 0 wherever it was informative.
    let weights = std::fs::read_to_string(dir.path().join("silent/fusion_weights.csv")).unwrap();
    let mut lines = weights.lines();
    assert_eq!(lines.next(), Some("path_id,step,msm"));
    let rows: Vec<&str> = lines.collect();
    assert!(rows.iter().any(|l| l.ends_with(",0")), "{weights}");
    assert!(
        rows.iter().all(|l| l.ends_with(",0") || l.ends_with(',')),
        "{weights}"
    );
    assert!(!dir.path().join("msm/fusion_weights.csv").exists());
    // Two experts of one type are two keys (`msm#1`, `msm#2`): a rule weights them apart, and
    // the weights file and the timings name them so.
    let twins = script(
        "twins.lua",
        r#"experts = { { type = "msm", matcher = { type = "tag-similarity" } },
                       { type = "msm", matcher = { type = "coarse" } } },
           fusion = { rule = function(step)
             assert(step.experts[1].name == "msm#1" and step.experts[2].name == "msm#2")
             return { ["msm#1"] = 1, ["msm#2"] = 0 }
           end }"#,
    );
    ok(&["run", &twins]);
    let weights = std::fs::read_to_string(dir.path().join("twins/fusion_weights.csv")).unwrap();
    let mut lines = weights.lines();
    assert_eq!(lines.next(), Some("path_id,step,msm#1,msm#2"));
    assert!(
        lines.any(|l| l.ends_with(",1,0")),
        "the rule's weights per key: {weights}"
    );
    let timing: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("twins/timing.json")).unwrap(),
    )
    .unwrap();
    for key in ["expert:msm#1", "expert:msm#2"] {
        assert!(timing["per_step_s"][key].is_number(), "{key}: {timing}");
    }
    // With msm#2 weighted 0 the run is the tag-similarity expert alone.
    let alone = std::fs::read_to_string(dir.path().join("msm/steps.csv")).unwrap();
    let both = std::fs::read_to_string(dir.path().join("twins/steps.csv")).unwrap();
    assert_eq!(
        both, alone,
        "weight 0 leaves the second expert out of the product"
    );
    // Printed, converted back and run: the same result, the rule included.
    let mut printed: serde_json::Value =
        serde_json::from_slice(&ok(&["print-config", &silent]).stdout).unwrap();
    assert_eq!(printed["fusion"]["rule"]["script"], silent.as_str());
    printed["output"] = p("silent-json").into();
    let json = p("silent.json");
    std::fs::write(&json, printed.to_string()).unwrap();
    ok(&["run", &json]);
    assert_eq!(steps("silent-json"), steps("silent"));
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

/// Experiment scripts and fusion rules run in a sandbox: no commands, no files but
/// `include`, a time budget (an endless loop fails within seconds, when loading and per
/// rule call) and a memory limit. Each of these ran or hung before the sandbox.
#[test]
fn scripts_cannot_run_commands_read_files_loop_forever_or_exhaust_memory() {
    let tmp = tempfile::tempdir().unwrap();
    let marker = tmp.path().join("pwned");
    let m = marker.display().to_string();
    let write = |name: &str, body: &str| {
        let p = tmp.path().join(name);
        std::fs::write(&p, body).unwrap();
        p.display().to_string()
    };
    let base = "return { map = 'm.lmap', paths = 'p.json', output = 'out/x', experts = {} }";
    for (name, body, says) in [
        (
            "exec.lua",
            format!("os.execute('touch {m}')\n{base}"),
            "execute",
        ),
        ("popen.lua", format!("io.popen('touch {m}')\n{base}"), "io"),
        ("open.lua", format!("io.open('{m}', 'w')\n{base}"), "io"),
        (
            "require.lua",
            format!("require('os').execute('touch {m}')\n{base}"),
            "require",
        ),
        (
            "dofile.lua",
            format!("dofile('/etc/passwd')\n{base}"),
            "dofile",
        ),
        (
            "load.lua",
            format!("load('os.execute(\"touch {m}\")')()\n{base}"),
            "load",
        ),
        (
            "loop.lua",
            format!("while true do end\n{base}"),
            "time limit",
        ),
        (
            "memory.lua",
            format!(
                "local t = {{}} for i = 1, 1e9 do t[i] = string.rep('x', 4096) .. i end\n{base}"
            ),
            "memory",
        ),
        (
            "rep.lua",
            format!("local s = string.rep('x', 1 << 30)\n{base}"),
            "memory",
        ),
        (
            "huge.lua",
            format!("local s = string.rep('x', 1 << 40)\n{base}"),
            "too large",
        ),
    ] {
        let f = write(name, &body);
        let e = fails(&["print-config", &f]);
        assert!(e.contains(says), "{name}: {e}");
        if says == "time limit" {
            assert!(e.contains("loop.lua:1:"), "{name}: {e}");
        }
        assert!(!marker.exists(), "{name} ran a command");
    }
    // What stays: string, table, math, utf8, os.time/os.clock, print (to stderr), include.
    let ok_script = write(
        "fine.lua",
        "local t = os.time() + os.clock() + math.floor(2.5) + utf8.len('ä') + #table.concat({'a'})\nprint('computed', t)\nreturn { map = 'm.lmap', paths = 'p.json', output = string.format('out/%s', 'fine'), experts = {} }",
    );
    let out = ok(&["print-config", &ok_script]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("computed"));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["output"], "out/fine");
    // A fusion rule that never returns stops the run at its first step, naming the limit.
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 1, 100.0, 3);
    let rule = write(
        "rule.lua",
        &format!(
            "return {{ map = {map:?}, paths = {paths:?}, output = {:?}, experts = {{ {{ type = 'oracle' }} }}, fusion = {{ rule = function(step) while true do end end }} }}",
            tmp.path().join("rule-out").display().to_string()
        ),
    );
    let e = fails(&["run", &rule]);
    assert!(e.contains("time limit") && e.contains("rule.lua"), "{e}");
}

/// Issue 28 item 6: the seven ways the instruction hook alone could be escaped end within the
/// time limit plus 5 s, with a message naming the limit they hit: protected calls in a loop
/// (`pcall`, `coroutine.resume`, `xpcall` with a looping handler) re-raise the expired limit,
/// C-level loops are refused up front (`string.rep` of an empty string, `table.move`,
/// backtracking patterns), `__gc` and `__tostring` metamethods are refused, and a fusion
/// rule stuck inside a C function is ended by the watchdog — the run's output folder left as
/// a failed run leaves it (no `.loci-lock`).
#[test]
fn lua_time_limit_escapes_end_within_the_limit() {
    let tmp = tempfile::tempdir().unwrap();
    let write = |name: &str, body: &str| {
        let p = tmp.path().join(name);
        std::fs::write(&p, body).unwrap();
        p.display().to_string()
    };
    let base = "return { map = 'm.lmap', paths = 'p.json', output = 'out/x', experts = {} }";
    let cases = [
        (
            "pcall.lua",
            "while true do pcall(function() while true do end end) end",
            "time limit of 10 s",
        ),
        (
            "resume.lua",
            "while true do coroutine.resume(coroutine.create(function() while true do end end)) end",
            "time limit of 10 s",
        ),
        (
            "xpcall.lua",
            "while true do xpcall(function() while true do end end, function(m) while true do end end) end",
            "time limit of 10 s",
        ),
        (
            "rep.lua",
            "local s = string.rep('', 2^62)",
            "copies of an empty string, more than the 16777216",
        ),
        (
            "move.lua",
            "table.move({}, 1, math.maxinteger - 1, 2)",
            "elements, more than the 16777216 a configuration script may move",
        ),
        (
            "pattern.lua",
            "string.find(string.rep('a', 40), string.rep('a*', 40) .. 'b')",
            "(at most 1e10 in a configuration script)",
        ),
        (
            "gc.lua",
            "setmetatable({}, { __gc = function() while true do end end }) collectgarbage()",
            "`__gc` is not allowed",
        ),
        (
            "tostring.lua",
            "error(setmetatable({}, { __tostring = function() while true do end end }))",
            "`__tostring` is not allowed",
        ),
    ];
    let files: Vec<(String, &str)> = cases
        .iter()
        .map(|(name, body, says)| (write(name, &format!("{body}\n{base}")), *says))
        .collect();
    std::thread::scope(|scope| {
        for (f, says) in &files {
            scope.spawn(move || {
                let t0 = std::time::Instant::now();
                let e = fails(&["print-config", f]);
                let took = t0.elapsed().as_secs_f64();
                assert!(e.contains(says), "{f}: {e}");
                assert!(took < 15.0, "{f}: {took:.1} s");
            });
        }
    });
    // A fusion rule stuck inside a C function (an unanchored pattern over a megabyte: about
    // 5·10¹¹ steps the hook cannot interrupt) is ended by the watchdog 2 s past its 2 s
    // limit; the folder the run created is removed with its lock.
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 1, 100.0, 3);
    let out = tmp.path().join("stuck-out");
    let rule = write(
        "stuck.lua",
        &format!(
            "return {{ map = {map:?}, paths = {paths:?}, output = {:?}, experts = {{ {{ type = 'oracle' }} }}, fusion = {{ rule = function(step) local s = string.rep('a', 1000000) string.find(s, '.-b') return {{}} end }} }}",
            out.display().to_string()
        ),
    );
    let t0 = std::time::Instant::now();
    let e = fails(&["run", &rule]);
    assert!(t0.elapsed().as_secs_f64() < 2.0 + 5.0 + 5.0, "{e}");
    assert!(
        e.contains("stuck.lua") && e.contains("after its time limit of 2 s"),
        "{e}"
    );
    assert!(!out.join(".loci-lock").exists() && !out.exists(), "{e}");
}

/// `loci run A.lua B.lua`: experiments on the same map and paths run together (one
/// extraction and one scoring per identical expert per pose) and each writes what it writes
/// alone, bit for bit; experiments on different inputs, or writing to one folder, are refused.
#[test]
fn experiments_run_together_write_what_they_write_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 3, 400.0, 5);
    let d = |p: &str| tmp.path().join(p).display().to_string();
    let script = |name: &str, out: &str, experts: &str, paths: &str| {
        let file = d(&format!("{name}.lua"));
        std::fs::write(
            &file,
            format!(
                "return {{ map = {map:?}, paths = {paths:?}, output = {:?},\n  extractor = {{ type = \"simulated\", seed = 4 }},\n  experts = {experts} }}\n",
                d(out)
            ),
        )
        .unwrap();
        file
    };
    let msm = r#"{ { type = "msm", matcher = { type = "tag-similarity" } } }"#;
    let both = r#"{ { type = "msm", matcher = { type = "tag-similarity" } }, { type = "oracle", sigma_m = 80.0, weight = 0.3 } }"#;
    let steps = |out: &str| std::fs::read(tmp.path().join(out).join("steps.csv")).unwrap();
    ok(&["run", &script("a", "alone-a", msm, &paths)]);
    ok(&["run", &script("b", "alone-b", both, &paths)]);
    let (a, b) = (
        script("a2", "together-a", msm, &paths),
        script("b2", "together-b", both, &paths),
    );
    ok(&["run", &a, &b]);
    assert!(steps("alone-a") == steps("together-a"));
    assert!(steps("alone-b") == steps("together-b"));
    assert!(steps("alone-a") != steps("alone-b"));
    let summary = |out: &str| -> serde_json::Value {
        serde_json::from_str(
            &std::fs::read_to_string(tmp.path().join(out).join("summary.json")).unwrap(),
        )
        .unwrap()
    };
    assert_eq!(
        summary("alone-b")["final_error_m"],
        summary("together-b")["final_error_m"]
    );
    // Other paths, or one output folder for both, are refused before anything runs.
    let other = d("other.json");
    std::fs::copy(&paths, &other).unwrap();
    let e = fails(&["run", &a, &script("c", "together-c", msm, &other)]);
    assert!(e.contains("the same `paths`"), "{e}");
    let e = fails(&["run", &a, &script("d", "together-a", both, &paths)]);
    assert!(e.contains("write to the same output"), "{e}");
}
