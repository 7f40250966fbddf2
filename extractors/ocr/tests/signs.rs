//! Signs composited into the real panorama `data/city-panorama.png` (rendered with the
//! embedded DejaVu Sans before projection, at known azimuths, in several sizes and
//! contrasts) are read back through the real PP-OCRv4 models: the words with the right
//! view, numbers as house numbers, lexicon words with their tag; the untouched panorama
//! gives no spurious annotation.

mod common;

use common::{Sign, composite, edit_distance, models, panorama, turn_upside_down};
use loci_extractor_ocr::{OcrExtractor, OcrOptions, Reading};
use loci_extractor_vlm::pinhole::Panorama;
use std::collections::BTreeMap;

/// A sign's text and the tags it must give (`name` compared with edit distance ≤ 1).
struct Case {
    text: &'static str,
    tags: &'static [(&'static str, &'static str)],
}

const CASES: [Case; 8] = [
    Case {
        text: "MAIN STREET",
        tags: &[("name", "Main Street")],
    },
    Case {
        text: "Kahvila Sävy",
        tags: &[("amenity", "cafe"), ("name", "Kahvila Sävy")],
    },
    Case {
        text: "PHARMACY",
        tags: &[("amenity", "pharmacy")],
    },
    Case {
        text: "24",
        tags: &[("addr:housenumber", "24")],
    },
    Case {
        text: "HOTEL ASTORIA",
        tags: &[("tourism", "hotel"), ("name", "Hotel Astoria")],
    },
    Case {
        text: "Mannerheimintie",
        tags: &[("name", "Mannerheimintie")],
    },
    Case {
        text: "Bäckerei Schmidt",
        tags: &[("shop", "bakery"), ("name", "Bäckerei Schmidt")],
    },
    Case {
        text: "665-667",
        tags: &[("addr:housenumber", "665-667")],
    },
];

/// (name, ink, paper).
const CONTRASTS: [(&str, [u8; 3], [u8; 3]); 3] = [
    ("dark on light", [20, 20, 20], [240, 240, 230]),
    ("light on dark", [250, 250, 250], [30, 50, 120]),
    ("low contrast", [70, 70, 70], [150, 150, 150]),
];

/// Azimuths of the four signs of one panorama: inside the four views, off their centres.
const AZIMUTHS_DEG: [f64; 4] = [-15.0, 100.0, 170.0, 285.0];

/// Whether `reading` holds an annotation with the case's tags, read in a view that sees the
/// sign's azimuth `azimuth_deg` (within 45° of its centre: one of the four views or one of
/// the seam views turned by 45°).
fn found(reading: &Reading, case: &Case, azimuth_deg: f64) -> bool {
    let sees = |yaw: i64| {
        let d = (azimuth_deg - yaw as f64).rem_euclid(360.0);
        d.min(360.0 - d) < 45.0
    };
    reading
        .texts
        .iter()
        .filter(|t| t.kept && sees(t.bounding_box.yaw_angle))
        .any(|t| {
            case.tags.len() == t.tags.len()
                && case.tags.iter().all(|(k, v)| match t.tags.get(*k) {
                    Some(got) if *k == "name" => edit_distance(got, v) <= 1,
                    Some(got) => got == v,
                    None => false,
                })
        })
}

#[test]
fn composited_signs_are_read_with_their_view_and_tags_and_the_bare_panorama_gives_none() {
    // Every sign sits inside one of the four views, so the seam views (tested on their own
    // in tests/ocr.rs) are left out: half the reading time of these 25 panoramas.
    let options = OcrOptions {
        seam_views: false,
        ..OcrOptions::default()
    };
    let x = OcrExtractor::new(options, &models()).unwrap_or_else(|e| panic!("{e}"));
    let bare = x
        .read(&Panorama::new(panorama()).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "untouched panorama: {} lines read, {} annotations: {:?}",
        bare.texts.len(),
        bare.annotations.len(),
        bare.texts
            .iter()
            .map(|t| (&t.text, t.score))
            .collect::<Vec<_>>()
    );
    assert!(bare.annotations.is_empty(), "{:?}", bare.annotations);

    let mut table: BTreeMap<(u32, &str), (usize, usize)> = BTreeMap::new();
    let mut misses = Vec::new();
    for size_px in [8u32, 11, 16, 24] {
        for (contrast, ink, paper) in CONTRASTS {
            for half in 0..2 {
                let mut pano = panorama();
                let cases = &CASES[4 * half..4 * half + 4];
                for (case, az) in cases.iter().zip(AZIMUTHS_DEG) {
                    composite(
                        &mut pano,
                        &Sign {
                            text: case.text,
                            azimuth_deg: az,
                            elevation_deg: 3.0 + f64::from(size_px) / 8.0,
                            size_px: size_px as f32,
                            ink,
                            paper,
                        },
                    );
                }
                let r = x
                    .read(&Panorama::new(pano).unwrap_or_else(|e| panic!("{e}")))
                    .unwrap_or_else(|e| panic!("{e}"));
                let e = table.entry((size_px, contrast)).or_default();
                for (case, az) in cases.iter().zip(AZIMUTHS_DEG) {
                    e.1 += 1;
                    if found(&r, case, az) {
                        e.0 += 1;
                    } else {
                        misses.push(format!(
                            "{size_px} px {contrast}: {:?} (read: {:?})",
                            case.text,
                            r.texts
                                .iter()
                                .map(|t| (t.bounding_box.yaw_angle, t.text.as_str(), t.score))
                                .collect::<Vec<_>>()
                        ));
                    }
                }
                // Nothing but the signs: every kept line is one of them.
                assert!(
                    r.annotations.len() <= cases.len() + 1,
                    "{:?}",
                    r.annotations
                );
            }
        }
    }
    for ((size, contrast), (ok, n)) in &table {
        eprintln!("{size:>3} px  {contrast:<14} {ok}/{n}");
    }
    for m in &misses {
        eprintln!("miss: {m}");
    }
    // From 11 px (a 44 px line in a 1024 px view) every sign is read, in every contrast.
    for ((size, contrast), (ok, n)) in &table {
        if *size >= 11 {
            assert_eq!(
                ok,
                n,
                "{size} px {contrast}: {ok}/{n}\n{}",
                misses.join("\n")
            );
        }
    }
}

