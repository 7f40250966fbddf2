//! Hostile-but-fair inputs (issue 17), one test per class of defect. Each of these destroyed
//! data or misbehaved before its fix.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
#[path = "../extractors/ocr/tests/common/mod.rs"]
mod signs;

use common::{fails, ok};

/// An output that is one of the command's inputs — by the same path, another spelling or a
/// link — is refused before anything is written, and the input is left byte for byte.
#[test]
fn outputs_never_overwrite_their_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let pbf = d("h.osm.pbf");
    std::fs::copy("data/helsinki.osm.pbf", &pbf).unwrap();
    let (map, paths) = (d("h.lmap"), d("paths.json"));
    ok(&["map", "build", &pbf, "-o", &map]);
    ok(&[
        "paths",
        "--map",
        &map,
        "-o",
        &paths,
        "--count",
        "1",
        "--length-m",
        "100",
    ]);
    let link = tmp.path().join("link.lmap");
    std::os::unix::fs::symlink(&map, &link).unwrap();
    let link = link.display().to_string();
    let dotted = tmp
        .path()
        .join(".")
        .join("paths.json")
        .display()
        .to_string();
    let before: Vec<Vec<u8>> = [&pbf, &map, &paths]
        .iter()
        .map(|f| std::fs::read(f).unwrap())
        .collect();
    for (args, flag) in [
        (vec!["map", "build", &pbf, "-o", &pbf], "the PBF argument"),
        (vec!["paths", "--map", &map, "-o", &map], "--map"),
        (vec!["paths", "--map", &map, "-o", &link], "--map"),
        (
            vec!["simulate", "--map", &map, "--paths", &paths, "-o", &dotted],
            "--paths",
        ),
        (
            vec!["simulate", "--map", &map, "--paths", &paths, "-o", &link],
            "--map",
        ),
        (vec!["matcher", "pairs", "--map", &map, "-o", &map], "--map"),
    ] {
        let e = fails(&args);
        assert!(
            e.contains("refusing to overwrite an input") && e.contains(flag),
            "{args:?}: {e}"
        );
    }
    let after: Vec<Vec<u8>> = [&pbf, &map, &paths]
        .iter()
        .map(|f| std::fs::read(f).unwrap())
        .collect();
    assert!(before == after, "an input was modified");
}

/// An appending output (`extract`, `label`) that exists and is not a JSONL record file — a
/// map given by mistake — is refused, naming it, and left as it was (it used to be cut at
/// its last newline).
#[test]
fn appending_outputs_must_be_record_files() {
    signs::models();
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n).display().to_string();
    let map = d("h.lmap");
    ok(&["map", "build", "data/helsinki.osm.pbf", "-o", &map]);
    let pano = tmp.path().join("panoramas");
    std::fs::create_dir_all(&pano).unwrap();
    std::fs::copy("data/city-panorama.png", pano.join("p1.png")).unwrap();
    let before = std::fs::read(&map).unwrap();
    let p = pano.display().to_string();
    let e = fails(&["extract", "--backend", "ocr", "--panoramas", &p, "-o", &map]);
    assert!(
        e.contains("refusing to append") && e.contains("h.lmap"),
        "{e}"
    );
    assert!(
        std::fs::read(&map).unwrap() == before,
        "the map was modified"
    );
    // A text file that is not JSONL: the same.
    let notes = d("notes.txt");
    std::fs::write(&notes, "my notes\nmore notes\nunfinished").unwrap();
    let e = fails(&[
        "extract",
        "--backend",
        "ocr",
        "--panoramas",
        &p,
        "-o",
        &notes,
    ]);
    assert!(e.contains("notes.txt:1") && e.contains("not JSON"), "{e}");
    assert_eq!(
        std::fs::read_to_string(&notes).unwrap(),
        "my notes\nmore notes\nunfinished"
    );
}
