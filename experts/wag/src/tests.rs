use super::*;
use loci_core::Panorama;
use rand::{Rng, SeedableRng};

#[test]
fn eq_6_with_the_half_against_hand_worked_values() {
    // s = [0.9, 0.5, 0.9 − 0.1809]: the best patches get 0, a residual of one σ gets −½,
    // and 0.4/0.1809 = 2.2112 σ gets −½·2.2112² = −2.4447.
    let mut s = vec![0.9f32, 0.5, 0.9 - 0.1809];
    assert_eq!(
        log_likelihood_in_place(&mut s, 0.1809),
        Evidence::Informative
    );
    assert_eq!(s[0], 0.0);
    assert!((s[2] - (-0.5)).abs() < 1e-5, "{}", s[2]);
    let r = 0.4f64 / 0.1809;
    assert!((f64::from(s[1]) - (-0.5 * r * r)).abs() < 1e-4, "{}", s[1]);
    let mut none = vec![f32::NAN; 3];
    assert_eq!(
        log_likelihood_in_place(&mut none, 0.1809),
        Evidence::Uninformative
    );
    // A patch without a similarity (no imagery) gets the mean of the others: (0 + −½)/2.
    let mut s = vec![0.9f32, f32::NAN, 0.9 - 0.1809];
    assert_eq!(
        log_likelihood_in_place(&mut s, 0.1809),
        Evidence::Informative
    );
    assert!((s[1] - (-0.25)).abs() < 1e-5, "{}", s[1]);
}

#[test]
fn eq_6_in_parallel_chunks_is_the_bits_of_one_sequential_pass() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let s: Vec<f32> = (0..20_011)
        .map(|i| {
            if i % 997 == 3 {
                f32::NAN
            } else {
                rng.random_range(-0.4..0.7)
            }
        })
        .collect();
    // The definition, in patch order.
    let max = s
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    let k = (0.5 / (0.3309f64 * 0.3309)) as f32;
    let mut want: Vec<f32> = s.iter().map(|&v| -k * (max - v) * (max - v)).collect();
    let (mut sum, mut n) = (0.0f64, 0usize);
    for v in want.iter().filter(|v| !v.is_nan()) {
        sum += f64::from(*v);
        n += 1;
    }
    for v in want.iter_mut().filter(|v| v.is_nan()) {
        *v = (sum / n as f64) as f32;
    }
    let mut got = s.clone();
    assert_eq!(
        log_likelihood_in_place(&mut got, 0.3309),
        Evidence::Informative
    );
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&got), bits(&want));
}

#[test]
fn nan_rows_are_missing_and_score_nan() {
    let e = Embeddings::new(3, 2, vec![3.0, 4.0, f32::NAN, f32::NAN, 0.0, 1.0]).unwrap();
    assert_eq!(e.missing(), &[1]);
    assert!(e.row(1).is_none());
    let mut out = vec![0.0; 3];
    similarities(&e, &[0.0, 1.0], &mut out).unwrap();
    assert!((out[0] - 0.8).abs() < 1e-6 && out[1].is_nan() && (out[2] - 1.0).abs() < 1e-6);
}

fn random_unit(rng: &mut rand_chacha::ChaCha8Rng, rows: usize, dim: usize) -> Embeddings {
    let data: Vec<f32> = (0..rows * dim)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    Embeddings::new(rows, dim, data).unwrap()
}

#[test]
fn similarities_are_the_cosines_for_any_dimension_and_chunking() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for (rows, dim) in [(1, 1), (10, 7), (9000, 384), (4097, 13)] {
        let e = random_unit(&mut rng, rows, dim);
        let q = random_unit(&mut rng, 1, dim);
        let q = q.row(0).unwrap();
        let mut out = vec![0.0; rows];
        similarities(&e, q, &mut out).unwrap();
        for (i, &s) in out.iter().enumerate() {
            let want: f64 = e
                .row(i)
                .unwrap()
                .iter()
                .zip(q)
                .map(|(a, b)| f64::from(*a) * f64::from(*b))
                .sum();
            assert!((f64::from(s) - want).abs() < 1e-5, "{rows}×{dim} row {i}");
            assert!(s.abs() <= 1.0 + 1e-5);
        }
    }
    let e = random_unit(&mut rng, 3, 4);
    assert!(similarities(&e, &[1.0; 5], &mut [0.0; 3]).is_err());
    assert!(similarities(&e, &[0.5; 4], &mut [0.0; 2]).is_err());
}

