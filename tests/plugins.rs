//! Dynamic plugins end to end: the example and fixture plugins are built as shared libraries
//! (in their own target directory, so this test does not wait on the outer cargo), inspected
//! with `loci plugin info`, and used in runs — the MSM expert's plugin build must give the
//! same steps as the built-in expert, the replay-extractor plugin the same as the built-in
//! replay, and a bad plugin a clear error without taking the host down.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::ok;
use std::sync::OnceLock;

const PLUGINS: [(&str, &str); 6] = [
    ("loci-expert-msm", "libloci_expert_msm.so"),
    ("loci-plugin-template", "libloci_plugin_template.so"),
    ("loci-plugin-road-prior", "libloci_plugin_road_prior.so"),
    ("loci-plugin-replay", "libloci_plugin_replay.so"),
    (
        "loci-test-plugin-abi-mismatch",
        "libloci_test_plugin_abi_mismatch.so",
    ),
    ("loci-test-plugin-panics", "libloci_test_plugin_panics.so"),
];

/// Builds the plugin libraries once; returns their directory.
fn plugin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let target = root.join("target").join("plugin-tests");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(root)
            .args(["build", "--offline", "--target-dir"])
            .arg(&target);
        for (p, _) in PLUGINS {
            cmd.args(["-p", p]);
        }
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "building plugins: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        target.join("debug")
    })
}

fn lib(name: &str) -> String {
    let file = PLUGINS.iter().find(|(p, _)| *p == name).unwrap().1;
    plugin_dir().join(file).display().to_string()
}

fn fails(args: &[&str], needle: &str) {
    let err = common::fails(args);
    assert!(err.contains(needle), "loci {args:?}: {err}");
}

#[test]
fn plugin_info_names_kind_and_version_and_refuses_bad_libraries() {
    for (crate_name, name, kind) in [
        ("loci-expert-msm", "msm", "expert"),
        ("loci-plugin-template", "fix-prior", "expert"),
        ("loci-plugin-road-prior", "road-prior", "expert"),
        ("loci-plugin-replay", "replay-plugin", "extractor"),
    ] {
        let out = ok(&["plugin", "info", &lib(crate_name), "--json"]);
        let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(m["name"], name);
        assert_eq!(m["kind"], kind);
        assert_eq!(m["abi_version"], "1.0");
        assert_eq!(m["version"], env!("CARGO_PKG_VERSION"));
    }
    fails(
        &["plugin", "info", &lib("loci-test-plugin-abi-mismatch")],
        "plugin ABI version 2.0 is incompatible with this host's 1.0",
    );
    fails(
        &["plugin", "info", "README.md"],
        "not a loadable plugin library",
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
    // The MSM expert: built in vs its cdylib build.
    let builtin = run(
        &p("builtin"),
        &["--observations", "msm", "--matcher", "tag-similarity"],
    );
    let msm = lib("loci-expert-msm");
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
    fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        let mut v = base.to_vec();
        v.extend_from_slice(extra);
        v
    }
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
