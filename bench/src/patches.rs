//! `loci bench patches`: the MSM expert's patch scoring for one panorama.

use super::median;
use crate::{Result, bail};
use clap::Args;
use serde::Serialize;
use std::time::Instant;

/// `loci bench patches`: the score matrix and repeats of the MSM patch scoring.
#[derive(Args)]
pub struct PatchBenchArgs {
    /// Map landmarks (each its own tag bundle). (1–20,000,000)
    #[arg(long, default_value_t = 120_000, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=20000000))]
    pub landmarks: usize,
    /// Patches (a square lattice; each landmark lies in 1–8 neighbouring patches). (1–20,000,000)
    #[arg(long, default_value_t = 500_000, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=20000000))]
    pub patches: usize,
    /// Annotations per panorama. (1–1,000)
    #[arg(long, default_value_t = 5, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1000))]
    pub annotations: usize,
    /// Timed panoramas (after 2 warm-up ones). (1–100,000)
    #[arg(long, default_value_t = 20, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100000))]
    pub repeats: usize,
    /// Also time the dense reference (every non-empty patch solved) once.
    #[arg(long)]
    pub dense: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct PatchBench {
    landmarks: usize,
    patches: usize,
    annotations: usize,
    repeats: usize,
    ms_per_panorama: f64,
    min_ms: f64,
    max_ms: f64,
    mean_scored_patches: f64,
    dense_ms_per_panorama: Option<f64>,
}

pub fn run(args: &PatchBenchArgs) -> Result<()> {
    use loci_expert_msm::{MsmOptions, dense_patch_scores, log_likelihood, sparse_patch_scores};
    use rand::{Rng, SeedableRng};
    if args.landmarks == 0 || args.patches == 0 || args.annotations == 0 || args.repeats == 0 {
        bail!("--landmarks, --patches, --annotations and --repeats must be >= 1");
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let index = synthetic_index(args, &mut rng);
    // Score matrices: low background, a handful (3–10) of landmarks above the threshold per
    // annotation.
    let k = args.annotations;
    let matrices: Vec<Vec<f32>> = (0..8)
        .map(|_| {
            let mut m: Vec<f32> = (0..k * args.landmarks)
                .map(|_| rng.random_range(0.0..0.6))
                .collect();
            for i in 0..k {
                for _ in 0..rng.random_range(3..=10) {
                    let j = rng.random_range(0..args.landmarks);
                    m[i * args.landmarks + j] = rng.random_range(0.8..1.0);
                }
            }
            m
        })
        .collect();
    let opts = MsmOptions::default();
    let mut ll = vec![0.0f32; args.patches];
    let mut times = Vec::new();
    let mut scored = 0usize;
    for i in 0..args.repeats + 2 {
        let m = &matrices[i % matrices.len()];
        let t0 = Instant::now();
        let s = sparse_patch_scores(&index, m, k, &opts);
        log_likelihood(&s, opts.sigma_l, &mut ll);
        let dt = t0.elapsed().as_secs_f64() * 1e3;
        if i >= 2 {
            times.push(dt);
            scored += s.scores.len();
        }
    }
    let dense_ms = args.dense.then(|| {
        let t0 = Instant::now();
        let s = dense_patch_scores(&index, &matrices[0], k, &opts);
        log_likelihood(&s, opts.sigma_l, &mut ll);
        t0.elapsed().as_secs_f64() * 1e3
    });
    std::hint::black_box(&ll);
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    let max = times.iter().copied().fold(0.0, f64::max);
    let b = PatchBench {
        landmarks: args.landmarks,
        patches: args.patches,
        annotations: k,
        repeats: args.repeats,
        ms_per_panorama: median(&mut times),
        min_ms: min,
        max_ms: max,
        mean_scored_patches: scored as f64 / args.repeats as f64,
        dense_ms_per_panorama: dense_ms,
    };
    report(&b, args.json)
}

/// A synthetic map structure: each landmark in a random home patch and up to 7 of its
/// neighbours on a square lattice of `--patches`.
fn synthetic_index(
    args: &PatchBenchArgs,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> loci_expert_msm::MsmIndex {
    use loci_core::Csr;
    use rand::Rng;
    let side = (args.patches as f64).sqrt().ceil() as usize;
    let mut by_landmark: Vec<Vec<u32>> = Vec::with_capacity(args.landmarks);
    for _ in 0..args.landmarks {
        let home = rng.random_range(0..args.patches);
        let (r, c) = ((home / side) as i64, (home % side) as i64);
        let mut ps = vec![home as u32];
        let n = rng.random_range(1..=8usize);
        let mut ring: Vec<u32> = (-1..=1i64)
            .flat_map(|dr| (-1..=1i64).map(move |dc| (dr, dc)))
            .filter(|&(dr, dc)| (dr, dc) != (0, 0))
            .filter_map(|(dr, dc)| {
                let (rr, cc) = (r + dr, c + dc);
                let i = rr * side as i64 + cc;
                (rr >= 0 && cc >= 0 && cc < side as i64 && i < args.patches as i64)
                    .then_some(i as u32)
            })
            .collect();
        for k in 0..(n - 1).min(ring.len()) {
            let j = rng.random_range(k..ring.len());
            ring.swap(k, j);
            ps.push(ring[k]);
        }
        ps.sort_unstable();
        by_landmark.push(ps);
    }
    let mut by_patch = vec![Vec::new(); args.patches];
    for (l, ps) in by_landmark.iter().enumerate() {
        for &p in ps {
            by_patch[p as usize].push(l as u32);
        }
    }
    loci_expert_msm::MsmIndex::from_parts(
        (0..args.landmarks as u32).collect(),
        args.landmarks,
        Csr::from_lists(by_patch),
        Csr::from_lists(by_landmark),
    )
}

/// Prints `b`: one JSON object, or a line (and the dense reference when measured).
fn report(b: &PatchBench, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(b)?);
    } else {
        println!(
            "{} landmarks, {} patches, {} annotations: {:.3} ms per panorama (median of {}; min {:.3}, max {:.3}); {:.0} patches scored",
            b.landmarks,
            b.patches,
            b.annotations,
            b.ms_per_panorama,
            b.repeats,
            b.min_ms,
            b.max_ms,
            b.mean_scored_patches
        );
        if let Some(d) = b.dense_ms_per_panorama {
            println!("dense reference (every non-empty patch solved): {d:.1} ms");
        }
    }
    Ok(())
}
