//! `loci bench filter`: one histogram-filter step at a given grid size.

use super::median;
use crate::{Result, bail};
use clap::Args;
use loci_core::{CellGrid, Filter, PointM, VectorM};
use loci_filter_histogram::{HistogramFilter, HistogramOptions, Prior};
use serde::Serialize;
use std::time::Instant;

/// `loci bench filter`: the grid and repeats of one histogram-filter step.
#[derive(Args)]
pub struct FilterBenchArgs {
    /// Number of cells (a square-ish grid of 20 m cells; 1,570,000 ≈ 628 km²). (1–100,000,000)
    #[arg(long, default_value_t = 1_570_000, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100000000))]
    pub cells: usize,
    /// Timed steps (after 3 warm-up steps). (1–100,000)
    #[arg(long, default_value_t = 30, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100000))]
    pub repeats: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct FilterBench {
    cells: usize,
    cols: usize,
    rows: usize,
    cell_size_m: f64,
    threads: usize,
    repeats: usize,
    ms_per_step: f64,
    min_ms_per_step: f64,
    max_ms_per_step: f64,
    predict_ms: f64,
    update_ms: f64,
    mass_ms: f64,
    /// Mean and mode estimate (not part of the step; the run loop records it every step).
    estimate_ms: f64,
    cells_per_second: f64,
}

pub fn run(args: &FilterBenchArgs) -> Result<()> {
    if args.cells < 4 || args.repeats == 0 {
        bail!("--cells must be >= 4 and --repeats >= 1");
    }
    let cell_size_m = 20.0;
    let cols = (args.cells as f64).sqrt().round() as usize;
    let rows = args.cells.div_ceil(cols);
    let grid = CellGrid::new(PointM::new(0.0, 0.0), cell_size_m, cols, rows);
    let mut f = HistogramFilter::new(grid, HistogramOptions::default(), Prior::Uniform)?;
    // A smooth, finite, non-trivial log-likelihood field.
    let ll: Vec<f32> = (0..grid.len())
        .map(|i| {
            let (r, c) = ((i / cols) as f32, (i % cols) as f32);
            -2.0 * (0.5 + 0.5 * (r * 0.013).sin() * (c * 0.017).cos())
        })
        .collect();
    let probe = PointM::new(
        0.5 * cols as f64 * cell_size_m,
        0.5 * rows as f64 * cell_size_m,
    );
    let (mut total, mut pred, mut upd, mut mass, mut est) =
        (vec![], vec![], vec![], vec![], vec![]);
    let mut sink = 0.0;
    for i in 0..(args.repeats + 3) {
        // 0.37 and 0.61 cells, alternating in sign so mass stays on the grid.
        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
        let shift = VectorM::new(s * 0.37 * cell_size_m, s * 0.61 * cell_size_m);
        let t0 = Instant::now();
        f.predict_with_blur(shift, Some(1.0))?;
        let t1 = Instant::now();
        f.update(&ll)?;
        let t2 = Instant::now();
        sink += f.mass_within(probe, 100.0);
        let t3 = Instant::now();
        sink += f.estimate().mean_m.x;
        let t4 = Instant::now();
        if i >= 3 {
            let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
            total.push(ms(t0, t3));
            pred.push(ms(t0, t1));
            upd.push(ms(t1, t2));
            mass.push(ms(t2, t3));
            est.push(ms(t3, t4));
        }
    }
    std::hint::black_box(sink);
    let min = total.iter().copied().fold(f64::INFINITY, f64::min);
    let max = total.iter().copied().fold(0.0, f64::max);
    let med = median(&mut total);
    let b = FilterBench {
        cells: grid.len(),
        cols,
        rows,
        cell_size_m,
        threads: rayon::current_num_threads(),
        repeats: args.repeats,
        ms_per_step: med,
        min_ms_per_step: min,
        max_ms_per_step: max,
        predict_ms: median(&mut pred),
        update_ms: median(&mut upd),
        mass_ms: median(&mut mass),
        estimate_ms: median(&mut est),
        cells_per_second: grid.len() as f64 / (med / 1e3),
    };
    if args.json {
        println!("{}", serde_json::to_string(&b)?);
    } else {
        println!(
            "{} cells ({} × {}), {} threads: {:.2} ms per step (median of {}; min {:.2}, max {:.2}) = {:.0} Mcells/s\n  predict {:.2} ms, update {:.2} ms, mass within 100 m {:.3} ms; estimate (outside the step) {:.2} ms",
            b.cells,
            cols,
            rows,
            b.threads,
            b.ms_per_step,
            b.repeats,
            min,
            max,
            b.cells_per_second / 1e6,
            b.predict_ms,
            b.update_ms,
            b.mass_ms,
            b.estimate_ms
        );
    }
    Ok(())
}
