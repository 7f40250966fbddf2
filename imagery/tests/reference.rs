//! Reprojection and cropping against an independent reference: rasterio (GDAL) and pyproj
//! (PROJ), in `fixtures/make_reference.py`, on the real Rotterdam GeoTIFFs of `data/imagery/`.

#![allow(clippy::unwrap_used, clippy::expect_used)]
use loci_core::{LatLon, LocalFrame, PointM};
use loci_imagery::{Crs, Imagery, ImageryOptions, SampleRange};
use std::path::{Path, PathBuf};

fn here(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn csv_rows(name: &str) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(here("tests/fixtures").join(name)).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

fn f(s: &str) -> f64 {
    s.parse().unwrap()
}

fn options() -> ImageryOptions {
    ImageryOptions {
        sample_range: SampleRange::Fixed {
            low: 0.0,
            high: 2047.0,
        },
        ..ImageryOptions::default()
    }
}

#[test]
fn projected_coordinates_agree_with_proj_to_a_centimetre() {
    let mut worst = 0.0f64;
    let mut n = 0;
    for r in csv_rows("crs_points.csv") {
        let crs = Crs::epsg(r[0].parse().unwrap()).unwrap();
        let (x, y) = crs.from_wgs84(LatLon::new(f(&r[1]), f(&r[2]))).unwrap();
        let d = (x - f(&r[3])).hypot(y - f(&r[4]));
        assert!(
            d < 1.0,
            "EPSG:{} at {},{}: {d} m from PROJ",
            r[0],
            r[1],
            r[2]
        );
        worst = worst.max(d);
        n += 1;
    }
    eprintln!("{n} reference points, worst disagreement with PROJ {worst:.4} m");
    assert!(n >= 45, "{n} reference points");
    // Datum shifts by Helmert (OSGB36, CH1903+, …) and the projections themselves.
    assert!(worst < 0.01, "worst disagreement with PROJ: {worst} m");
}

#[test]
fn crops_agree_with_rasterio_and_pyproj_within_a_pixel_of_registration() {
    let uv = csv_rows("pixel_coords.csv");
    for r in csv_rows("crops.csv") {
        let k: usize = r[0].parse().unwrap();
        let img =
            Imagery::open(&here(&format!("../data/imagery/{}.tif", r[1])), &options()).unwrap();
        let (lat, lon, side_m, px) = (f(&r[2]), f(&r[3]), f(&r[4]), r[5].parse::<usize>().unwrap());
        let frame = LocalFrame::new(LatLon::new(lat, lon));
        // Registration: the source pixel coordinates of output pixel centres.
        let pixel_m = side_m / px as f64;
        let mut worst_px = 0.0f64;
        for row in uv.iter().filter(|u| u[0] == r[0]) {
            let (i, j) = (f(&row[1]), f(&row[2]));
            let local = PointM::new(
                -side_m / 2.0 + (j + 0.5) * pixel_m,
                side_m / 2.0 - (i + 0.5) * pixel_m,
            );
            let (u, v) = img.exact_pixel_of(0, frame.to_geo(local)).unwrap();
            worst_px = worst_px
                .max((u - f(&row[3])).abs())
                .max((v - f(&row[4])).abs());
        }
        assert!(
            worst_px < 0.01,
            "crop {k}: registration off by {worst_px} px"
        );
        // Pixels.
        let crop = img.crop(&frame, PointM::new(0.0, 0.0), side_m, px).unwrap();
        let reference = image::open(here(&format!("tests/fixtures/crop_{k}.png")))
            .unwrap()
            .to_rgb8();
        let (mut sum, mut max) = (0.0f64, 0u8);
        for (a, b) in crop.rgb.iter().zip(reference.as_raw()) {
            let d = a.abs_diff(*b);
            sum += f64::from(d);
            max = max.max(d);
        }
        let mean = sum / crop.rgb.len() as f64;
        assert!(
            mean < 0.5 && max <= 2,
            "crop {k}: mean |Δ| {mean}, max {max} levels"
        );
        if k == 3 {
            let c = crop.coverage();
            assert!(
                c > 0.2 && c < 0.9,
                "crop 3 lies astride the edge: coverage {c}"
            );
        } else {
            assert_eq!(crop.covered_px, px * px, "crop {k}");
        }
    }
}
