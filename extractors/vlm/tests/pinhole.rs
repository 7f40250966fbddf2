//! Pinhole views of the real `data/city-panorama.png` and of a synthetic panorama with
//! markers at known directions.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use image::{Rgb, RgbImage};
use loci_extractor_vlm::pinhole::{Panorama, Pinhole, VIEW_FOV_DEG, VIEW_YAWS_DEG};
use std::path::Path;

fn city() -> Panorama {
    Panorama::open(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/city-panorama.png"))
        .unwrap()
}

fn grey(c: &Rgb<u8>) -> f64 {
    (c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0
}

fn mean_abs_column_diff(a: &RgbImage, ca: u32, b: &RgbImage, cb: u32) -> f64 {
    let h = a.height();
    (0..h)
        .map(|j| (grey(a.get_pixel(ca, j)) - grey(b.get_pixel(cb, j))).abs())
        .sum::<f64>()
        / h as f64
}

#[test]
fn the_four_views_tile_the_horizon_without_gaps() {
    let pano = city();
    let n = 256;
    let views = pano.four_views(n).unwrap();
    assert_eq!(views.len(), 4);
    for k in 0..4 {
        let (a, b) = (&views[k], &views[(k + 1) % 4]);
        // The last column of one view and the first of the next look half a pixel either
        // side of the same meridian: across the seam the image changes no more than between
        // two neighbouring columns inside a view, and far less than across a view.
        let seam = mean_abs_column_diff(a, n - 1, b, 0);
        let inside = mean_abs_column_diff(a, n - 2, a, n - 1).max(mean_abs_column_diff(b, 0, b, 1));
        let across = mean_abs_column_diff(a, 0, a, n - 1);
        assert!(
            seam <= 1.5 * inside + 1.0 && seam * 5.0 < across,
            "views {k}/{}: seam {seam:.2}, neighbouring columns {inside:.2}, across one view {across:.2}",
            (k + 1) % 4
        );
    }
    // Every panorama column near the horizon is seen by exactly one view.
    let (w, _) = pano.image().dimensions();
    for u in 0..w {
        let az = 360.0 * ((u as f64 + 0.5) / w as f64 - 0.5);
        let seen = VIEW_YAWS_DEG
            .iter()
            .filter(|&&yaw| {
                let cam = Pinhole::new(yaw, VIEW_FOV_DEG, n).unwrap();
                cam.pixel_of(az, 0.0)
                    .is_some_and(|(i, _)| (0.0..n as f64).contains(&i))
            })
            .count();
        assert_eq!(seen, 1, "column {u} (azimuth {az:.2}°)");
    }
}

#[test]
fn straight_vertical_edges_of_the_real_panorama_stay_vertical() {
    let pano = city();
    let img = pano.image();
    let (w, h) = img.dimensions();
    let n = 512;
    let mut checked = 0;
    for yaw in VIEW_YAWS_DEG {
        // The strongest vertical edge of the panorama within ±35° of the view's centre, over
        // the elevations ±25°: the column with the largest summed horizontal gradient.
        let rows = ((h as f64 * (65.0 / 180.0)) as u32)..((h as f64 * (115.0 / 180.0)) as u32);
        let mut best = (0.0, 0u32);
        for u in 0..w {
            let az = 360.0 * ((u as f64 + 0.5) / w as f64 - 0.5);
            let off = ((az - yaw + 540.0).rem_euclid(360.0)) - 180.0;
            if off.abs() > 35.0 {
                continue;
            }
            let g: f64 = rows
                .clone()
                .map(|v| {
                    (grey(img.get_pixel((u + 1) % w, v)) - grey(img.get_pixel((u + w - 1) % w, v)))
                        .abs()
                })
                .sum();
            if g > best.0 {
                best = (g, u);
            }
        }
        let u = best.1;
        let az = 360.0 * ((u as f64 + 0.5) / w as f64 - 0.5);
        let cam = Pinhole::new(yaw, VIEW_FOV_DEG, n).unwrap();
        let view = pano.view(yaw, VIEW_FOV_DEG, n).unwrap();
        // Where the edge must be, at every elevation of the band: one column.
        let (i_top, j_top) = cam.pixel_of(az, 25.0).unwrap();
        let (i_bottom, j_bottom) = cam.pixel_of(az, -25.0).unwrap();
        assert!((i_top - i_bottom).abs() < 1e-6, "a meridian is a column");
        let expected = i_top;
        let (mut on, mut total) = (0, 0);
        let pgrad = |u: i64, v: u32| {
            let (a, b) = (
                (u + 1).rem_euclid(w as i64) as u32,
                (u - 1).rem_euclid(w as i64) as u32,
            );
            (grey(img.get_pixel(a, v)) - grey(img.get_pixel(b, v))).abs()
        };
        for j in (j_top.ceil() as u32)..(j_bottom.floor() as u32) {
            // Only rows where the panorama has the edge: a clear local maximum at column u.
            let (_, el) = cam.direction_of(expected, j as f64 + 0.5);
            let (_, v) = pano.pixel_of(az, el);
            let v = (v.floor() as u32).min(h - 1);
            let g = pgrad(u as i64, v);
            if g < 25.0 || (1..=3).any(|d| pgrad(u as i64 + d, v) > g || pgrad(u as i64 - d, v) > g)
            {
                continue;
            }
            let (mut arg, mut max) = (0u32, -1.0);
            let lo = (expected - 4.0).max(1.0) as u32;
            let hi = (expected + 4.0).min(n as f64 - 2.0) as u32;
            for i in lo..=hi {
                let g = (grey(view.get_pixel(i + 1, j)) - grey(view.get_pixel(i - 1, j))).abs();
                if g > max {
                    (arg, max) = (i, g);
                }
            }
            total += 1;
            // Within 1.5 panorama pixels (3 view pixels at this size): a thin pole has its two
            // sides either side of the meridian, both on fixed columns.
            if ((arg as f64 + 0.5) - expected).abs() <= 3.0 {
                on += 1;
            }
        }
        assert!(
            total > 30,
            "yaw {yaw}: the edge is clear in only {total} rows"
        );
        assert!(
            on as f64 >= 0.8 * total as f64,
            "yaw {yaw}: the edge at azimuth {az:.1}° is on column {expected:.1} in {on} of {total} rows"
        );
        checked += 1;
    }
    assert_eq!(checked, 4);
}

#[test]
fn markers_at_known_directions_land_at_the_predicted_pixels() {
    // A grey synthetic panorama with small coloured discs at known (azimuth, elevation).
    let (w, h) = (2048u32, 1024u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([90, 90, 90]));
    let markers = [
        (0.0, 0.0, [255, 0, 0]),
        (30.0, 10.0, [0, 255, 0]),
        (-20.0, -25.0, [0, 0, 255]),
        (100.0, 5.0, [255, 255, 0]),
        (200.0, -10.0, [255, 0, 255]),
        (-80.0, 30.0, [0, 255, 255]),
    ];
    let pano0 = Panorama::new(img.clone()).unwrap();
    for &(az, el, c) in &markers {
        let (u, v) = pano0.pixel_of(az, el);
        for dv in -3i64..=3 {
            for du in -3i64..=3 {
                if du * du + dv * dv <= 9 {
                    let x = ((u.floor() as i64 + du).rem_euclid(w as i64)) as u32;
                    let y = (v.floor() as i64 + dv) as u32;
                    img.put_pixel(x, y, Rgb(c));
                }
            }
        }
    }
    let pano = Panorama::new(img).unwrap();
    let n = 512;
    let views = pano.four_views(n).unwrap();
    let mut found = 0;
    for &(az, el, c) in &markers {
        for (k, &yaw) in VIEW_YAWS_DEG.iter().enumerate() {
            let cam = Pinhole::new(yaw, VIEW_FOV_DEG, n).unwrap();
            let Some((pi, pj)) = cam.pixel_of(az, el) else {
                continue;
            };
            if !(8.0..n as f64 - 8.0).contains(&pi) || !(8.0..n as f64 - 8.0).contains(&pj) {
                continue;
            }
            // The centroid of the marker's colour in the view.
            let (mut si, mut sj, mut m) = (0.0, 0.0, 0.0);
            for (i, j, p) in views[k].enumerate_pixels() {
                let d: i32 = (0..3).map(|q| (p[q] as i32 - c[q] as i32).abs()).sum();
                if d < 60 {
                    si += i as f64 + 0.5;
                    sj += j as f64 + 0.5;
                    m += 1.0;
                }
            }
            assert!(m > 3.0, "marker {az},{el} not visible in view {yaw}");
            let (ci, cj) = (si / m, sj / m);
            assert!(
                (ci - pi).abs() < 1.0 && (cj - pj).abs() < 1.0,
                "marker {az},{el} in view {yaw}: at ({ci:.2}, {cj:.2}), predicted ({pi:.2}, {pj:.2})"
            );
            found += 1;
        }
    }
    assert_eq!(found, markers.len(), "every marker is inside one view");
}
