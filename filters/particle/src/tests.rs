#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]
use super::*;

fn grid(cols: usize, rows: usize, cell_size_m: f64) -> CellGrid {
    CellGrid::new(PointM::new(0.0, 0.0), cell_size_m, cols, rows)
}

fn opts(n: usize, seed: u64) -> ParticleOptions {
    ParticleOptions {
        particles: n,
        seed,
        ..ParticleOptions::default()
    }
}

/// A Gaussian log-likelihood field around `truth` (σ metres), the oracle's shape.
fn field(g: &CellGrid, truth: PointM, sigma_m: f64) -> Vec<f32> {
    (0..g.len())
        .map(|i| {
            let c = g.centre(i / g.cols, i % g.cols);
            let d2 = (c.x - truth.x).powi(2) + (c.y - truth.y).powi(2);
            (-0.5 * d2 / (sigma_m * sigma_m)) as f32
        })
        .collect()
}

#[test]
fn an_informative_field_pulls_both_filters_onto_the_truth_along_a_path() {
    let g = grid(100, 80, 20.0);
    let mut pf = ParticleFilter::new(g, opts(20_000, 3), Prior::Uniform).unwrap();
    let mut hf = loci_filter_histogram::HistogramFilter::new(
        g,
        loci_filter_histogram::HistogramOptions::default(),
        loci_filter_histogram::Prior::Uniform,
    )
    .unwrap();
    let mut truth = PointM::new(300.0, 500.0);
    let step = VectorM::new(10.0, 4.0);
    for _ in 0..40 {
        let ll = field(&g, truth, 40.0);
        pf.update(&ll).unwrap();
        hf.update(&ll).unwrap();
        pf.predict(step).unwrap();
        hf.predict(step).unwrap();
        truth += step;
    }
    let ll = field(&g, truth, 40.0);
    pf.update(&ll).unwrap();
    hf.update(&ll).unwrap();
    let (ep, eh) = (pf.estimate().unwrap(), Filter::estimate(&hf).unwrap());
    assert!(
        (ep.mean_m - truth).norm() < 20.0,
        "particle mean {:?} vs {truth:?}",
        ep.mean_m
    );
    assert!(
        (eh.mean_m - truth).norm() < 20.0,
        "histogram mean {:?}",
        eh.mean_m
    );
    // Both filters report the same thing: means within a cell, the mass within 100 m of
    // the truth within 0.05 (both near 1 here; the particle estimate of a mass has a
    // standard error of at most 0.5/√ESS ≈ 0.005).
    assert!((ep.mean_m - eh.mean_m).norm() < g.cell_size_m);
    let (mp, mh) = (
        pf.mass_within(truth, 100.0),
        Filter::mass_within(&hf, truth, 100.0).unwrap(),
    );
    assert!(
        (mp - mh).abs() < 0.05,
        "mass within 100 m: particle {mp}, histogram {mh}"
    );
    assert!(mp > 0.9, "{mp}");
    assert!(pf.resamplings() > 0);
}

#[test]
fn systematic_resampling_is_unbiased_and_never_strays_a_whole_copy() {
    let g = grid(10, 1, 10.0);
    let n = 10;
    // Particle i in cell i, with weight ∝ i + 1 (i = 0 … 9).
    let weights: Vec<f64> = (0..n).map(|i| (i + 1) as f64 / 55.0).collect();
    let mut mean_counts = vec![0.0; n];
    let seeds = 2000;
    for seed in 0..seeds {
        let mut f = ParticleFilter::new(g, opts(n, seed), Prior::Uniform).unwrap();
        for i in 0..n {
            f.x[i] = i as f64 * 10.0 + 5.0;
            f.cell[i] = i as u32;
            f.logw[i] = weights[i].ln();
        }
        f.resample();
        let mut counts = vec![0usize; n];
        for &x in &f.x {
            counts[((x - 5.0) / 10.0).round() as usize] += 1;
        }
        for i in 0..n {
            // Systematic resampling gives ⌊N·w⌋ or ⌈N·w⌉ copies.
            let nw = n as f64 * weights[i];
            assert!(
                (counts[i] as f64 - nw).abs() < 1.0,
                "seed {seed} particle {i}: {} copies, N·w = {nw}",
                counts[i]
            );
            mean_counts[i] += counts[i] as f64 / seeds as f64;
        }
        assert!(f.logw.iter().all(|&l| (l + (n as f64).ln()).abs() < 1e-12));
    }
    for i in 0..n {
        // The count is a Bernoulli offset on ⌊N·w⌋: its mean over 2000 seeds has a standard
        // error ≤ 0.5/√2000 ≈ 0.011; 0.05 is > 4 standard errors.
        let nw = n as f64 * weights[i];
        assert!(
            (mean_counts[i] - nw).abs() < 0.05,
            "particle {i}: mean {} vs N·w {nw}",
            mean_counts[i]
        );
    }
}

