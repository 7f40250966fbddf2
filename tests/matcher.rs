//! `loci matcher pairs|train|eval` end to end on the Helsinki extract, small settings.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{loci, ok};

#[test]
fn pairs_train_eval_and_their_bad_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_owned();
    let (map, tr, va, model, scores) = (
        p("h.lmap"),
        p("tr.jsonl"),
        p("va.jsonl"),
        p("m.safetensors"),
        p("s.csv"),
    );
    ok(&["map", "build", "data/helsinki.osm.pbf", "-o", &map]);
    ok(&[
        "matcher",
        "pairs",
        "--map",
        &map,
        "-o",
        &tr,
        "--val-output",
        &va,
        "--positives",
        "600",
    ]);
    let out = ok(&[
        "matcher",
        "train",
        "--train",
        &tr,
        "--val",
        &va,
        "-o",
        &model,
        "--epochs",
        "3",
        "--batch-size",
        "256",
        "--lr",
        "0.003",
    ]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(
        log.contains("epoch  3:") && log.contains("val ROC-AUC"),
        "{log}"
    );
    let header: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("m.json")).unwrap()).unwrap();
    assert_eq!(header["encoder"]["id"], "hashed-ngrams-v1-256");
    assert_eq!(header["vocabulary"].as_array().unwrap().len(), 108);
    // The pairs say where they came from; the model records its training map.
    let source: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("va.jsonl.source.json")).unwrap()).unwrap();
    assert_eq!(source["map_source"], "helsinki.osm.pbf");
    assert_eq!(source["split"], "validation (east)");
    assert_eq!(
        header["trained_on_maps"],
        serde_json::json!(["helsinki.osm.pbf"])
    );
    // Evaluating on that map warns (fit, not generalization); so do the training pairs;
    // the held-out validation pairs do not.
    let trained_here = "was trained on pairs from helsinki.osm.pbf";
    for (args, warns) in [
        (
            vec!["--map", map.as_str(), "--positives", "50"],
            trained_here,
        ),
        (vec!["--pairs", tr.as_str()], "where"),
        (vec!["--pairs", va.as_str()], ""),
    ] {
        let mut all = vec!["matcher", "eval", "--model", model.as_str()];
        all.extend(args);
        let err = String::from_utf8_lossy(&ok(&all).stderr).into_owned();
        if warns.is_empty() {
            assert!(!err.contains("warning"), "{err}");
        } else {
            assert!(err.contains("warning") && err.contains(warns), "{err}");
        }
    }

    let out = ok(&[
        "matcher",
        "eval",
        "--model",
        &model,
        "--pairs",
        &va,
        "--json",
        "--dump-scores",
        &scores,
    ]);
    let e: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    for k in [
        "roc_auc",
        "precision_at_0_8",
        "recall_at_0_8",
        "f1_at_0_8",
        "pairs",
    ] {
        assert!(e[k].is_number(), "{k} in {e}");
    }
    // Spatially disjoint validation, three epochs: clearly better than chance.
    assert!(e["roc_auc"].as_f64().unwrap() > 0.9, "{e}");
    let rows = std::fs::read_to_string(&scores).unwrap();
    assert!(rows.starts_with("label,score\n"));
    assert_eq!(
        rows.lines().count() as u64,
        1 + e["pairs"].as_u64().unwrap()
    );

    // The trained model drives the MSM expert.
    let (paths, run_out) = (p("p.json"), p("run"));
    ok(&[
        "paths",
        "--map",
        &map,
        "-o",
        &paths,
        "--count",
        "2",
        "--length-m",
        "300",
    ]);
    ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &run_out,
        "--observations",
        "msm",
        "--matcher",
        "learned",
        "--model",
        &model,
    ]);
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("run/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["config"]["observers"], "msm(learned) ← simulated");
    assert!(
        summary["config"]["steps"].as_u64().unwrap() > 10,
        "{summary}"
    );
    // Without --model the shipped Helsinki model is used, and it says so.
    let out = ok(&[
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &run_out,
        "--observations",
        "msm",
    ]);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("loci-matcher-helsinki.safetensors"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The map side was cached next to the map, and a second run reads it back.
    assert!(std::path::Path::new(&format!("{map}.matcher-cache")).exists());

    // A bad line: named by number, or skipped on request.
    let mut text = std::fs::read_to_string(&va).unwrap();
    text.insert_str(0, "{\"broken\": true}\n");
    let bad = p("bad.jsonl");
    std::fs::write(&bad, text).unwrap();
    let out = loci(&["matcher", "eval", "--model", &model, "--pairs", &bad]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.jsonl:1"));
    let out = ok(&[
        "matcher",
        "eval",
        "--model",
        &model,
        "--pairs",
        &bad,
        "--bad-lines",
        "skip",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.jsonl:1: skipped"));
    // A header whose encoder does not fit the weights' encoder: a clear error naming both; a
    // model of a file encoder without its embeddings: a clear error.
    let hdr = std::path::Path::new(&model).with_extension("json");
    let text = std::fs::read_to_string(&hdr).unwrap();
    let mut h: serde_json::Value = serde_json::from_str(&text).unwrap();
    h["encoder"]["dim"] = serde_json::json!(64);
    std::fs::write(&hdr, h.to_string()).unwrap();
    let out = loci(&["matcher", "eval", "--model", &model, "--pairs", &va]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("width 64") && err.contains("width 256"),
        "{err}"
    );
    h["encoder"]["id"] = serde_json::json!("file:text-embedding-005");
    std::fs::write(&hdr, h.to_string()).unwrap();
    let out = loci(&["matcher", "eval", "--model", &model, "--pairs", &va]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--embeddings"));
    std::fs::write(&hdr, text).unwrap();
    // Without --model, eval uses the shipped model.
    let out = ok(&["matcher", "eval", "--pairs", &va, "--json"]);
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(e["roc_auc"].as_f64().unwrap() > 0.9, "{e}");
}
