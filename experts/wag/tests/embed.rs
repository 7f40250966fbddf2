//! `embed_patches` on the real Rotterdam GeoTIFF with the tiny ONNX encoder: complete stores,
//! resumption after an interruption, keys that refuse another model, partial coverage.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use loci_core::{LatLon, LocalFrame, PatchGrid, PointM, RectM};
use loci_expert_wag::Embeddings;
use loci_expert_wag::embed::{EmbedRequest, embed_patches, patches_hash};
use loci_expert_wag::encoder::ImageEncoder;
use loci_expert_wag::store;
use loci_imagery::{Imagery, ImageryOptions};
use std::path::{Path, PathBuf};

fn here(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn runtime() -> PathBuf {
    let rt = here("../../models/onnxruntime/libonnxruntime.so");
    if !rt.is_file() {
        let ok = std::process::Command::new("bash")
            .arg(here("../../models/fetch.sh"))
            .status()
            .unwrap()
            .success();
        assert!(ok, "models/fetch.sh failed");
    }
    rt
}

struct Setup {
    imagery: Imagery,
    frame: LocalFrame,
    encoder: ImageEncoder,
}

fn setup() -> Setup {
    let imagery = Imagery::open(
        &here("../../data/imagery/pan1.tif"),
        &ImageryOptions::default(),
    )
    .unwrap();
    // The frame's origin is the image centre (51.8705 N, 4.3569 E); the image spans ±150 m.
    let frame = LocalFrame::new(LatLon::new(51.870519, 4.356928));
    let encoder =
        ImageEncoder::load(&here("tests/fixtures/tiny_tokens.onnx"), &runtime(), 1).unwrap();
    Setup {
        imagery,
        frame,
        encoder,
    }
}

fn grid(half_m: f64) -> PatchGrid {
    PatchGrid::lattice(
        RectM::new(PointM::new(-half_m, -half_m), PointM::new(half_m, half_m)),
        73.0,
        36.5,
    )
    .unwrap()
}

fn request<'a>(s: &'a Setup, patches: &'a PatchGrid, allow_partial: bool) -> EmbedRequest<'a> {
    EmbedRequest {
        imagery: &s.imagery,
        frame: &s.frame,
        patches,
        encoder: &s.encoder,
        allow_partial,
        batch: 4,
        model_label: "tiny_tokens.onnx".into(),
    }
}

#[test]
fn a_store_is_complete_resumable_and_keyed() {
    let s = setup();
    let patches = grid(140.0);
    assert!(patches.len() >= 36, "{}", patches.len());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rotterdam.wag");
    let mut calls = Vec::new();
    let r = embed_patches(&request(&s, &patches, false), &out, &mut |d, n| {
        calls.push((d, n))
    })
    .unwrap();
    assert_eq!(
        (r.patches, r.embedded, r.uncovered, r.resumed_from),
        (patches.len(), patches.len(), 0, 0)
    );
    assert_eq!(calls.last(), Some(&(patches.len(), patches.len())));
    let full = std::fs::read(&out).unwrap();
    let e = Embeddings::from_file(&out, Some(&patches_hash(&s.frame, &patches))).unwrap();
    assert_eq!((e.rows(), e.dim()), (patches.len(), 4));
    assert!(e.missing().is_empty());
    // Real imagery (the token model's normalisation makes gray levels change direction):
    // neighbouring patches differ.
    assert_ne!(e.row(0), e.row(1));

    // Interrupted after 10 whole rows and a torn eleventh: the reader refuses it, a rerun
    // finishes it, and the result is byte-identical.
    let (h, start) = store::read_header(&out).unwrap();
    std::fs::write(&out, &full[..start as usize + 10 * h.row_bytes() + 7]).unwrap();
    let err = Embeddings::from_file(&out, None).unwrap_err().to_string();
    assert!(
        err.contains("incomplete: 10 of") && err.contains("loci wag embed"),
        "{err}"
    );
    let r = embed_patches(&request(&s, &patches, false), &out, &mut |_, _| {}).unwrap();
    assert_eq!((r.resumed_from, r.embedded), (10, patches.len() - 10));
    assert_eq!(std::fs::read(&out).unwrap(), full);

    // Issue 28 item 11: every single-bit flip of the payload (20 positions over the rows,
    // values and checksums alike) is refused by the reader, naming its row; a resumed run
    // keeps the rows before it, embeds again from it, and restores the store exactly.
    let row_bytes = h.row_bytes();
    let payload = full.len() - start as usize;
    for k in 0..20usize {
        let at = start as usize + (k * 7919 + 13) % payload;
        let bit = 1u8 << (k % 8);
        let mut flipped = full.clone();
        flipped[at] ^= bit;
        std::fs::write(&out, &flipped).unwrap();
        let row = (at - start as usize) / row_bytes;
        let err = Embeddings::from_file(&out, None).unwrap_err().to_string();
        assert!(
            err.contains(&format!("row {row} (patch {row}) fails its checksum")),
            "flip at byte {at}: {err}"
        );
        if k < 3 {
            let r = embed_patches(&request(&s, &patches, false), &out, &mut |_, _| {}).unwrap();
            assert_eq!(
                (r.resumed_from, r.damaged_cut, r.embedded),
                (row, patches.len() - row, patches.len() - row)
            );
            assert_eq!(std::fs::read(&out).unwrap(), full);
        }
    }
    // Two whole rows swapped: each fails (the checksum covers the row's index).
    let mut swapped = full.clone();
    let (a, b) = (start as usize, start as usize + row_bytes);
    let first: Vec<u8> = swapped[a..b].to_vec();
    swapped.copy_within(b..b + row_bytes, a);
    swapped[b..b + row_bytes].copy_from_slice(&first);
    if swapped != full {
        std::fs::write(&out, &swapped).unwrap();
        let err = Embeddings::from_file(&out, None).unwrap_err().to_string();
        assert!(err.contains("row 0 (patch 0) fails its checksum"), "{err}");
    }
    std::fs::write(&out, &full).unwrap();

    // Another patch grid: the run refuses the store.
    let other = grid(100.0);
    let err = Embeddings::from_file(&out, Some(&patches_hash(&s.frame, &other)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("another patch grid"), "{err}");

    // Another model: embedding into the same store is refused, naming both.
    let pooled =
        ImageEncoder::load(&here("tests/fixtures/tiny_pooled.onnx"), &runtime(), 1).unwrap();
    let req = EmbedRequest {
        encoder: &pooled,
        model_label: "tiny_pooled.onnx".into(),
        ..request(&s, &patches, false)
    };
    let err = embed_patches(&req, &out, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("other inputs")
            && err.contains("tiny_tokens.onnx")
            && err.contains("tiny_pooled.onnx"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&out).unwrap(),
        full,
        "the refused run must not touch the store"
    );
}

#[test]
fn imagery_that_does_not_cover_the_patches_is_refused_or_embedded_in_part() {
    let s = setup();
    let patches = grid(300.0);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("partial.wag");
    let err = embed_patches(&request(&s, &patches, false), &out, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("covers") && err.contains('%') && err.contains("--allow-partial-coverage"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written on refusal");
    let r = embed_patches(&request(&s, &patches, true), &out, &mut |_, _| {}).unwrap();
    assert!(r.uncovered > 0 && r.embedded > 0 && r.uncovered + r.embedded == patches.len());
    let e = Embeddings::from_file(&out, None).unwrap();
    assert_eq!(e.missing().len(), r.uncovered);
}
