//! Batch reading: bad inputs are failed records naming the reason and the batch goes on;
//! a rerun skips what is recorded; missing model files are named with the fetch command.

mod common;

use common::{Sign, composite, models, panorama};
use loci_extractor_ocr::batch::{OcrRecord, run_batch};
use loci_extractor_ocr::{OcrExtractor, OcrOptions};
use loci_extractor_vlm::batch::{ExtractRecord, Progress, list_panoramas, resume};

struct Quiet;
impl Progress for Quiet {
    fn record(&self, _: &ExtractRecord, _: usize) {}
}

#[test]
fn bad_images_are_failed_records_and_the_batch_goes_on_and_resumes() {
    let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let dir = tmp.path().join("panoramas");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let mut pano = panorama();
    composite(
        &mut pano,
        &Sign {
            text: "Ravintola Kappeli",
            azimuth_deg: 200.0,
            elevation_deg: 4.0,
            size_px: 14.0,
            ink: [250, 250, 250],
            paper: [120, 20, 20],
        },
    );
    pano.save(dir.join("a-sign,60.1675,24.9500,.png"))
        .unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(dir.join("b-empty.jpg"), b"").unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(dir.join("c-garbage.png"), b"not an image").unwrap_or_else(|e| panic!("{e}"));
    image::RgbImage::new(300, 200)
        .save(dir.join("d-not-2to1.png"))
        .unwrap_or_else(|e| panic!("{e}"));
    let x = OcrExtractor::new(OcrOptions::default(), &models()).unwrap_or_else(|e| panic!("{e}"));
    let out = tmp.path().join("ocr.jsonl");
    let inputs = list_panoramas(&dir).unwrap_or_else(|e| panic!("{e}"));
    let (summary, stats) = run_batch(&x, inputs.clone(), &Default::default(), &out, &Quiet)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((summary.done, summary.failed), (1, 3));
    let text = std::fs::read_to_string(&out).unwrap_or_else(|e| panic!("{e}"));
    let records: Vec<OcrRecord> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(records.len(), 4);
    let by = |id: &str| {
        records
            .iter()
            .find(|r| r.base.panorama_id == id)
            .unwrap_or_else(|| panic!("no record for {id}"))
    };
    let a = by("a-sign");
    assert_eq!(a.base.status, "done");
    assert_eq!(
        (a.base.lat_deg, a.base.lon_deg),
        (Some(60.1675), Some(24.95))
    );
    assert_eq!(a.base.backend, "ocr");
    assert!(
        a.base.prompt_version.starts_with("ocr-v1+"),
        "{}",
        a.base.prompt_version
    );
    assert!(
        a.base
            .annotations
            .iter()
            .any(|t| t.get("amenity").map(String::as_str) == Some("restaurant")),
        "{:?}",
        a.base.annotations
    );
    assert!(
        a.texts
            .iter()
            .any(|t| t.kept && t.bounding_box.yaw_angle == 180)
    );
    assert!(a.base.latency_s > 0.0 && a.stage_s.det_s > 0.0);
    assert_eq!(stats.lines_kept, a.base.annotations.len());
    for (id, reason) in [
        ("b-empty", "cannot read the panorama image"),
        ("c-garbage", "cannot read the panorama image"),
        ("d-not-2to1", "300×200 px is not 2:1"),
    ] {
        let r = by(id);
        assert_eq!(r.base.status, "failed", "{id}");
        let e = r.base.error.as_deref().unwrap_or_default();
        assert!(e.contains(reason) && e.contains(id), "{id}: {e}");
        assert!(r.base.annotations.is_empty());
    }
    // A rerun finds every panorama recorded for this version and reads none.
    let again = resume(&out, "PP-OCRv4", x.version(), false).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(again.skip.len(), 4);
    let (s2, _) =
        run_batch(&x, inputs.clone(), &again.skip, &out, &Quiet).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((s2.done, s2.failed, s2.skipped), (0, 0, 4));
    // With --retry-failed only the failed ones are read again (and fail again).
    let retry = resume(&out, "PP-OCRv4", x.version(), true).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(retry.skip.len(), 1);
    // Another setting is another version: nothing is skipped for it.
    let y = OcrExtractor::new(
        OcrOptions {
            min_text_score: 0.5,
            ..OcrOptions::default()
        },
        &models(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_ne!(x.version(), y.version());
    let other = resume(&out, "PP-OCRv4", y.version(), false).unwrap_or_else(|e| panic!("{e}"));
    assert!(other.skip.is_empty());
}

#[test]
fn missing_models_and_bad_options_are_named() {
    let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let o = OcrOptions {
        models_dir: tmp.path().join("nowhere"),
        ..OcrOptions::default()
    };
    let e = OcrExtractor::new(o, &models())
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    for part in [
        "nowhere/det.onnx",
        "nowhere/rec.onnx",
        "nowhere/cls.onnx",
        "bash models/fetch.sh",
    ] {
        assert!(e.contains(part), "{part} not in: {e}");
    }
    let e = OcrExtractor::new(
        OcrOptions {
            min_text_score: 1.5,
            ..OcrOptions::default()
        },
        &models(),
    )
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    assert!(e.contains("min_text_score") && e.contains("1.5"), "{e}");
    let lex = tmp.path().join("lex.json");
    std::fs::write(&lex, "{\"amenity\": [\"cafe\"]}").unwrap_or_else(|e| panic!("{e}"));
    let e = OcrExtractor::new(
        OcrOptions {
            lexicon: lex,
            ..OcrOptions::default()
        },
        &models(),
    )
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    assert!(e.contains("lex.json") && e.contains("key=value"), "{e}");
    // A model file that is not a model: named.
    let bad = tmp.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap_or_else(|e| panic!("{e}"));
    for f in ["det.onnx", "rec.onnx", "cls.onnx"] {
        std::fs::write(bad.join(f), b"not onnx").unwrap_or_else(|e| panic!("{e}"));
    }
    let e = OcrExtractor::new(
        OcrOptions {
            models_dir: bad.clone(),
            ..OcrOptions::default()
        },
        &models(),
    )
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    assert!(e.contains("det.onnx") && e.contains("cannot load"), "{e}");
}
