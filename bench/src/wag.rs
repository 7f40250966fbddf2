//! `loci bench wag`: the WAG expert's per-panorama work at a given size — cosine similarities
//! of one panorama embedding against every patch embedding, then eq. 6 — on seeded random
//! unit embeddings (the encoder is not part of it).

use super::median;
use crate::{Result, bail};
use clap::Args;
use loci_expert_wag::{
    DEFAULT_SIGMA_WAG, Embeddings, PatchMatrix, Storage, log_likelihood_in_place,
};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::time::Instant;

/// `loci bench wag`: patches, dimension and repeats of the image expert.
#[derive(Args)]
pub struct WagBenchArgs {
    /// Number of patches (494,209: Veluwe, the paper's largest environment).
    #[arg(long, default_value_t = 494_209)]
    pub patches: usize,
    /// Embedding dimension (384: a ViT-S/14 token).
    #[arg(long, default_value_t = 384)]
    pub dim: usize,
    /// Timed panoramas (after 2 warm-up ones).
    #[arg(long, default_value_t = 20)]
    pub repeats: usize,
    /// Patch storage: `int8` (the expert's choice at this size), `int4`, `f32` or `auto`.
    #[arg(long, default_value = "int8")]
    pub storage: String,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct WagBench {
    patches: usize,
    dim: usize,
    threads: usize,
    storage: &'static str,
    embeddings_mb: f64,
    ms_per_panorama: f64,
    similarities_ms: f64,
    likelihood_ms: f64,
    gb_per_second: f64,
}

pub fn run(a: &WagBenchArgs) -> Result<()> {
    if a.patches == 0 || a.dim == 0 || a.repeats == 0 {
        bail!("--patches, --dim and --repeats must be >= 1");
    }
    let values = a
        .patches
        .checked_mul(a.dim)
        .filter(|&v| v <= 4_000_000_000)
        .ok_or_else(|| crate::invalid("--patches × --dim is too large".to_owned()))?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let data: Vec<f32> = (0..values).map(|_| rng.random_range(-1.0..1.0)).collect();
    let storage = Storage::parse(&a.storage).map_err(|e| crate::invalid(e.to_string()))?;
    let e = PatchMatrix::new(
        Embeddings::new(a.patches, a.dim, data).map_err(|e| crate::invalid(e.to_string()))?,
        storage,
    );
    let queries: Vec<Vec<f32>> = (0..a.repeats + 2)
        .map(|_| {
            let q: Vec<f32> = (0..a.dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let n = q.iter().map(|v| v * v).sum::<f32>().sqrt();
            q.iter().map(|v| v / n).collect()
        })
        .collect();
    let mut out = vec![0.0f32; a.patches];
    let (mut total, mut sim, mut ll) = (Vec::new(), Vec::new(), Vec::new());
    let mut sink = 0.0f32;
    for (i, q) in queries.iter().enumerate() {
        let t0 = Instant::now();
        e.similarities(q, &mut out)
            .map_err(|e| crate::invalid(e.to_string()))?;
        let t1 = Instant::now();
        log_likelihood_in_place(&mut out, DEFAULT_SIGMA_WAG);
        let t2 = Instant::now();
        sink += out[i % out.len()];
        if i >= 2 {
            total.push((t2 - t0).as_secs_f64() * 1e3);
            sim.push((t1 - t0).as_secs_f64() * 1e3);
            ll.push((t2 - t1).as_secs_f64() * 1e3);
        }
    }
    let ms = median(&mut total);
    let mb = e.bytes() as f64 / 1e6;
    let r = WagBench {
        patches: a.patches,
        dim: a.dim,
        threads: rayon::current_num_threads(),
        storage: e.storage_name(),
        embeddings_mb: mb,
        ms_per_panorama: ms,
        similarities_ms: median(&mut sim),
        likelihood_ms: median(&mut ll),
        gb_per_second: mb / 1e3 / (median(&mut sim) / 1e3),
    };
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "wag: {} patches × {} ({:.0} MB {}, {} threads): {:.2} ms per panorama (similarities {:.2} ms at {:.1} GB/s, eq. 6 {:.2} ms) [{sink:.1}]",
            r.patches,
            r.dim,
            r.embeddings_mb,
            r.storage,
            r.threads,
            r.ms_per_panorama,
            r.similarities_ms,
            r.gb_per_second,
            r.likelihood_ms
        );
    }
    Ok(())
}
