//! Dynamic plugins end to end: the example and fixture plugins are built as shared libraries
//! (in their own target directory, so this test does not wait on the outer cargo), inspected
//! with `loci plugin info`, and used in runs — the MSM expert's plugin build must give the
//! same steps as the built-in expert, the replay-extractor plugin the same as the built-in
//! replay, and a bad plugin a clear error without taking the host down.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

mod common;
use common::ok;

fn lib(name: &str) -> String {
    common::plugin_lib(name)
}

fn fails(args: &[&str], needle: &str) {
    let err = common::fails(args);
    assert!(err.contains(needle), "loci {args:?}: {err}");
}

#[test]
fn plugin_info_names_kind_and_version_and_refuses_bad_libraries() {
    for (crate_name, name, kind) in [
        ("loci-plugin-msm", "msm", "expert"),
        ("loci-plugin-bearing", "bearing", "expert"),
        ("loci-plugin-wag", "wag", "expert"),
        ("loci-plugin-template", "fix-prior", "expert"),
        ("loci-plugin-road-prior", "road-prior", "expert"),
        ("loci-plugin-replay", "replay-plugin", "extractor"),
        ("loci-plugin-particle", "particle-plugin", "filter"),
    ] {
        let out = ok(&["plugin", "info", &lib(crate_name), "--json"]);
        let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(m["name"], name);
        assert_eq!(m["kind"], kind);
        assert_eq!(m["abi_version"], "1.2");
        // None of these declares itself a simulator (the manifest, ABI 1.2).
        assert_eq!(m["simulator"], false);
        assert_eq!(m["version"], env!("CARGO_PKG_VERSION"));
    }
    fails(
        &["plugin", "info", &lib("loci-test-plugin-abi-mismatch")],
        "plugin ABI version 2.0 is incompatible with this host's 1.2",
    );
    fails(
        &["plugin", "info", "README.md"],
        "not a loadable plugin library",
    );
    // A plugin whose options schema is not valid JSON is refused when it is registered,
    // with its path.
    let bad = lib("loci-test-plugin-bad-schema");
    let err = common::fails(&["plugin", "list", "--plugin", &bad]);
    assert!(
        err.contains(&bad) && err.contains("options schema is not valid"),
        "{err}"
    );
    // The road prior declares its options: listed with their defaults, checked strictly.
    let road = lib("loci-plugin-road-prior");
    let out = ok(&["plugin", "list", "--plugin", &road, "--json"]);
    let listed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let entry = listed
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["name"] == "road-prior")
        .unwrap();
    assert_eq!(
        entry["options"],
        serde_json::json!({"sigma_m": 15.0, "cap_m": 60.0})
    );
    let msm = listed
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["name"] == "msm")
        .unwrap();
    // (This is the built-in msm: the plugin of the same name is skipped.)
    assert_eq!(msm["options"]["matcher"]["type"], "learned");
    assert_eq!(msm["options"]["threshold"], 0.8);
    assert_eq!(msm["options"]["sigma_l"], 0.4673);
    assert!(msm["option_docs"].as_array().unwrap().len() == 5);
    // The plugin build declares the built-in's defaults (issue 19): the learned matcher.
    let out = ok(&["plugin", "info", &lib("loci-plugin-msm"), "--json"]);
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let schema = &info["options_schema"];
    assert_eq!(schema["matcher"]["default"], "learned");
    assert_eq!(schema["threshold"]["default"], msm["options"]["threshold"]);
    assert_eq!(schema["sigma_l"]["default"], msm["options"]["sigma_l"]);
    assert_eq!(
        schema["aggregation"]["default"],
        msm["options"]["aggregation"]
    );
    fails(
        &["plugin", "info", "no/such/plugin.so"],
        "no such plugin file",
    );
}

