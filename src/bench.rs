//! `loci bench filter`: one histogram-filter step at a given grid size.

use anyhow::{Result, bail};
use clap::{Args, Subcommand};
use loci_core::{CellGrid, Filter, PointM, VectorM};
use loci_filter_histogram::{HistogramFilter, HistogramOptions, Prior};
use serde::Serialize;
use std::time::Instant;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Time one filter step: a non-integer shift in both axes, a Gaussian blur of σ = 1
    /// cell, adding a per-cell log-likelihood, log-sum-exp normalisation, and the mass
    /// within 100 m of a point.
    Filter(FilterBenchArgs),
    /// Time the MSM expert's patch scoring for one panorama from a given score matrix:
    /// uniqueness counts over the whole map, the sparse Hungarian step, aggregation and
    /// eq. 5 over all patches.
    Patches(PatchBenchArgs),
    /// Time the learned matcher: K annotations scored against B unique map bundles (tag
    /// sets drawn from the bundled Helsinki map, names varied to make B distinct bundles),
    /// cross features included; the one-time map-side preparation is reported separately.
    Matcher(MatcherBenchArgs),
    /// Time the extraction input: decoding a panorama, rendering the four pinhole views and
    /// encoding them as JPEG (what `loci extract` does per panorama before its request).
    Views(ViewsBenchArgs),
}

#[derive(Args)]
pub struct ViewsBenchArgs {
    /// The equirectangular panorama (JPEG or PNG, 2:1).
    #[arg(long, default_value = "data/city-panorama.png")]
    pub panorama: std::path::PathBuf,
    /// Side of each view, px.
    #[arg(long, default_value_t = loci_extractor_vlm::pinhole::DEFAULT_VIEW_PX)]
    pub view_px: u32,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(serde::Serialize)]
struct ViewsBench {
    panorama: String,
    panorama_px: [u32; 2],
    view_px: u32,
    decode_ms: f64,
    render_four_views_ms: f64,
    jpeg_encode_ms: f64,
    jpeg_bytes: usize,
}

