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

/// Builds the plugin package `package` in the plugin tests' own target directory (so it never
/// waits on the cargo that runs the tests) and returns the path of its library `file`.
pub fn build_plugin(package: &str, file: &str) -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let target = root.join("target").join("plugin-tests");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(root)
        .args(["build", "--offline", "-p", package, "--target-dir"])
        .arg(&target)
        .output()
        .expect("run cargo");
    assert!(
        out.status.success(),
        "building {package}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    target.join("debug").join(file).display().to_string()
}
