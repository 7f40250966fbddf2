use super::*;
use loci_core::PointM;

fn grid(cols: usize, rows: usize, cell_size_m: f64) -> CellGrid {
    CellGrid::new(PointM::new(0.0, 0.0), cell_size_m, cols, rows)
}

/// A filter whose belief is a point mass on cell (row, col).
fn delta(g: CellGrid, row: usize, col: usize) -> HistogramFilter {
    let mut f = HistogramFilter::new(g, HistogramOptions::default(), Prior::Uniform).unwrap();
    let mut ll = vec![f32::NEG_INFINITY; g.len()];
    ll[row * g.cols + col] = 0.0;
    f.update(&ll).unwrap();
    f
}

fn p(f: &HistogramFilter, row: usize, col: usize) -> f64 {
    (f.log_probability(row * f.grid().cols + col) as f64).exp()
}

/// Mean and variance of the belief along x and y, in cells.
fn moments(f: &HistogramFilter) -> (f64, f64, f64, f64) {
    let g = f.grid();
    let (mut mx, mut my, mut w) = (0.0, 0.0, 0.0);
    for r in 0..g.rows {
        for c in 0..g.cols {
            let q = p(f, r, c);
            mx += q * c as f64;
            my += q * r as f64;
            w += q;
        }
    }
    let (mx, my) = (mx / w, my / w);
    let (mut vx, mut vy) = (0.0, 0.0);
    for r in 0..g.rows {
        for c in 0..g.cols {
            let q = p(f, r, c);
            vx += q * (c as f64 - mx).powi(2);
            vy += q * (r as f64 - my).powi(2);
        }
    }
    (mx, my, vx / w, vy / w)
}

#[test]
fn kernels_sum_to_one() {
    let mut k = Vec::new();
    for (s, sigma) in [
        (0.0, None),
        (2.3, None),
        (-1.7, Some(0.8)),
        (5.5, Some(3.0)),
    ] {
        build_kernel(&mut k, s, sigma);
        let sum: f32 = k.iter().sum();
        assert!((sum - 1.0).abs() < 1e-6, "shift {s} sigma {sigma:?}: {sum}");
    }
}

#[test]
fn exact_integer_shift_moves_a_point_mass() {
    let mut f = delta(grid(40, 30, 20.0), 10, 10);
    f.predict_with_blur(VectorM::new(3.0 * 20.0, -2.0 * 20.0), None)
        .unwrap();
    assert!((p(&f, 8, 13) - 1.0).abs() < 1e-6);
    assert!((f.total_mass() - 1.0).abs() < 1e-6);
}

#[test]
fn sub_cell_shift_splits_mass_bilinearly() {
    let mut f = delta(grid(40, 30, 20.0), 10, 10);
    f.predict_with_blur(VectorM::new(0.25 * 20.0, 1.5 * 20.0), None)
        .unwrap();
    // x: 0.75 stays in col 10, 0.25 moves to col 11; y: 1.5 rows → rows 11 and 12 half each.
    assert!((p(&f, 11, 10) - 0.375).abs() < 1e-6);
    assert!((p(&f, 12, 10) - 0.375).abs() < 1e-6);
    assert!((p(&f, 11, 11) - 0.125).abs() < 1e-6);
    assert!((p(&f, 12, 11) - 0.125).abs() < 1e-6);
    let (mx, my, _, _) = moments(&f);
    assert!((mx - 10.25).abs() < 1e-5 && (my - 11.5).abs() < 1e-5);
}

#[test]
fn blur_has_the_requested_variance_and_conserves_mass() {
    let mut f = delta(grid(61, 61, 10.0), 30, 30);
    f.predict_with_blur(VectorM::new(0.0, 0.0), Some(2.0))
        .unwrap();
    let (mx, my, vx, vy) = moments(&f);
    assert!((mx - 30.0).abs() < 1e-5 && (my - 30.0).abs() < 1e-5);
    // The sampled Gaussian of σ = 2 cells, truncated at 4σ like scipy's gaussian_filter,
    // has variance 4 to within 0.05 %.
    assert!(
        (vx - 4.0).abs() < 2e-3 && (vy - 4.0).abs() < 2e-3,
        "{vx} {vy}"
    );
    assert!((f.total_mass() - 1.0).abs() < 1e-5);
}