#[test]
fn a_near_delta_cloud_moves_by_the_odometry_exactly_without_noise_and_unbiased_with_it() {
    let g = grid(200, 200, 10.0);
    let start = PointM::new(700.0, 900.0);
    let prior = Prior::Gaussian {
        centre_m: start,
        sigma_m: 0.5,
    };
    let noiseless = ParticleOptions {
        sigma_n_m_per_sqrt_m: 0.0,
        ..opts(5_000, 1)
    };
    let mut f = ParticleFilter::new(g, noiseless, prior).unwrap();
    let before = f.estimate().unwrap().mean_m;
    let odo = VectorM::new(37.3, -11.9);
    f.predict(odo).unwrap();
    let after = f.estimate().unwrap().mean_m;
    assert!(
        ((after - before) - odo).norm() < 1e-9,
        "{:?}",
        after - before
    );
    // With noise the mean still moves by the odometry (σ = 1 m/√m over 100 steps of 39 m:
    // per-axis σ of the mean = √(100·39)/√5000 ≈ 0.9 m) and the spread grows as predicted.
    let noisy = ParticleOptions {
        sigma_n_m_per_sqrt_m: 1.0,
        ..opts(5_000, 2)
    };
    let mut f = ParticleFilter::new(g, noisy, prior).unwrap();
    for _ in 0..100 {
        f.predict(odo * 0.1).unwrap();
    }
    let moved = f.estimate().unwrap().mean_m - start;
    assert!((moved - odo * 10.0).norm() < 4.0, "{moved:?}");
    let (x, _, _) = f.particles();
    let mean_x = x.iter().sum::<f64>() / x.len() as f64;
    let var_x = x.iter().map(|v| (v - mean_x).powi(2)).sum::<f64>() / x.len() as f64;
    let expect = 0.25 + 100.0 * (odo * 0.1).norm();
    assert!(
        (var_x / expect - 1.0).abs() < 0.1,
        "variance {var_x} vs {expect}"
    );
}

#[test]
fn the_same_seed_gives_the_same_bits_on_any_number_of_threads() {
    let g = grid(60, 50, 20.0);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let o = ParticleOptions {
                roughening_k: 0.2,
                uniform_fraction: 0.01,
                ..opts(30_000, 9)
            };
            let mut f = ParticleFilter::new(g, o, Prior::Uniform).unwrap();
            let mut truth = PointM::new(200.0, 300.0);
            let mut out = Vec::new();
            for _ in 0..8 {
                f.update(&field(&g, truth, 60.0)).unwrap();
                let e = f.estimate().unwrap();
                out.push((
                    e.mean_m.x.to_bits(),
                    e.mode_m.y.to_bits(),
                    f.mass_within(truth, 50.0).to_bits(),
                ));
                f.predict(VectorM::new(15.0, 5.0)).unwrap();
                truth += VectorM::new(15.0, 5.0);
            }
            (out, f.x.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
        })
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(3));
    // Another seed, another cloud.
    let other = ParticleFilter::new(g, opts(30_000, 10), Prior::Uniform).unwrap();
    let first = ParticleFilter::new(g, opts(30_000, 9), Prior::Uniform).unwrap();
    assert_ne!(other.x, first.x);
}

