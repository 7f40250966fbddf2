//! `loci bench matcher`: the learned matcher for one panorama against B map bundles.

use super::median;
use crate::{Result, bail};
use clap::Args;
use serde::Serialize;
use std::time::Instant;

/// `loci bench matcher`: annotations, bundles and repeats of the learned matcher's scoring.
#[derive(Args)]
pub struct MatcherBenchArgs {
    /// Unique map bundles. (1–10,000,000)
    #[arg(long, default_value_t = 28_582, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=10000000))]
    pub bundles: usize,
    /// Annotations per panorama. (1–1,000)
    #[arg(long, default_value_t = 5, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1000))]
    pub annotations: usize,
    /// Trained model (default: the shipped model; random weights of the same architecture,
    /// hashed-256, only when it is missing).
    #[arg(long)]
    pub model: Option<std::path::PathBuf>,
    /// Map whose bundles seed the tag sets.
    #[arg(long, default_value = "data/helsinki.osm.pbf")]
    pub pbf: std::path::PathBuf,
    /// Timed panoramas. (1–100,000)
    #[arg(long, default_value_t = 5, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100000))]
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

pub fn run(args: &MatcherBenchArgs) -> Result<()> {
    use loci_core::{Matcher, TagBundle};
    use rand::{Rng, SeedableRng};
    if args.bundles == 0 || args.annotations == 0 || args.repeats == 0 {
        bail!("--bundles, --annotations and --repeats must be >= 1");
    }
    let pbf = loci_core::install::data_file(&args.pbf);
    let (map, _) = loci_osm::build_map(&pbf, &Default::default())?;
    if map.bundles().is_empty() {
        bail!(
            "{}: the map has no tag bundles to score",
            args.pbf.display()
        );
    }
    let bundles = distinct_bundles(map.bundles(), args.bundles);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let model = args
        .model
        .clone()
        .or_else(loci_registry::models::default_model);
    let (matcher, label) = match &model {
        Some(m) => (
            loci_registry::models::load_matcher(m, None)?,
            m.display().to_string(),
        ),
        None => (
            random_matcher(&mut rng)?,
            "random weights, hashed-ngrams-v1-256".into(),
        ),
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
    report(&b, args.repeats, args.json)
}

/// `n` distinct bundles: the map's own, then copies whose name (or an added name) carries a
/// number.
fn distinct_bundles(base: &[loci_core::TagBundle], n: usize) -> Vec<loci_core::TagBundle> {
    use loci_core::TagBundle;
    (0..n)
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
        .collect()
}

/// A learned matcher with random weights and the hashed n-gram encoder (no model file).
fn random_matcher(
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Result<loci_matcher_learned::saved::LearnedMatcher> {
    use loci_matcher_learned::encoder::{HashedNgramEncoder, ValueEncoder};
    use loci_matcher_learned::model::{Classifier, Dims, init_vars};
    use loci_matcher_learned::saved::{EncoderInfo, LearnedMatcher, LoadedModel, ModelHeader};
    use std::sync::Arc;
    let enc: Arc<dyn ValueEncoder> = Arc::new(HashedNgramEncoder::new(256));
    let dims = Dims::paper(256);
    let varmap = candle_nn::VarMap::new();
    init_vars(&varmap, &dims, rng, &candle_core::Device::Cpu)?;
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
        trained_on_maps: Vec::new(),
    };
    let loaded = LoadedModel {
        header,
        model,
        varmap,
    };
    Ok(LearnedMatcher::new(loaded, enc)?)
}

/// Prints `b`: one JSON object, or one line.
fn report(b: &MatcherBench, repeats: usize, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(b)?);
    } else {
        println!(
            "{} bundles, {} annotations ({}): {:.1} ms per panorama (median of {}; min {:.1}, max {:.1}; stages: annotations {:.1}, bound {:.1}, exact {:.1}); {:.2} % of pairs evaluated exactly at threshold {} ({:.2} % at or above it); one-time map preparation ≈ {:.0} ms",
            b.bundles,
            b.annotations,
            b.model,
            b.ms_per_panorama,
            repeats,
            b.min_ms,
            b.max_ms,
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