#[test]
fn predict_derives_sigma_from_distance_and_skips_tiny_blurs() {
    // 10 m at 20 m cells: σ = 0.141·√10 / 20 = 0.022 cells < 0.1 → pure bilinear shift.
    let mut f = delta(grid(40, 30, 20.0), 10, 10);
    f.predict(VectorM::new(10.0, 0.0)).unwrap();
    assert!((p(&f, 10, 10) - 0.5).abs() < 1e-6 && (p(&f, 10, 11) - 0.5).abs() < 1e-6);
    // 100 m at 1 m cells: σ = 1.41 cells; variance = σ² along the unshifted axis.
    let mut f = delta(grid(201, 61, 1.0), 30, 20);
    f.predict(VectorM::new(100.0, 0.0)).unwrap();
    let (mx, _, _, vy) = moments(&f);
    assert!((mx - 120.0).abs() < 1e-4, "{mx}");
    let sigma2 = 0.141_f64.powi(2) * 100.0;
    assert!((vy - sigma2).abs() < 2e-3, "{vy} vs {sigma2}");
}

#[test]
fn mass_leaving_the_grid_is_lost_and_total_is_renormalised() {
    let g = grid(10, 10, 20.0);
    let mut f = HistogramFilter::new(g, HistogramOptions::default(), Prior::Uniform).unwrap();
    f.predict_with_blur(VectorM::new(5.0 * 20.0, 0.0), None)
        .unwrap();
    // Columns 0..5 received nothing but the floor (1e-40 of the most probable cell, so a
    // later observation can still bring mass back); the rest share the mass.
    let floor = p(&f, 3, 4);
    assert!(floor > 0.0 && floor < 1e-40, "{floor}");
    assert!((floor / (1.0 / 50.0) - 1e-40).abs() < 1e-44, "{floor}");
    assert!((p(&f, 3, 7) - 1.0 / 50.0).abs() < 1e-6);
    let mut f = delta(g, 5, 5);
    let err = f
        .predict_with_blur(VectorM::new(400.0, 0.0), None)
        .unwrap_err();
    assert!(err.to_string().contains("off the grid"), "{err}");
    // The belief is untouched by the failed step.
    assert!((p(&f, 5, 5) - 1.0).abs() < 1e-6);
}

#[test]
fn update_renormalises_and_rejects_bad_likelihoods_without_damage() {
    let g = grid(50, 40, 20.0);
    let mut f = HistogramFilter::new(g, HistogramOptions::default(), Prior::Uniform).unwrap();
    let ll: Vec<f32> = (0..g.len())
        .map(|i| ((i * 7919) % 113) as f32 * -0.37)
        .collect();
    f.update(&ll).unwrap();
    assert!((f.total_mass() - 1.0).abs() < 1e-5);
    let mut before = Vec::new();
    f.copy_log_probabilities(&mut before);
    let mut now = Vec::new();

    let mut nan = ll.clone();
    nan[1234] = f32::NAN;
    let err = f.update(&nan).unwrap_err().to_string();
    assert!(err.contains("cell 1234") && err.contains("row 24"), "{err}");
    f.copy_log_probabilities(&mut now);
    assert_eq!(now, before);

    let err = f
        .update(&vec![f32::NEG_INFINITY; g.len()])
        .unwrap_err()
        .to_string();
    assert!(err.contains("probability zero"), "{err}");
    f.copy_log_probabilities(&mut now);
    assert_eq!(now, before);

    assert!(f.update(&ll[1..]).is_err());
}