#[test]
fn embeddings_are_normalised_and_bad_rows_named() {
    let e = Embeddings::new(2, 2, vec![3.0, 4.0, 0.0, -2.0]).unwrap();
    assert_eq!(e.row(0).unwrap(), &[0.6, 0.8]);
    assert_eq!(e.row(1).unwrap(), &[0.0, -1.0]);
    let err = Embeddings::new(2, 2, vec![1.0, 0.0, 0.0, 0.0]).unwrap_err();
    assert_eq!(err, EmbeddingsError::ZeroRow { row: 1 });
    assert!(err.to_string().contains("row 1 is all zeros"), "{err}");
    let err = Embeddings::new(1, 2, vec![1.0, f32::NAN]).unwrap_err();
    assert_eq!(err, EmbeddingsError::NonFinite { row: 0, column: 1 });
    assert!(Embeddings::new(1, 2, vec![1.0]).is_err());
}

#[test]
fn the_expert_reads_its_files_and_peaks_at_the_matching_patch() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (p, d) = (50, 16);
    let patches = random_unit(&mut rng, p, d);
    let pfile = dir.path().join("patches.npy");
    npy::write(
        &pfile,
        &npy::Array2 {
            rows: p,
            dim: d,
            data: (0..p)
                .flat_map(|i| patches.row(i).unwrap().to_vec())
                .collect(),
        },
    )
    .unwrap();
    // Panorama "a" looks like patch 17 (plus noise), "b" like patch 3.
    let near = |i: usize, rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f32> {
        patches
            .row(i)
            .unwrap()
            .iter()
            .map(|v| v + rng.random_range(-0.05..0.05))
            .collect()
    };
    let mut data = near(17, &mut rng);
    data.extend(near(3, &mut rng));
    let qfile = dir.path().join("panoramas.npy");
    npy::write(
        &qfile,
        &npy::Array2 {
            rows: 2,
            dim: d,
            data,
        },
    )
    .unwrap();
    std::fs::write(dir.path().join("panoramas.npy.csv"), "panorama_id\na\nb\n").unwrap();
    let e = WagExpert::new(
        Arc::new(Embeddings::from_npy(&pfile).unwrap()),
        Arc::new(PanoramaEmbeddings::read(&qfile).unwrap()),
        DEFAULT_SIGMA_WAG,
    )
    .unwrap();
    assert_eq!(e.patches(), p);
    let mut ll = vec![0.0; p];
    let pano = |id: &str| Panorama {
        id: id.into(),
        ..Default::default()
    };
    let obs = |pano: &Panorama| -> Vec<f32> {
        let mut ll = vec![0.0; p];
        e.log_likelihood(
            &Observation {
                panorama: pano,
                annotations: &[],
                history: &[],
            },
            &mut ll,
        )
        .unwrap();
        ll
    };
    let a = obs(&pano("a"));
    assert_eq!(a[17], 0.0);
    assert!(a.iter().enumerate().all(|(i, &v)| i == 17 || v < 0.0));
    assert_eq!(obs(&pano("b"))[3], 0.0);
    // An unknown panorama is an error naming it and the file.
    let err = e
        .log_likelihood(
            &Observation {
                panorama: &pano("zz"),
                annotations: &[],
                history: &[],
            },
            &mut ll,
        )
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("\"zz\"") && err.contains("panoramas.npy"),
        "{err}"
    );
    // Ids that do not match the rows, and duplicates, are named with their line.
    std::fs::write(dir.path().join("panoramas.npy.csv"), "panorama_id\na\n").unwrap();
    let err = PanoramaEmbeddings::read(&qfile).unwrap_err().to_string();
    assert!(err.contains("1 ids for 2 embedding rows"), "{err}");
    std::fs::write(dir.path().join("panoramas.npy.csv"), "panorama_id\na\na\n").unwrap();
    let err = PanoramaEmbeddings::read(&qfile).unwrap_err().to_string();
    assert!(err.contains("line 3") && err.contains("twice"), "{err}");
    // A dimension mismatch between the two files is refused.
    let other = dir.path().join("other.npy");
    npy::write(
        &other,
        &npy::Array2 {
            rows: 2,
            dim: 3,
            data: vec![1.0; 6],
        },
    )
    .unwrap();
    std::fs::write(dir.path().join("other.npy.csv"), "panorama_id\na\nb\n").unwrap();
    let err = WagExpert::new(
        Arc::new(Embeddings::from_npy(&pfile).unwrap()),
        Arc::new(PanoramaEmbeddings::read(&other).unwrap()),
        DEFAULT_SIGMA_WAG,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.contains("dimension 16") && err.contains("have 3"),
        "{err}"
    );
}

