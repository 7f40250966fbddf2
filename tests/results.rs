//! Published figures reproduce: every results table in README.md and docs/ equals the
//! committed result summary it is generated from (`scripts/results.py render --check`). The
//! exact re-run of a committed summary is in tests/demo.rs (the reduced Helsinki demo).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

#[test]
fn readme_and_docs_tables_equal_their_committed_summaries() {
    let root = env!("CARGO_MANIFEST_DIR");
    let out = Command::new("python3")
        .arg("scripts/results.py")
        .args(["render", "--check"])
        .current_dir(root)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // Every summary is used by some table, and the README has its blocks.
    let used = String::from_utf8_lossy(&out.stdout);
    let summaries = std::fs::read_dir(std::path::Path::new(root).join("docs/results"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "json")
        })
        .count();
    assert!(used.contains("result tables match"), "{used}");
    assert!(summaries >= 4, "{summaries} summaries");
    let readme = std::fs::read_to_string(std::path::Path::new(root).join("README.md")).unwrap();
    for name in [
        "demo-liechtenstein",
        "demo-helsinki",
        "matchers-verbose",
        "matchers-terse",
    ] {
        assert!(
            readme.contains(&format!("<!-- results:{name} -->\n| method |")),
            "{name}"
        );
    }
}