fn views_bench(a: &ViewsBenchArgs) -> Result<()> {
    use loci_extractor_vlm::extract::{ViewOptions, encode_views};
    use loci_extractor_vlm::pinhole::Panorama;
    if a.repeats == 0 {
        bail!("--repeats must be >= 1");
    }
    let (mut decode, mut render, mut total, mut bytes) = (vec![], vec![], vec![], 0);
    let mut size = [0, 0];
    for _ in 0..a.repeats {
        let t = std::time::Instant::now();
        let pano = Panorama::open(&a.panorama)?;
        decode.push(t.elapsed().as_secs_f64() * 1e3);
        size = [pano.image().width(), pano.image().height()];
        let t = std::time::Instant::now();
        let views = pano.four_views(a.view_px)?;
        render.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(&views);
        let t = std::time::Instant::now();
        let enc = encode_views(
            &pano,
            &ViewOptions {
                side_px: Some(a.view_px),
                ..ViewOptions::default()
            },
        )?;
        total.push(t.elapsed().as_secs_f64() * 1e3);
        bytes = enc.iter().map(|e| e.bytes.len()).sum();
    }
    let (d, r, t) = (median(&mut decode), median(&mut render), median(&mut total));
    let b = ViewsBench {
        panorama: a.panorama.display().to_string(),
        panorama_px: size,
        view_px: a.view_px,
        decode_ms: d,
        render_four_views_ms: r,
        jpeg_encode_ms: (t - r).max(0.0),
        jpeg_bytes: bytes,
    };
    if a.json {
        println!("{}", serde_json::to_string(&b)?);
    } else {
        println!(
            "{} ({}×{} px) → 4 views of {} px: decode {d:.1} ms, render {r:.1} ms, JPEG {:.1} ms ({} KB for the four)",
            b.panorama,
            size[0],
            size[1],
            a.view_px,
            b.jpeg_encode_ms,
            bytes / 1024
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct MatcherBenchArgs {
    /// Unique map bundles.
    #[arg(long, default_value_t = 28_582)]
    pub bundles: usize,
    /// Annotations per panorama.
    #[arg(long, default_value_t = 5)]
    pub annotations: usize,
    /// Trained model (default: the shipped model; random weights of the same architecture,
    /// hashed-256, only when it is missing).
    #[arg(long)]
    pub model: Option<std::path::PathBuf>,
    /// Map whose bundles seed the tag sets.
    #[arg(long, default_value = "data/helsinki.osm.pbf")]
    pub pbf: std::path::PathBuf,
    /// Timed panoramas.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Matching threshold: scores at or above it are exact, pairs provably below it are
    /// skipped (the MSM expert's default, 0.8); 0 scores every pair exactly.
    #[arg(long, default_value_t = loci_expert_msm::DEFAULT_THRESHOLD)]
    pub threshold: f32,
    /// Rank of the map descriptors' PCA split used by the pruning bound.
    #[arg(long, default_value_t = loci_matcher_learned::fast::DEFAULT_RANK)]
    pub rank: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct MatcherBench {
    rank: usize,
    threshold: f32,
    /// Share of pairs evaluated exactly (the rest provably scored below the threshold).
    exact_fraction: f64,
    /// Share of pairs scoring at or above the threshold (the floor of `exact_fraction`).
    above_threshold_fraction: f64,
    /// Medians of the three stages, ms: annotations (descriptors, sparse cross features),
    /// the bound over every pair, the exact pass over the survivors.
    annotations_ms: f64,
    bound_ms: f64,
    exact_ms: f64,
    bundles: usize,
    annotations: usize,
    model: String,
    prepare_ms: f64,
    ms_per_panorama: f64,
    min_ms: f64,
    max_ms: f64,
}

fn matcher_bench(args: &MatcherBenchArgs) -> Result<()> {
    use loci_core::{Matcher, TagBundle};
    use loci_matcher_learned::encoder::{HashedNgramEncoder, ValueEncoder};
    use loci_matcher_learned::model::{Classifier, Dims, init_vars};
    use loci_matcher_learned::saved::{EncoderInfo, LearnedMatcher, LoadedModel, ModelHeader};
    use rand::{Rng, SeedableRng};
    use std::sync::Arc;
    if args.bundles == 0 || args.annotations == 0 || args.repeats == 0 {
        bail!("--bundles, --annotations and --repeats must be >= 1");
    }
    let (map, _) = loci_osm::build_map(&args.pbf, &Default::default())?;
    let base = map.bundles();
    // B distinct bundles: the map's own, then copies whose name (or an added name) carries a
    // number.
    let bundles: Vec<TagBundle> = (0..args.bundles)
        .map(|i| {
            let b = &base[i % base.len()];
            if i < base.len() {
                return b.clone();
            }
            let name = format!("{} {}", b.get("name").unwrap_or("Kohde"), i / base.len());
            TagBundle::pruned(
                b.iter()
                    .filter(|(k, _)| *k != "name")
                    .map(|(k, v)| (k.to_owned(), v.to_owned()))
                    .chain(std::iter::once(("name".to_owned(), name))),
            )
        })
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let model = args.model.clone().or_else(crate::encoders::default_model);
    let (matcher, label) = match &model {
        Some(m) => (
            crate::encoders::load_matcher(m, None)?,
            m.display().to_string(),
        ),
        None => {
            let enc: Arc<dyn ValueEncoder> = Arc::new(HashedNgramEncoder::new(256));
            let dims = Dims::paper(256);
            let varmap = candle_nn::VarMap::new();
            init_vars(&varmap, &dims, &mut rng, &candle_core::Device::Cpu)?;
            let model = Classifier::new(&varmap, dims, &candle_core::Device::Cpu)?;
            let header = ModelHeader {
                format: loci_matcher_learned::saved::MODEL_FORMAT.into(),
                version: loci_matcher_learned::saved::MODEL_VERSION,
                vocabulary: loci_core::VOCABULARY
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
                dims,
                parameters: dims.parameters(),
                encoder: EncoderInfo {
                    id: enc.id().to_owned(),
                    dim: enc.dim(),
                },
                training: Default::default(),
                epochs: Vec::new(),
                best_epoch: 0,
                data: "random weights (benchmark)".into(),
            };
            let loaded = LoadedModel {
                header,
                model,
                varmap,
            };
            (
                LearnedMatcher::new(loaded, enc)?,
                "random weights, hashed-ngrams-v1-256".into(),
            )
        }
    };
    let matcher = matcher.with_rank(args.rank);
    let mut out = vec![0.0f32; args.annotations * bundles.len()];
    let pick = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<TagBundle> {
        (0..args.annotations)
            .map(|_| bundles[rng.random_range(0..bundles.len())].clone())
            .collect()
    };
    // The first call prepares the map side (and scores); later calls reuse it.
    let first = pick(&mut rng);
    let t0 = Instant::now();
    matcher.score_at_least(&first, &bundles, args.threshold, &mut out)?;
    let first_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut times = Vec::new();
    let (mut exact, mut pairs, mut above) = (0usize, 0usize, 0usize);
    let (mut t_ann, mut t_bound, mut t_exact) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..args.repeats {
        let anns = pick(&mut rng);
        let t = Instant::now();
        matcher.score_at_least(&anns, &bundles, args.threshold, &mut out)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        let st = matcher.last_stats();
        exact += st.exact;
        pairs += st.pairs;
        above += out.iter().filter(|&&x| x >= args.threshold).count();
        t_ann.push(st.annotations_ms);
        t_bound.push(st.bound_ms);
        t_exact.push(st.exact_ms);
    }
    std::hint::black_box(&out);
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    let max = times.iter().copied().fold(0.0, f64::max);
    let per_call = median(&mut times);
    let b = MatcherBench {
        rank: args.rank,
        threshold: args.threshold,
        exact_fraction: exact as f64 / pairs.max(1) as f64,
        above_threshold_fraction: above as f64 / pairs.max(1) as f64,
        annotations_ms: median(&mut t_ann),
        bound_ms: median(&mut t_bound),
        exact_ms: median(&mut t_exact),
        bundles: bundles.len(),
        annotations: args.annotations,
        model: label,
        prepare_ms: (first_ms - per_call).max(0.0),
        ms_per_panorama: per_call,
        min_ms: min,
        max_ms: max,
    };
    if args.json {
        println!("{}", serde_json::to_string(&b)?);
    } else {
        println!(
            "{} bundles, {} annotations ({}): {:.1} ms per panorama (median of {}; min {:.1}, max {:.1}; stages: annotations {:.1}, bound {:.1}, exact {:.1}); {:.2} % of pairs evaluated exactly at threshold {} ({:.2} % at or above it); one-time map preparation ≈ {:.0} ms",
            b.bundles,
            b.annotations,
            b.model,
            b.ms_per_panorama,
            args.repeats,
            min,
            max,
            b.annotations_ms,
            b.bound_ms,
            b.exact_ms,
            100.0 * b.exact_fraction,
            b.threshold,
            100.0 * b.above_threshold_fraction,
            b.prepare_ms
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct PatchBenchArgs {
    /// Map landmarks (each its own tag bundle).
    #[arg(long, default_value_t = 120_000)]
    pub landmarks: usize,
    /// Patches (a square lattice; each landmark lies in 1–8 neighbouring patches).
    #[arg(long, default_value_t = 500_000)]
    pub patches: usize,
    /// Annotations per panorama.
    #[arg(long, default_value_t = 5)]
    pub annotations: usize,
    /// Timed panoramas (after 2 warm-up ones).
    #[arg(long, default_value_t = 20)]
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

fn patch_bench(args: &PatchBenchArgs) -> Result<()> {
    use loci_core::Csr;
    use loci_expert_msm::{
        MsmIndex, MsmOptions, dense_patch_scores, log_likelihood, sparse_patch_scores,
    };
    use rand::{Rng, SeedableRng};
    if args.landmarks == 0 || args.patches == 0 || args.annotations == 0 || args.repeats == 0 {
        bail!("--landmarks, --patches, --annotations and --repeats must be >= 1");
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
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
    let index = MsmIndex::from_parts(
        (0..args.landmarks as u32).collect(),
        args.landmarks,
        Csr::from_lists(by_patch),
        Csr::from_lists(by_landmark),
    );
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
    if args.json {
        println!("{}", serde_json::to_string(&b)?);
    } else {
        println!(
            "{} landmarks, {} patches, {} annotations: {:.3} ms per panorama (median of {}; min {:.3}, max {:.3}); {:.0} patches scored",
            b.landmarks,
            b.patches,
            b.annotations,
            b.ms_per_panorama,
            b.repeats,
            min,
            max,
            b.mean_scored_patches
        );
        if let Some(d) = dense_ms {
            println!("dense reference (every non-empty patch solved): {d:.1} ms");
        }
    }
    Ok(())
}

#[derive(Args)]
pub struct FilterBenchArgs {
    /// Number of cells (a square-ish grid of 20 m cells; 1,570,000 ≈ 628 km²).
    #[arg(long, default_value_t = 1_570_000)]
    pub cells: usize,
    /// Timed steps (after 3 warm-up steps).
    #[arg(long, default_value_t = 30)]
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

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn filter_bench(args: &FilterBenchArgs) -> Result<()> {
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

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Filter(a) => filter_bench(&a),
        BenchCommand::Patches(a) => patch_bench(&a),
        BenchCommand::Matcher(a) => matcher_bench(&a),
        BenchCommand::Views(a) => views_bench(&a),
    }
}