#[test]
fn int8_storage_keeps_similarities_within_a_thousandth_and_the_ranking() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for (rows, dim) in [(5000, 384), (3000, 13), (700, 600)] {
        let e = random_unit(&mut rng, rows, dim);
        let q8 = Int8Embeddings::from_f32(&e);
        for _ in 0..5 {
            let q = random_unit(&mut rng, 1, dim);
            let q = q.row(0).unwrap();
            let (mut a, mut b) = (vec![0.0; rows], vec![0.0; rows]);
            similarities(&e, q, &mut a).unwrap();
            similarities_int8(&q8, q, &mut b).unwrap();
            let worst = a
                .iter()
                .zip(&b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            // The bound ½·scale_row·Σ|q_i| is ≈ 10⁻³ at dimension 384, larger for short rows.
            let bound = if dim >= 384 { 2e-3 } else { 1e-2 };
            assert!(worst < bound, "{rows}×{dim}: max |Δs| {worst}");
            let top = |s: &[f32]| {
                let mut i: Vec<usize> = (0..s.len()).collect();
                i.sort_by(|&x, &y| s[y].total_cmp(&s[x]));
                i.truncate(10);
                i
            };
            let (ta, tb) = (top(&a), top(&b));
            assert_eq!(ta[0], tb[0], "{rows}×{dim}: argmax");
            assert!(
                ta.iter().filter(|i| tb.contains(i)).count() >= 9,
                "{rows}×{dim}: top-10"
            );
        }
    }
    // Missing rows stay NaN; Auto picks int8 only for big matrices.
    let e = Embeddings::new(2, 2, vec![1.0, 0.0, f32::NAN, f32::NAN]).unwrap();
    let mut out = vec![0.0; 2];
    similarities_int8(&Int8Embeddings::from_f32(&e), &[1.0, 0.0], &mut out).unwrap();
    assert!((out[0] - 1.0).abs() < 1e-3 && out[1].is_nan());
    assert_eq!(Storage::Auto.resolve(1000, 384), Storage::F32);
    assert_eq!(Storage::Auto.resolve(494_209, 384), Storage::Int8);
    assert!(Storage::parse("f16").is_err());
    // int4 only when asked for: auto never picks it.
    assert_eq!(Storage::parse("int4").unwrap(), Storage::Int4);
    assert_eq!(Storage::Int4.resolve(1000, 384), Storage::Int4);
    assert_eq!(Storage::Auto.resolve(10_000_000, 384), Storage::Int8);
    let err = Storage::parse("int2").unwrap_err().to_string();
    assert!(err.contains("auto, f32, int8, int4"), "{err}");
}

#[test]
fn sigma_residuals_are_the_gaps_to_the_best_patch_of_the_containing_patches() {
    let s = [0.9f32, 0.5, f32::NAN, 0.7];
    assert_eq!(residuals(&s, &[1, 2, 3]).len(), 2);
    let r = residuals(&s, &[1, 3]);
    assert!((r[0] - 0.4).abs() < 1e-6 && (r[1] - 0.2).abs() < 1e-6);
    let sigma = fit_sigma(&r).unwrap();
    assert!((sigma - (0.1f64).sqrt()).abs() < 1e-6);
    assert!(fit_sigma(&[]).is_none());
    assert!(residuals(&[f32::NAN], &[0]).is_empty());
}
