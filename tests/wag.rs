//! The WAG image expert end to end on the bundled Helsinki map with embeddings made for the
//! test: every patch gets a random unit embedding, every panorama the embedding of the patch
//! nearest its true position plus noise (a stand-in for a trained encoder). WAG alone must
//! localise; its product with the MSM expert runs the same from flags and from Lua; bad
//! embedding files are named.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{fails, ok};
use loci_expert_wag::npy::{Array2, write};
use rand::{Rng, SeedableRng};

#[test]
fn wag_localises_and_multiplies_with_the_msm_expert() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 3, 600.0, 7);
    // The patches to embed, in the expert's order.
    ok(&["wag", "patches", "--map", &map, "-o", &p("centres.csv")]);
    let centres: Vec<[f64; 2]> = std::fs::read_to_string(p("centres.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .enumerate()
        .map(|(i, l)| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f[0], i.to_string());
            [f[3].parse().unwrap(), f[4].parse().unwrap()]
        })
        .collect();
    let dim = 32;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let patch: Vec<Vec<f32>> = (0..centres.len())
        .map(|_| (0..dim).map(|_| rng.random_range(-1.0f32..1.0)).collect())
        .collect();
    write(
        std::path::Path::new(&p("patches.npy")),
        &Array2 {
            rows: patch.len(),
            dim,
            data: patch.concat(),
        },
    )
    .unwrap();
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&paths).unwrap()).unwrap();
    let (mut ids, mut data) = (String::from("panorama_id\n"), Vec::new());
    let mut positions = String::from("panorama_id,lat_deg,lon_deg\n");
    for path in set["paths"].as_array().unwrap() {
        let id = path["id"].as_u64().unwrap();
        for (k, ll) in path["latlon_deg"].as_array().unwrap().iter().enumerate() {
            positions.push_str(&format!("path{id}-step{k},{},{}\n", ll[0], ll[1]));
        }
        for (k, pos) in path["positions_m"].as_array().unwrap().iter().enumerate() {
            let (x, y) = (pos[0].as_f64().unwrap(), pos[1].as_f64().unwrap());
            let nearest = (0..centres.len())
                .min_by(|&a, &b| {
                    let d = |c: [f64; 2]| (c[0] - x).powi(2) + (c[1] - y).powi(2);
                    d(centres[a]).total_cmp(&d(centres[b]))
                })
                .unwrap();
            ids.push_str(&format!("path{id}-step{k}\n"));
            data.extend(
                patch[nearest]
                    .iter()
                    .map(|v| v + rng.random_range(-0.4f32..0.4)),
            );
        }
    }
    let rows = data.len() / dim;
    write(
        std::path::Path::new(&p("panoramas.npy")),
        &Array2 { rows, dim, data },
    )
    .unwrap();
    std::fs::write(p("panoramas.npy.csv"), ids).unwrap();
    std::fs::write(p("positions.csv"), positions).unwrap();
    // σ_WAG by half-normal maximum likelihood on the true panorama–patch pairs.
    let fit = ok(&[
        "fit-sigma",
        "--map",
        &map,
        "--expert",
        "wag",
        "--positions",
        &p("positions.csv"),
        "--wag-patch-embeddings",
        &p("patches.npy"),
        "--wag-panorama-embeddings",
        &p("panoramas.npy"),
        "--json",
    ]);
    let fit: serde_json::Value = serde_json::from_slice(&fit.stdout).unwrap();
    let sigma = fit["sigma_wag"].as_f64().unwrap();
    // The nearest patch's own embedding plus noise: the true patch is (nearly) the best, the
    // semi-positives are unrelated random patches, about 1 below the best.
    assert!(sigma > 0.2 && sigma < 1.2, "{fit}");
    assert!(fit["samples"].as_u64().unwrap() >= fit["observations"].as_u64().unwrap());
    let base = [
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "--wag-patch-embeddings",
    ];
    let wag_files = [
        p("patches.npy"),
        "--wag-panorama-embeddings".into(),
        p("panoramas.npy"),
    ];
    let run = |out: &str, extra: &[&str]| {
        let mut a: Vec<&str> = base.to_vec();
        a.extend(wag_files.iter().map(String::as_str));
        a.extend(["-o", out]);
        a.extend_from_slice(extra);
        ok(&a);
        let s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(std::path::Path::new(out).join("summary.json")).unwrap(),
        )
        .unwrap();
        s
    };
    let odo = run(&p("odometry"), &[]);
    let wag = run(&p("wag"), &["--observations", "wag"]);
    // int8 storage localises the same way.
    let wag8 = run(
        &p("wag-int8"),
        &["--observations", "wag", "--wag-storage", "int8"],
    );
    let edc8 = wag8["edc_100_m"]["mean"].as_f64().unwrap();
    let edc32 = wag["edc_100_m"]["mean"].as_f64().unwrap();
    assert!(
        (edc8 - edc32).abs() <= 0.1 * edc32 + 20.0,
        "int8 {edc8} vs f32 {edc32}"
    );
    // int4 runs end to end (larger similarity errors: docs/image-expert.md, "Storage"; this
    // synthetic signal converges at once for every storage, 0.4 m, so it cannot rank them).
    let wag4 = run(
        &p("wag-int4"),
        &["--observations", "wag", "--wag-storage", "int4"],
    );
    let edc4 = wag4["edc_100_m"]["mean"].as_f64().unwrap();
    eprintln!("EDC100: f32 {edc32:.1}, int8 {edc8:.1}, int4 {edc4:.1} m");
    assert!(
        (edc4 - edc32).abs() <= 0.1 * edc32 + 20.0,
        "int4 {edc4} vs f32 {edc32}"
    );
    assert_eq!(
        wag4["config"]["experiment"]["experts"][0]["options"]["storage"],
        "int4"
    );
    let edc = |s: &serde_json::Value| s["edc_100_m"]["mean"].as_f64().unwrap();
    assert!(
        edc(&wag) < 0.3 * edc(&odo),
        "EDC100 wag {} vs odometry {}",
        edc(&wag),
        edc(&odo)
    );
    assert_eq!(
        wag["config"]["experiment"]["experts"][0]["options"]["sigma"],
        0.1809
    );
    // The product with the MSM expert: flags and Lua agree.
    run(
        &p("both-flags"),
        &["--observations", "msm,wag", "--matcher", "tag-similarity"],
    );
    let script = p("both.lua");
    std::fs::write(
        &script,
        format!(
            r#"return {{ map = "{map}", paths = "{paths}", output = "{}",
  experts = {{ {{ type = "msm", matcher = {{ type = "tag-similarity" }} }},
               {{ type = "wag", patch_embeddings = "{}", panorama_embeddings = "{}" }} }} }}"#,
            p("both-lua"),
            p("patches.npy"),
            p("panoramas.npy")
        ),
    )
    .unwrap();
    ok(&["run", &script]);
    let steps = |d: &str| std::fs::read(dir.path().join(d).join("steps.csv")).unwrap();
    assert!(steps("both-flags") == steps("both-lua"));
    assert!(steps("both-flags") != steps("wag"));
    // Embeddings for another patch grid are refused, naming the file and both counts.
    write(
        std::path::Path::new(&p("short.npy")),
        &Array2 {
            rows: 5,
            dim,
            data: vec![1.0; 5 * dim],
        },
    )
    .unwrap();
    let err = fails(&[
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &p("never"),
        "--observations",
        "wag",
        "--wag-patch-embeddings",
        &p("short.npy"),
        "--wag-panorama-embeddings",
        &p("panoramas.npy"),
    ]);
    assert!(
        err.contains("short.npy")
            && err.contains("5 patch embeddings")
            && err.contains(&format!("{} patches", centres.len())),
        "{err}"
    );
    // Missing files are named before anything runs.
    let err = fails(&[
        "run",
        "--map",
        &map,
        "--paths",
        &paths,
        "-o",
        &p("never"),
        "--observations",
        "wag",
    ]);
    assert!(err.contains("patch_embeddings"), "{err}");
}
