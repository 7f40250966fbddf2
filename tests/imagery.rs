//! `loci imagery crop` on the bundled Rotterdam GeoTIFFs: the acceptance interface.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

fn loci(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_loci"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

#[test]
fn crop_writes_a_north_up_png_and_refuses_a_centre_outside() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("crop.png");
    let o = loci(&[
        "imagery",
        "crop",
        "--imagery",
        "data/imagery",
        "--lat",
        "51.8705",
        "--lon",
        "4.3569",
        "--side-m",
        "73",
        "--px",
        "96",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = image::open(&out).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (96, 96));
    assert!(img.pixels().any(|p| p[0] > 0));

    let far = dir.path().join("far.png");
    let o = loci(&[
        "imagery",
        "crop",
        "--imagery",
        "data/imagery/pan1.tif",
        "--lat",
        "-33.9",
        "--lon",
        "151.2",
        "--side-m",
        "73",
        "--px",
        "96",
        "-o",
        far.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("outside the imagery") && err.contains("pan1.tif"),
        "{err}"
    );
    assert!(!far.exists());

    let o = loci(&[
        "imagery",
        "crop",
        "--imagery",
        "data/imagery/pan1.tif",
        "--lat",
        "51.8705",
        "--lon",
        "4.3569",
        "--side-m",
        "73",
        "--px",
        "96",
        "--imagery-crs",
        "EPSG:1",
        "-o",
        far.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("EPSG:1"));
}