#[test]
fn estimates_and_mass_within() {
    let g = grid(100, 80, 20.0);
    let centre = PointM::new(1013.0, 795.0);
    let f = HistogramFilter::new(
        g,
        HistogramOptions::default(),
        Prior::Gaussian {
            centre_m: centre,
            sigma_m: 60.0,
        },
    )
    .unwrap();
    let e = f.estimate();
    assert!((e.mean_m - centre).norm() < 1.0, "{:?}", e.mean_m);
    assert_eq!(g.cell_of(e.mode_m), g.cell_of(centre));
    // Mass within 100 m of the centre of a 60 m Gaussian: 1 − exp(−r²/2σ²) ≈ 0.75.
    let m = f.mass_within(centre, 100.0);
    assert!(
        (m - (1.0 - (-(100.0f64 * 100.0) / (2.0 * 3600.0)).exp())).abs() < 0.03,
        "{m}"
    );

    // Uniform: mass within r is the share of cells whose centre is within r.
    let u = HistogramFilter::new(g, HistogramOptions::default(), Prior::Uniform).unwrap();
    let q = PointM::new(500.0, 400.0);
    let inside = (0..g.len())
        .filter(|&i| (g.centre(i / g.cols, i % g.cols) - q).norm() <= 100.0)
        .count();
    let expect = inside as f64 / g.len() as f64;
    let got = u.mass_within(q, 100.0);
    assert!(
        (got - expect).abs() < 1e-9,
        "{got} vs {expect} ({inside} cells)"
    );
    // Near a corner the disc is clipped by the grid.
    let corner = PointM::new(0.0, 0.0);
    let inside = (0..g.len())
        .filter(|&i| (g.centre(i / g.cols, i % g.cols) - corner).norm() <= 100.0)
        .count();
    assert!((u.mass_within(corner, 100.0) - inside as f64 / g.len() as f64).abs() < 1e-9);
}

#[test]
fn the_same_steps_give_the_same_bits_on_any_number_of_threads() {
    // A grid with more rows than chunks, an uneven likelihood and blurred, shifted moves:
    // every parallel reduction is exercised.
    let g = grid(97, 301, 20.0);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut f =
                HistogramFilter::new(g, HistogramOptions::default(), Prior::Uniform).unwrap();
            let mut out = Vec::new();
            for step in 0..6 {
                let ll: Vec<f32> = (0..g.len())
                    .map(|i| ((i * 7919 + step * 104_729) % 1000) as f32 / 250.0 - 2.0)
                    .collect();
                f.update(&ll).unwrap();
                f.predict(loci_core::VectorM::new(37.3, -11.9)).unwrap();
                let e = f.estimate();
                out.push((
                    e.mean_m.x.to_bits(),
                    e.mean_m.y.to_bits(),
                    f.mass_within(e.mean_m, 100.0).to_bits(),
                ));
            }
            let belief: Vec<u32> = (0..g.len())
                .map(|i| f.log_probability(i).to_bits())
                .collect();
            (out, belief)
        })
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(5));
}