#[test]
fn plugin_builds_give_the_same_runs_as_the_built_in_components() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 4, 600.0, 3);
    let run = |out: &str, extra: &[&str]| {
        let mut args = vec!["run", "--map", &map, "--paths", &paths, "-o", out];
        args.extend_from_slice(extra);
        ok(&args);
        std::fs::read_to_string(Path::new(out).join("steps.csv")).unwrap()
    };
    // The MSM expert: built in vs its cdylib build, with the defaults (the learned matcher
    // and the shipped model) and with the tag-similarity matcher.
    let msm = lib("loci-plugin-msm");
    let learned_builtin = run(&p("learned-builtin"), &["--observations", "msm"]);
    let learned_plugin = run(
        &p("learned-plugin"),
        &[
            "--observations",
            "plugins",
            "--expert-plugin",
            &msm,
            "--expert-plugin-options",
            "{}",
        ],
    );
    assert_eq!(learned_builtin, learned_plugin);
    let builtin = run(
        &p("builtin"),
        &["--observations", "msm", "--matcher", "tag-similarity"],
    );
    assert_ne!(learned_builtin, builtin);
    let plugin = run(
        &p("plugin"),
        &[
            "--observations",
            "plugins",
            "--expert-plugin",
            &msm,
            "--expert-plugin-options",
            r#"{"matcher": "tag-similarity"}"#,
        ],
    );
    assert_eq!(builtin, plugin);
    assert!(builtin.lines().count() > 40);
    // The far-field expert: built in vs its cdylib build, on the simulator's far reports.
    let far_builtin = run(
        &p("far-builtin"),
        &["--observations", "bearing", "--sim-far"],
    );
    let far_plugin = run(
        &p("far-plugin"),
        &[
            "--observations",
            "plugins",
            "--expert-plugin",
            &lib("loci-plugin-bearing"),
            "--sim-far",
        ],
    );
    assert_eq!(far_builtin, far_plugin);
    assert_ne!(
        far_builtin,
        run(&p("far-none"), &["--observations", "none"])
    );
    // The particle filter: built in vs its cdylib build (by path, and by name from
    // LOCI_PLUGIN_PATH), same seed → same steps; each path's instance gets its path id.
    let pf_builtin = run(
        &p("pf-builtin"),
        &[
            "--observations",
            "oracle",
            "--filter",
            "particle",
            "--particles",
            "5000",
            "--filter-seed",
            "3",
        ],
    );
    let particle = lib("loci-plugin-particle");
    let pf_plugin = run(
        &p("pf-plugin"),
        &[
            "--observations",
            "oracle",
            "--filter",
            "plugin",
            "--filter-options",
            &format!(r#"{{"library": "{particle}", "options": {{"particles": 5000, "seed": 3}}}}"#),
        ],
    );
    assert_eq!(pf_builtin, pf_plugin);
    let by_name = Command::new(env!("CARGO_BIN_EXE_loci"))
        .args([
            "run",
            "--map",
            &map,
            "--paths",
            &paths,
            "-o",
            &p("pf-name"),
            "--observations",
            "oracle",
        ])
        .args([
            "--filter",
            "particle-plugin",
            "--filter-options",
            r#"{"particles": 5000, "seed": 3}"#,
        ])
        .env("LOCI_PLUGIN_PATH", Path::new(&particle).parent().unwrap())
        .output()
        .unwrap();
    assert!(
        by_name.status.success(),
        "{}",
        String::from_utf8_lossy(&by_name.stderr)
    );
    assert_eq!(
        pf_builtin,
        std::fs::read_to_string(Path::new(&p("pf-name")).join("steps.csv")).unwrap()
    );
    // The WAG expert: built in vs its cdylib build, on random embeddings of every patch and
    // panorama, f32 and int8.
    ok(&["wag", "patches", "--map", &map, "-o", &p("centres.csv")]);
    let patches = std::fs::read_to_string(p("centres.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&paths).unwrap()).unwrap();
    let mut ids = String::from("panorama_id\n");
    for path in set["paths"].as_array().unwrap() {
        for k in 0..path["positions_m"].as_array().unwrap().len() {
            ids.push_str(&format!("path{}-step{k}\n", path["id"]));
        }
    }
    let panoramas = ids.lines().count() - 1;
    let dim = 16;
    let values = |n: usize, seed: u32| -> Vec<f32> {
        (0..n * dim)
            .map(|i| {
                ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) % 1000) as f32 / 500.0
                    - 1.0
            })
            .collect()
    };
    loci_expert_wag::npy::write(
        Path::new(&p("patches.npy")),
        &loci_expert_wag::npy::Array2 {
            rows: patches,
            dim,
            data: values(patches, 1),
        },
    )
    .unwrap();
    loci_expert_wag::npy::write(
        Path::new(&p("panos.npy")),
        &loci_expert_wag::npy::Array2 {
            rows: panoramas,
            dim,
            data: values(panoramas, 7),
        },
    )
    .unwrap();
    std::fs::write(p("panos.npy.csv"), ids).unwrap();
    for storage in ["f32", "int8", "int4"] {
        let builtin = run(
            &p(&format!("wag-builtin-{storage}")),
            &[
                "--observations",
                "wag",
                "--wag-patch-embeddings",
                &p("patches.npy"),
                "--wag-panorama-embeddings",
                &p("panos.npy"),
                "--wag-storage",
                storage,
            ],
        );
        let options = format!(
            r#"{{"patch_embeddings": "{}", "panorama_embeddings": "{}", "storage": "{storage}"}}"#,
            p("patches.npy"),
            p("panos.npy")
        );
        let plugin = run(
            &p(&format!("wag-plugin-{storage}")),
            &[
                "--observations",
                "plugins",
                "--expert-plugin",
                &lib("loci-plugin-wag"),
                "--expert-plugin-options",
                &options,
            ],
        );
        assert_eq!(builtin, plugin, "wag {storage}");
        assert!(builtin.lines().count() > 40);
    }
    // The replay extractor: built in vs plugin, on annotations written by the simulator.
    let anns = p("anns.jsonl");
    ok(&["simulate", "--map", &map, "--paths", &paths, "-o", &anns]);
    let replay = run(
        &p("replay"),
        &[
            "--observations",
            "msm",
            "--matcher",
            "tag-similarity",
            "--extractor",
            "replay",
            "--annotations",
            &anns,
        ],
    );
    let options = format!(r#"{{"annotations": "{anns}"}}"#);
    let replay_plugin = run(
        &p("replay-plugin"),
        &[
            "--observations",
            "msm",
            "--matcher",
            "tag-similarity",
            "--extractor",
            "plugin",
            "--extractor-plugin",
            &lib("loci-plugin-replay"),
            "--extractor-plugin-options",
            &options,
        ],
    );
    assert_eq!(replay, replay_plugin);
    // Extra experts multiply with the MSM expert and change the result.
    let with_prior = run(
        &p("road"),
        &[
            "--observations",
            "msm",
            "--matcher",
            "tag-similarity",
            "--expert-plugin",
            &lib("loci-plugin-road-prior"),
            "--expert-plugin",
            &lib("loci-plugin-template"),
            "--expert-plugin-options",
            "{}",
            "--expert-plugin-options",
            r#"{"centre_m": [500, 500], "sigma_m": 3000}"#,
        ],
    );
    assert_ne!(builtin, with_prior);
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("road/summary.json")).unwrap(),
    )
    .unwrap();
    let observers = s["config"]["observers"].as_str().unwrap();
    assert!(
        observers.contains("road-prior") && observers.contains("fix-prior"),
        "{observers}"
    );

    // The registry: the same plugin chosen by its name — registered with `--plugin`, found
    // on LOCI_PLUGIN_PATH, or named by `type` in a Lua experiment — as by its path.
    let road = lib("loci-plugin-road-prior");
    let msm_tag = ["--observations", "msm", "--matcher", "tag-similarity"];
    let by_path = run(
        &p("road-path"),
        &with(&msm_tag, &["--expert-plugin", &road]),
    );
    let by_name = run(
        &p("road-name"),
        &with(
            &msm_tag,
            &["--plugin", &road, "--expert-plugin", "road-prior"],
        ),
    );
    assert_eq!(by_path, by_name);
    assert_ne!(by_path, builtin);
    // The deliberately broken test plugins share the folder; a search path skips them.
    let panics = lib("loci-test-plugin-panics");
    assert_eq!(Path::new(&panics).parent(), Path::new(&road).parent());
    let plugin_dir = Path::new(&road).parent().unwrap().display().to_string();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_loci"))
        .args(["plugin", "list", "--json"])
        .env("LOCI_PLUGIN_PATH", &plugin_dir)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let listed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<(String, String, String)> = listed
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["kind"].as_str().unwrap().to_owned(),
                e["name"].as_str().unwrap().to_owned(),
                e["origin"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    assert!(
        !names.iter().any(|(_, n, _)| n == "panics"),
        "a test fixture was registered from the search path: {names:?}"
    );
    for (kind, name, origin) in [
        ("expert", "msm", "built-in"),
        ("matcher", "learned", "built-in"),
        ("expert", "road-prior", "plugin"),
        ("expert", "fix-prior", "plugin"),
        ("extractor", "replay-plugin", "plugin"),
    ] {
        assert!(
            names.contains(&(kind.into(), name.into(), origin.into())),
            "{kind} {name} {origin} not in {names:?}"
        );
    }
    // The MSM plugin reuses a built-in name: skipped with a warning, not registered. The
    // test fixtures (the ABI-2.0 one among them) are not even opened from a search path.
    let warnings = String::from_utf8_lossy(&out.stderr);
    assert!(
        warnings.contains("`msm` is already registered (built in)")
            && !warnings.contains("ABI version 2.0")
            && !warnings.contains("libloci_test_plugin_"),
        "{warnings}"
    );
    assert_eq!(names.iter().filter(|n| n.1 == "msm").count(), 1);
    let script = p("road.lua");
    std::fs::write(
        &script,
        format!(
            r#"return {{
  map = "{map}", paths = "{paths}", output = "{out}",
  plugins = {{ "{road}" }},
  experts = {{ {{ type = "msm", matcher = {{ type = "tag-similarity" }} }}, {{ type = "road-prior" }} }},
}}"#,
            out = p("road-lua")
        ),
    )
    .unwrap();
    ok(&["run", &script]);
    let by_lua = std::fs::read_to_string(dir.path().join("road-lua/steps.csv")).unwrap();
    assert_eq!(by_path, by_lua);
    // Unknown names list the known ones, built-ins and plugins, with where they come from.
    let never = p("never");
    let err = common::fails(&with(
        &["run", "--map", &map, "--paths", &paths, "-o", &never],
        &with(
            &msm_tag,
            &["--plugin", &road, "--expert-plugin", "road-pryor"],
        ),
    ));
    assert!(
        err.contains("unknown expert `road-pryor`") && err.contains("road-prior (plugin"),
        "{err}"
    );
    std::fs::write(
        &script,
        format!(
            r#"return {{ map = "{map}", paths = "{paths}", output = "{out}", plugins = {{ "{road}" }},
  experts = {{ {{ type = "road-pryor" }} }} }}"#,
            out = never
        ),
    )
    .unwrap();
    let err = common::fails(&["print-config", &script]);
    assert!(
        err.contains("unknown expert `road-pryor`")
            && err.contains("msm (built in)")
            && err.contains("road-prior (plugin 0.1.0"),
        "{err}"
    );

    // Bad plugins: a panic in observe, a failed configure, strict options, a wrong kind.
    let bad = p("bad");
    let base = [
        "run",
        "--map",
        map.as_str(),
        "--paths",
        paths.as_str(),
        "-o",
        bad.as_str(),
    ];
    let panics = lib("loci-test-plugin-panics");
    fails(
        &with(
            &base,
            &["--observations", "plugins", "--expert-plugin", &panics],
        ),
        "plugin panicked: deliberate panic in observe",
    );
    fails(
        &with(
            &base,
            &[
                "--observations",
                "plugins",
                "--expert-plugin",
                &panics,
                "--expert-plugin-options",
                r#"{"fail": true}"#,
            ],
        ),
        "plugin `panics` failed to configure: asked to fail",
    );
    fails(
        &with(
            &base,
            &[
                "--observations",
                "plugins",
                "--expert-plugin",
                &msm,
                "--expert-plugin-options",
                r#"{"matcher": "tag-similarity", "treshold": 0.5}"#,
            ],
        ),
        "unknown field `treshold`",
    );
    fails(
        &with(
            &base,
            &[
                "--observations",
                "plugins",
                "--expert-plugin",
                &lib("loci-plugin-replay"),
            ],
        ),
        "is an extractor, not an expert",
    );
    assert!(
        !dir.path().join("bad").exists(),
        "a failed start writes nothing"
    );
}

fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = base.to_vec();
    v.extend_from_slice(extra);
    v
}

/// A truncated or corrupt library is refused with what is wrong before `dlopen` (which
/// crashed the process with SIGBUS), and on `LOCI_PLUGIN_PATH` it is skipped with a warning
/// while everything else works (issue 17, defect 6).
#[test]
fn a_truncated_library_is_refused_and_skipped_on_the_search_path_not_a_crash() {
    let bytes = std::fs::read(lib("loci-plugin-template")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    for (name, len, says) in [
        ("half.so", bytes.len() / 2, "truncated"),
        ("head.so", 4096, "truncated"),
        ("tiny.so", 10, "not an ELF"),
    ] {
        let p = tmp.path().join(name);
        std::fs::write(&p, &bytes[..len]).unwrap();
        fails(&["plugin", "info", &p.display().to_string()], says);
    }
    let out = Command::new(env!("CARGO_BIN_EXE_loci"))
        .args(["plugin", "list"])
        .env("LOCI_PLUGIN_PATH", tmp.path())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert_eq!(err.matches("skipped").count(), 3, "{err}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("msm"));
}

/// The truth gate over the plugin wire: a plugin that does not declare itself a simulator is
/// never handed a panorama's true position (the probe fails the run if one arrives), while the
/// built-in simulators beside it are (wag-sim fails without it), and the run's summary names
/// exactly the simulators.
#[test]
fn a_plugin_that_is_not_a_simulator_receives_no_truth() {
    let probe = lib("loci-test-plugin-truth-probe");
    let out = ok(&["plugin", "info", &probe, "--json"]);
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(m["simulator"], false);
    let tmp = tempfile::tempdir().unwrap();
    let (map, paths) = common::helsinki_map_and_paths(tmp.path(), 2, 300.0, 6);
    let out_dir = tmp.path().join("run").display().to_string();
    ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &out_dir,
        "--plugin",
        &probe,
        "--observations",
        "wag-sim,truth-probe,msm",
        "--matcher",
        "tag-similarity",
    ]);
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&out_dir).join("summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        s["evaluation"]["truth_seen_by"],
        serde_json::json!(["extractor:simulated", "experts[1]:wag-sim"])
    );
    // Every step was observed by the simulators, so the probe saw every panorama too.
    assert_eq!(s["config"]["observed_steps"], s["config"]["steps"]);

    // A plugin whose manifest declares it a simulator is handed the truth (it fails the run
    // without it), is named among those that saw it, and is refused on recorded paths.
    let sim = lib("loci-test-plugin-truth-sim");
    let m: serde_json::Value =
        serde_json::from_slice(&ok(&["plugin", "info", &sim, "--json"]).stdout).unwrap();
    assert_eq!(m["simulator"], true);
    let sim_dir = tmp.path().join("sim").display().to_string();
    ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &sim_dir,
        "--plugin",
        &sim,
        "--observations",
        "truth-sim,truth-probe",
        "--plugin",
        &probe,
    ]);
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&sim_dir).join("summary.json")).unwrap(),
    )
    .unwrap();
    // (Plugins are assumed to read annotations, so the default simulated extractor runs too.)
    assert_eq!(
        s["evaluation"]["truth_seen_by"],
        serde_json::json!(["extractor:simulated", "experts[1]:truth-sim"])
    );
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&paths).unwrap()).unwrap();
    let mut csv = String::from("lat,lon\n");
    for ll in set["paths"][0]["latlon_deg"].as_array().unwrap() {
        csv += &format!("{},{}\n", ll[0], ll[1]);
    }
    let traj = tmp.path().join("traj.csv").display().to_string();
    std::fs::write(&traj, csv).unwrap();
    let windows = tmp.path().join("windows.json").display().to_string();
    ok(&[
        "paths",
        "--map",
        &map,
        "-o",
        &windows,
        "--trajectory",
        &traj,
        "--count",
        "1",
        "--length-m",
        "150",
    ]);
    fails(
        &[
            "run",
            "--map",
            &map,
            "--paths",
            &windows,
            "-o",
            &tmp.path().join("refused").display().to_string(),
            "--plugin",
            &sim,
            "--observations",
            "truth-sim",
        ],
        "--allow-simulated-on-recorded",
    );
}