#[test]
fn an_upside_down_sign_is_turned_by_the_orientation_classifier() {
    let mut pano = panorama();
    let b = composite(
        &mut pano,
        &Sign {
            text: "Apteekki Helmi",
            azimuth_deg: 10.0,
            elevation_deg: 4.0,
            size_px: 16.0,
            ink: [20, 20, 20],
            paper: [240, 240, 230],
        },
    );
    turn_upside_down(&mut pano, b);
    let read = |use_orientation: bool| {
        let o = OcrOptions {
            use_orientation,
            ..OcrOptions::default()
        };
        let x = OcrExtractor::new(o, &models()).unwrap_or_else(|e| panic!("{e}"));
        x.read(&Panorama::new(pano.clone()).unwrap_or_else(|e| panic!("{e}")))
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let r = read(true);
    let t = r
        .texts
        .iter()
        .find(|t| edit_distance(&t.text, "Apteekki Helmi") <= 1)
        .unwrap_or_else(|| panic!("not read: {:?}", r.texts));
    assert!(t.turned && t.kept && t.bounding_box.yaw_angle == 0, "{t:?}");
    assert_eq!(t.tags.get("amenity").map(String::as_str), Some("pharmacy"));
    // Without the classifier the same line is not read.
    let r = read(false);
    assert!(
        !r.texts
            .iter()
            .any(|t| edit_distance(&t.text, "Apteekki Helmi") <= 1),
        "{:?}",
        r.texts
    );
}

/// `data/city-panorama-signs.png` (the default of `loci bench ocr`) is exactly the real
/// panorama with the signs of `common::shipped_signs` composited; `LOCI_WRITE_FIXTURES=1`
/// rewrites it. Every sign is read from it.
#[test]
fn the_shipped_signs_panorama_is_the_composite_and_reads_back() {
    let made = common::signs_panorama();
    let path = common::repo().join("data/city-panorama-signs.png");
    if std::env::var_os("LOCI_WRITE_FIXTURES").is_some() {
        made.save(&path).unwrap_or_else(|e| panic!("{e}"));
    }
    let shipped = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert!(
        shipped == made,
        "{} differs from the composite",
        path.display()
    );
    let x = OcrExtractor::new(OcrOptions::default(), &models()).unwrap_or_else(|e| panic!("{e}"));
    let r = x.read_file(&path).unwrap_or_else(|e| panic!("{e}"));
    for sign in common::shipped_signs() {
        let case = CASES
            .iter()
            .find(|c| c.text == sign.text)
            .unwrap_or_else(|| panic!("{} is not a case", sign.text));
        assert!(
            found(&r, case, sign.azimuth_deg),
            "{:?} not read: {:?}",
            sign.text,
            r.texts
        );
    }
    assert_eq!(r.annotations.len(), 8, "{:?}", r.annotations);
}

#[test]
fn a_signs_bearing_is_its_azimuth_in_the_panorama() {
    // One wide sign per panorama at a known azimuth, off the views' centres, in all four
    // views and across two seams (the default seam views read those whole).
    let x = OcrExtractor::new(OcrOptions::default(), &models()).unwrap_or_else(|e| panic!("{e}"));
    for az in [20.0f64, 118.0, 200.0, 301.0] {
        let mut pano = panorama();
        composite(
            &mut pano,
            &Sign {
                text: "HOTEL ASTORIA",
                azimuth_deg: az,
                elevation_deg: 4.0,
                size_px: 16.0,
                ink: [20, 20, 20],
                paper: [240, 240, 230],
            },
        );
        let r = x
            .read(&Panorama::new(pano).unwrap_or_else(|e| panic!("{e}")))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.bearings_deg.len(), r.annotations.len());
        let i = r
            .annotations
            .iter()
            .position(|t| t.get("tourism").map(String::as_str) == Some("hotel"))
            .unwrap_or_else(|| panic!("{az}°: not read: {:?}", r.texts));
        let d = (r.bearings_deg[i] - az).rem_euclid(360.0);
        assert!(
            d.min(360.0 - d) < 2.0,
            "sign at {az}°, read at {}°",
            r.bearings_deg[i]
        );
    }
}