#[test]
fn bad_options_and_bad_likelihoods_are_refused_and_leave_the_belief_intact() {
    let g = grid(20, 20, 10.0);
    for (o, name) in [
        (opts(0, 0), "particles"),
        (opts(MAX_PARTICLES + 1, 0), "particles"),
        (
            ParticleOptions {
                resample_ess_fraction: 0.0,
                ..opts(10, 0)
            },
            "resample_ess_fraction",
        ),
        (
            ParticleOptions {
                uniform_fraction: 1.0,
                ..opts(10, 0)
            },
            "uniform_fraction",
        ),
        (
            ParticleOptions {
                sigma_n_m_per_sqrt_m: f64::NAN,
                ..opts(10, 0)
            },
            "sigma_n_m_per_sqrt_m",
        ),
    ] {
        match ParticleFilter::new(g, o, Prior::Uniform) {
            Err(FilterError::BadParameter { name: n, .. }) => assert_eq!(n, name),
            Err(e) => panic!("{name}: {e}"),
            Ok(_) => panic!("{name}: accepted"),
        }
    }
    assert!(ParticleFilter::new(grid(0, 0, 10.0), opts(10, 0), Prior::Uniform).is_err());
    let mut f = ParticleFilter::new(g, opts(500, 0), Prior::Uniform).unwrap();
    let before = f.logw.clone();
    let mut ll = vec![0.0f32; g.len()];
    ll[37] = f32::NAN;
    // Put a particle in cell 37 so that the NaN is looked up.
    f.x[0] = 175.0;
    f.y[0] = 15.0;
    f.cell[0] = 37;
    match f.update(&ll) {
        Err(FilterError::InvalidLikelihood { cell, row, col, .. }) => {
            assert_eq!((cell, row, col), (37, 1, 17));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(f.logw, before);
    let e = f.update(&vec![f32::NEG_INFINITY; g.len()]).unwrap_err();
    assert!(matches!(e, FilterError::Collapsed { .. }), "{e}");
    assert_eq!(f.logw, before);
    assert!(matches!(
        f.update(&[0.0; 3]),
        Err(FilterError::LengthMismatch { .. })
    ));
    assert_eq!(f.recoveries(), 0);
    // An update that rules out every particle but not the grid: the cloud is re-drawn
    // uniformly and weighed, so it lands where the likelihood allows.
    let start = Prior::Gaussian {
        centre_m: PointM::new(15.0, 15.0),
        sigma_m: 3.0,
    };
    let mut cloud = ParticleFilter::new(g, opts(2000, 5), start).unwrap();
    let mut only_far = vec![f32::NEG_INFINITY; g.len()];
    for r in 15..20 {
        for c in 15..20 {
            only_far[r * g.cols + c] = 0.0;
        }
    }
    cloud.update(&only_far).unwrap();
    assert_eq!(cloud.recoveries(), 1);
    let m = cloud.estimate().unwrap().mean_m;
    assert!(m.x > 150.0 && m.y > 150.0, "{m:?}");
    // Everything off the grid: re-drawn uniformly over it; a non-finite step is an error
    // that keeps the belief.
    let e = f.predict(VectorM::new(f64::NAN, 0.0)).unwrap_err();
    assert!(
        matches!(
            e,
            FilterError::BadParameter {
                name: "odometry_m",
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(f.logw, before);
    f.predict(VectorM::new(1e6, 0.0)).unwrap();
    assert_eq!(f.recoveries(), 1);
    let m = f.estimate().unwrap().mean_m;
    assert!(
        (m.x - 100.0).abs() < 15.0 && (m.y - 100.0).abs() < 15.0,
        "{m:?}"
    );
    let mut out = Vec::new();
    assert!(f.log_belief(&mut out));
    let total: f64 = out.iter().map(|&l| f64::from(l).exp()).sum();
    assert!((total - 1.0).abs() < 1e-4, "{total}");
}

#[test]
fn the_plugin_schema_is_the_options_type() {
    use loci_plugin::Configure;
    let text = ParticleFilter::options_schema().unwrap();
    let schema: serde_json::Value = serde_json::from_str(&text).unwrap();
    let defaults: serde_json::Map<String, serde_json::Value> = schema
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v["default"].clone()))
        .collect();
    let from_schema: ParticleConfig =
        serde_json::from_value(serde_json::Value::Object(defaults.clone())).unwrap();
    assert_eq!(from_schema, ParticleConfig::default());
    assert_eq!(defaults.len(), 8);
    assert!(
        schema["particles"]["doc"]
            .as_str()
            .unwrap()
            .starts_with("Number of particles N"),
        "{schema}"
    );
}

#[test]
fn masses_within_several_radii_are_each_the_bits_of_one_radius() {
    let g = grid(60, 40, 20.0);
    let mut f = ParticleFilter::new(g, opts(5_000, 3), Prior::Uniform).unwrap();
    let truth = PointM::new(610.0, 390.0);
    for step in 0..4 {
        f.update(&field(&g, truth, 80.0)).unwrap();
        let radii = [25.0, 50.0, 100.0, 400.0];
        let mut many = [0.0; 4];
        f.masses_within_into(truth, &radii, &mut many);
        for (m, &r) in many.iter().zip(&radii) {
            assert_eq!(
                m.to_bits(),
                f.mass_within(truth, r).to_bits(),
                "step {step} r {r}"
            );
        }
        assert!(
            many.windows(2).all(|w| w[0] <= w[1]) && many[3] > 0.5,
            "{many:?}"
        );
        f.predict(VectorM::new(12.0, -3.0)).unwrap();
    }
}
