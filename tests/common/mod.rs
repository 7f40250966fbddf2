//! Helpers shared by the integration tests: run the `loci` binary from the repository root.
#![allow(dead_code)] // Each test file uses its own subset.

use std::process::{Command, Output};

/// Runs `loci` with `args` in the repository root.
pub fn loci(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_loci"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run loci")
}

/// Runs a command that must succeed.
pub fn ok(args: &[&str]) -> Output {
    let out = loci(args);
    assert!(
        out.status.success(),
        "loci {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs a command that must fail cleanly (exit code 1, no crash); returns its stderr.
pub fn fails(args: &[&str]) -> String {
    let out = loci(args);
    assert_eq!(
        out.status.code(),
        Some(1),
        "loci {args:?} should fail with exit code 1"
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Builds the bundled Helsinki map and `count` random paths of `length_m` into `dir`;
/// returns the map and path-file paths.
pub fn helsinki_map_and_paths(
    dir: &std::path::Path,
    count: usize,
    length_m: f64,
    seed: u64,
) -> (String, String) {
    let map = dir.join("h.lmap").display().to_string();
    let paths = dir.join("paths.json").display().to_string();
    ok(&["map", "build", "data/helsinki.osm.pbf", "-o", &map]);
    ok(&[
        "paths",
        "--map",
        &map,
        "-o",
        &paths,
        "--count",
        &count.to_string(),
        "--length-m",
        &length_m.to_string(),
        "--seed",
        &seed.to_string(),
    ]);
    (map, paths)
}

/// Every plugin package of the workspace with its library file (see [`plugin_dir`] for how
/// they are built).
pub const PLUGINS: [(&str, &str); 14] = [
    ("loci-plugin-msm", "libloci_plugin_msm.so"),
    ("loci-plugin-bearing", "libloci_plugin_bearing.so"),
    ("loci-plugin-particle", "libloci_plugin_particle.so"),
    ("loci-plugin-wag", "libloci_plugin_wag.so"),
    ("loci-plugin-vlm", "libloci_plugin_vlm.so"),
    ("loci-plugin-ocr", "libloci_plugin_ocr.so"),
    ("loci-plugin-template", "libloci_plugin_template.so"),
    ("loci-plugin-road-prior", "libloci_plugin_road_prior.so"),
    ("loci-plugin-replay", "libloci_plugin_replay.so"),
    (
        "loci-test-plugin-abi-mismatch",
        "libloci_test_plugin_abi_mismatch.so",
    ),
    ("loci-test-plugin-panics", "libloci_test_plugin_panics.so"),
    (
        "loci-test-plugin-bad-schema",
        "libloci_test_plugin_bad_schema.so",
    ),
    (
        "loci-test-plugin-truth-probe",
        "libloci_test_plugin_truth_probe.so",
    ),
    (
        "loci-test-plugin-truth-sim",
        "libloci_test_plugin_truth_sim.so",
    ),
];

/// Builds every plugin of [`PLUGINS`] once per test binary and returns the folder that holds
/// them: this test binary's own profile folder (`target/debug`).
///
/// The plugins are built by `cargo build --workspace --lib --bins --tests`: the same package
/// set and the same feature resolution as the `cargo test --workspace` that runs the tests, so
/// every dependency is already built and only the plugin libraries themselves are linked.
/// (A build of just the plugin packages resolves features differently — `serde`, `syn`,
/// `hyper` and the crates above them — and compiled the dependency graph a second time: about
/// ten minutes of a two-core CI machine.) Cargo releases the target folder's lock before it
/// runs the tests, so this build does not wait on the one that started them.
pub fn plugin_dir() -> &'static std::path::Path {
    static DIR: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        // target/debug/deps/<this test> → target/debug.
        let exe = std::env::current_exe().expect("test binary path");
        let profile_dir = exe
            .parent()
            .and_then(std::path::Path::parent)
            .expect("test binary in <target>/<profile>/deps")
            .to_path_buf();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(root).args([
            "build",
            "--offline",
            "--workspace",
            "--lib",
            "--bins",
            "--tests",
        ]);
        if profile_dir.ends_with("release") {
            cmd.arg("--release");
        }
        let out = cmd.output().expect("run cargo");
        assert!(
            out.status.success(),
            "building plugins: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        for (package, file) in PLUGINS {
            assert!(
                profile_dir.join(file).is_file(),
                "{package}: {} was not built",
                profile_dir.join(file).display()
            );
        }
        profile_dir
    })
}

/// The path of the library of plugin package `package` (built with all others on first use).
pub fn plugin_lib(package: &str) -> String {
    let file = PLUGINS
        .iter()
        .find(|(p, _)| *p == package)
        .unwrap_or_else(|| panic!("{package} is not in PLUGINS"))
        .1;
    plugin_dir().join(file).display().to_string()
}
