//! `loci wag embed` end to end: a map built from `fixtures/rotterdam-pan1.osm.pbf` (made-up
//! landmarks inside the bundled Rotterdam GeoTIFF), real imagery, the tiny ONNX encoder.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

fn loci(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_loci"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

fn ok(o: &std::process::Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn embed_writes_a_store_and_npy_in_patch_order_and_refuses_other_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("rotterdam.lmap");
    ok(&loci(&[
        "map",
        "build",
        "tests/fixtures/rotterdam-pan1.osm.pbf",
        "-o",
        s(&map),
    ]));
    let store = dir.path().join("rotterdam.wag");
    let npy = dir.path().join("emb.npy");
    let model = "experts/wag/tests/fixtures/tiny_tokens.onnx";
    let o = loci(&[
        "wag",
        "embed",
        "--imagery",
        "data/imagery",
        "--map",
        s(&map),
        "--model",
        model,
        "-o",
        s(&store),
        "--npy",
        s(&npy),
    ]);
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("36 patches") && err.contains("patches/s"),
        "{err}"
    );
    let a = loci_expert_wag::npy::read(&npy).unwrap();
    assert_eq!((a.rows, a.dim), (36, 4));
    let csv = std::fs::read_to_string(format!("{}.csv", npy.display())).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "patch,lat_deg,lon_deg");
    assert_eq!(lines.len(), 37);
    // The order is `loci wag patches`'s.
    let listed = dir.path().join("patches.csv");
    ok(&loci(&[
        "wag",
        "patches",
        "--map",
        s(&map),
        "-o",
        s(&listed),
    ]));
    let listed = std::fs::read_to_string(&listed).unwrap();
    for (a, b) in listed.lines().skip(1).zip(lines.iter().skip(1)) {
        let a: Vec<&str> = a.split(',').collect();
        let b: Vec<&str> = b.split(',').collect();
        assert_eq!(a[..3], b[..3]);
    }
    // Rerunning the finished store is a no-op; another model is refused.
    let before = std::fs::read(&store).unwrap();
    ok(&loci(&[
        "wag",
        "embed",
        "--imagery",
        "data/imagery",
        "--map",
        s(&map),
        "--model",
        model,
        "-o",
        s(&store),
    ]));
    assert_eq!(std::fs::read(&store).unwrap(), before);
    let o = loci(&[
        "wag",
        "embed",
        "--imagery",
        "data/imagery",
        "--map",
        s(&map),
        "--model",
        "experts/wag/tests/fixtures/tiny_pooled.onnx",
        "-o",
        s(&store),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("other inputs"));
    // Imagery that does not cover the map: the Helsinki map over Rotterdam imagery.
    let hel = dir.path().join("helsinki.lmap");
    ok(&loci(&[
        "map",
        "build",
        "data/helsinki.osm.pbf",
        "-o",
        s(&hel),
    ]));
    let o = loci(&[
        "wag",
        "embed",
        "--imagery",
        "data/imagery",
        "--map",
        s(&hel),
        "--model",
        model,
        "-o",
        s(&dir.path().join("h.wag")),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("covers 0 of") && err.contains("(0.0 %)"),
        "{err}"
    );
}