#[test]
fn the_estimate_from_the_update_s_row_moments_equals_a_fresh_pass_and_the_cell_sums() {
    // 37 × 23 cells (rows not a multiple of the chunking), a peaked random likelihood.
    let g = grid(37, 23, 20.0);
    let mut f = HistogramFilter::new(g, HistogramOptions::default(), Prior::Uniform).unwrap();
    let mut state = 12345u32;
    let mut rnd = || {
        state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (state >> 8) as f32 / (1u32 << 24) as f32
    };
    for step in 0..6 {
        let ll: Vec<f32> = (0..g.len())
            .map(|i| {
                let (r, c) = ((i / g.cols) as f32, (i % g.cols) as f32);
                // Gentle at first, then steep enough that most rows lie more than 87 nats
                // below the peak (whole rows underflow: `moments`).
                let k = if step < 3 { 1.0 / 30.0 } else { 2.0 };
                -((r - 9.0).powi(2) + (c - 20.0).powi(2)) * k - 3.0 * rnd()
            })
            .collect();
        f.update(&ll).unwrap();
        assert!(f.stats_valid);
        if step >= 3 {
            let under = f
                .row_stats
                .iter()
                .filter(|r| r.max - f.stats_shift < -87.33)
                .count();
            assert!(under >= g.rows / 3, "step {step}: {under} rows underflow");
        }
        let kept = f.estimate();
        // The same belief restored into a fresh filter: its estimate is computed by a pass
        // over the rows, and must be the same bits.
        let mut g2 = HistogramFilter::new(g, HistogramOptions::default(), Prior::Uniform).unwrap();
        g2.restore_state(&f.save_state().unwrap()).unwrap();
        assert!(!g2.stats_valid);
        assert_eq!(g2.estimate(), kept, "step {step}");
        // Against the definition, cell by cell in f64.
        let (mx, my, _, _) = moments(&f);
        let want_x = (mx + 0.5) * g.cell_size_m;
        let want_y = (my + 0.5) * g.cell_size_m;
        assert!(
            (kept.mean_m.x - want_x).abs() < 1e-3,
            "{} vs {want_x}",
            kept.mean_m.x
        );
        assert!(
            (kept.mean_m.y - want_y).abs() < 1e-3,
            "{} vs {want_y}",
            kept.mean_m.y
        );
        let best = (0..g.len())
            .max_by(|&a, &b| {
                f.log_probability(a)
                    .total_cmp(&f.log_probability(b))
                    .then(b.cmp(&a))
            })
            .unwrap();
        assert_eq!(kept.mode_m, g.centre(best / g.cols, best % g.cols));
        f.predict(loci_core::VectorM::new(13.0, -7.0)).unwrap();
        assert!(!f.stats_valid);
    }
}

#[test]
fn the_one_pass_motion_step_is_the_bits_of_two_passes() {
    // Grids whose chunks allow halos of 1, 3 and 4 rows (the last chunk short in the last);
    // small grids (fewer than 4 rows per chunk) always take two passes.
    assert_eq!(fused_halo(3), 0);
    let mut blurred = 0;
    for (cols, rows) in [(37, 520), (9, 1600), (6, 2050)] {
        let g = grid(cols, rows, 20.0);
        let halo = fused_halo(rows.div_ceil(ROW_CHUNKS));
        assert!(halo >= 1);
        for (shift, sigma) in [
            ((0.5, -0.5), None),
            ((3.2, 1.7), Some(0.2)),
            ((-12.0, 4.4), None),
            ((0.0, 0.0), Some(0.2)),
        ] {
            let mut f =
                HistogramFilter::new(g, HistogramOptions::default(), Prior::Uniform).unwrap();
            let ll: Vec<f32> = (0..g.len())
                .map(|i| -(((i * 7919) % 1013) as f32) / 40.0)
                .collect();
            f.update(&ll).unwrap();
            let mut two =
                HistogramFilter::new(g, HistogramOptions::default(), Prior::Uniform).unwrap();
            two.restore_state(&f.save_state().unwrap()).unwrap();
            let (mut kx, mut ky) = (Vec::new(), Vec::new());
            let fx = build_kernel(&mut kx, shift.0, sigma);
            let fy = build_kernel(&mut ky, shift.1, sigma);
            if ky.len() - 1 > halo {
                continue;
            }
            blurred += usize::from(sigma.is_some());
            let (kx, ky) = (
                Kernel {
                    weights: &kx,
                    first: fx,
                },
                Kernel {
                    weights: &ky,
                    first: fy,
                },
            );
            let a = f.motion_one_pass(&kx, &ky);
            let b = two.motion_two_passes(&kx, &ky);
            assert_eq!(
                (a.0.to_bits(), a.1.to_bits()),
                (b.0.to_bits(), b.1.to_bits())
            );
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&f.b),
                bits(&two.b),
                "{cols}×{rows} {shift:?} {sigma:?}"
            );
        }
    }
    // The blurred kernels (4 taps) ran on the grids whose halo holds them.
    assert_eq!(blurred, 4);
}
