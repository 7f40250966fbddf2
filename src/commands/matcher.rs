//! `loci matcher pairs|train|eval`: the learned correspondence classifier.

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use loci_core::pairs::{
    PAIRS_SOURCE_FORMAT, PairsSource, read_pairs_source, source_file_for, write_pairs_source,
};
use loci_extractor_sim::pairs::{GenOptions, generate_pairs, split_west_east};
use loci_matcher_learned::encoder::{CachedEncoder, FileEncoder, HashedNgramEncoder, ValueEncoder};
use loci_matcher_learned::metrics::{prf_at, roc_auc};
use loci_matcher_learned::model::{Dims, ValueTable};
use loci_matcher_learned::pairs::{BadLines, PairRecord, read_pairs, write_pairs};
use loci_matcher_learned::saved;
use loci_matcher_learned::train::{TrainConfig, encode_pairs, predict, train};
use loci_registry::setup::load_map;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Subcommand)]
pub enum MatcherCommand {
    /// Generate correspondence pairs from a map with the simulator's noise model.
    Pairs(PairsArgs),
    /// Train the classifier on CPU.
    Train(TrainArgs),
    /// Evaluate a trained classifier: ROC-AUC and precision/recall/F1 at 0.5 and 0.8.
    Eval(EvalArgs),
}

#[derive(Args)]
pub struct PairsArgs {
    /// Map file.
    #[arg(long)]
    pub map: PathBuf,
    /// Training pairs (JSONL), from the western part of the map.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Validation pairs (JSONL) from the eastern part: a spatially disjoint split.
    #[arg(long)]
    pub val_output: Option<PathBuf>,
    /// Share of the map's width (east side) used for validation.
    #[arg(long, default_value_t = 0.3)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub val_east_fraction: f64,
    /// Positives to generate for training (validation gets a proportional number).
    #[arg(long, default_value_t = 20_000)]
    pub positives: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// How the simulated observations describe their landmarks (a preset of the VLM
    /// simulator; docs/fidelity.md row 24). Default terse: the shipped model's training style,
    /// so that the simulator's default (verbose) stays held out from training.
    #[arg(long, default_value = TRAINING_STYLE)]
    pub style: String,
}

/// The description style the shipped model is trained on (`loci matcher pairs`' default);
/// the simulator's default style is another one, held out.
pub const TRAINING_STYLE: &str = "terse";

fn sim_options(style: &str) -> Result<loci_extractor_sim::SimOptions> {
    Ok(loci_extractor_sim::SimOptions {
        style: loci_extractor_sim::DescribeStyle::by_name(style)
            .map_err(|m| anyhow::anyhow!("--style: {m}"))?,
        ..Default::default()
    })
}

/// Which value encoder to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum EncoderKind {
    /// Hashed character n-grams: model-free and deterministic.
    Hashed,
    /// Precomputed embeddings from `--embeddings FILE` (falls back to nothing: unknown
    /// values are an error).
    File,
    /// all-MiniLM-L6-v2 (int8 ONNX through ONNX Runtime, 384 wide); its files are fetched
    /// into `models/` by `models/fetch.sh` when missing.
    Minilm,
}

#[derive(Args, Clone)]
pub struct EncoderArgs {
    /// Value encoder.
    #[arg(long, value_enum, default_value_t = EncoderKind::Hashed)]
    pub encoder: EncoderKind,
    /// Width of the hashed encoder.
    #[arg(long, default_value_t = 256)]
    pub encoder_dim: usize,
    /// Embedding file (`{"value": …, "embedding": […]}` lines) for `--encoder file`.
    #[arg(long)]
    pub embeddings: Option<PathBuf>,
}

impl EncoderArgs {
    pub fn build(&self) -> Result<Arc<dyn ValueEncoder>> {
        Ok(match self.encoder {
            EncoderKind::Hashed => Arc::new(HashedNgramEncoder::new(self.encoder_dim)),
            EncoderKind::File => {
                let Some(f) = &self.embeddings else {
                    bail!("--encoder file needs --embeddings FILE");
                };
                Arc::new(FileEncoder::read(f, None)?)
            }
            EncoderKind::Minilm => loci_registry::models::minilm()?,
        })
    }
}

#[derive(Args)]
pub struct TrainArgs {
    /// Training pairs (JSONL).
    #[arg(long)]
    pub train: PathBuf,
    /// Validation pairs (JSONL); the best epoch by validation ROC-AUC is kept.
    #[arg(long)]
    pub val: Option<PathBuf>,
    /// Output weights (`.safetensors`; the header goes beside it as `.json`).
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub encoder: EncoderArgs,
    /// Epochs (paper: 20).
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    /// Batch size (paper: 512).
    #[arg(long, default_value_t = 512)]
    pub batch_size: usize,
    /// Peak learning rate (paper: 3e-4).
    #[arg(long, default_value_t = 3e-4)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub lr: f64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Malformed pair lines: fail (default) or skip and report them.
    #[arg(long, value_enum, default_value_t = BadLinesArg::Fail)]
    pub bad_lines: BadLinesArg,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BadLinesArg {
    Fail,
    Skip,
}

#[derive(Args)]
pub struct EvalArgs {
    /// Model weights (`.safetensors` with its `.json` header beside it); default: the
    /// shipped model (`models/loci-matcher-helsinki.safetensors`). Its header names the value
    /// encoder.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Pairs to evaluate (JSONL).
    #[arg(long, conflicts_with = "map")]
    pub pairs: Option<PathBuf>,
    /// Or generate evaluation pairs from this map.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Positives to generate with `--map`.
    #[arg(long, default_value_t = 5000)]
    pub positives: usize,
    /// Seed of generated pairs.
    #[arg(long, default_value_t = 99)]
    pub seed: u64,
    /// Description style of generated pairs (with `--map`): verbose (held out from the
    /// shipped model's training), terse (its training style) or verbatim.
    #[arg(long, default_value = "verbose")]
    pub style: String,
    /// Value embeddings, for a model trained with `--encoder file`.
    #[arg(long)]
    pub embeddings: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write `label,score` rows, in input order.
    #[arg(long)]
    pub dump_scores: Option<PathBuf>,
    /// Malformed pair lines: fail (default) or skip and report them.
    #[arg(long, value_enum, default_value_t = BadLinesArg::Fail)]
    pub bad_lines: BadLinesArg,
}

fn read(path: &Path, bad: BadLinesArg) -> Result<Vec<PairRecord>> {
    let f = read_pairs(
        path,
        match bad {
            BadLinesArg::Fail => BadLines::Fail,
            BadLinesArg::Skip => BadLines::Skip,
        },
    )?;
    for (line, msg) in &f.skipped {
        eprintln!("{}:{line}: skipped: {msg}", path.display());
    }
    if f.pairs.is_empty() {
        bail!("{}: no pairs", path.display());
    }
    Ok(f.pairs)
}

/// The most positives `matcher pairs` writes: with up to two negatives each, ~3 × this many
/// JSONL lines of ~300 bytes (4 GB); the default is 20,000.
const MAX_POSITIVES: usize = 5_000_000;

fn pairs_cmd(a: &PairsArgs) -> Result<()> {
    if a.positives == 0 {
        bail!("--positives must be at least 1 (the number of positive pairs to generate)");
    }
    if a.positives > MAX_POSITIVES {
        bail!(
            "--positives {}: at most {MAX_POSITIVES} (each comes with up to two negatives: about {:.1} GB of pairs JSONL)",
            a.positives,
            a.positives as f64 * 3.0 * 300.0 / 1e9
        );
    }
    loci_core::io::refuse_output_over_inputs(&a.output, &[("--map", &a.map)])?;
    if let Some(v) = &a.val_output {
        loci_core::io::refuse_output_over_inputs(v, &[("--map", &a.map), ("-o", &a.output)])?;
    }
    let map = load_map(&a.map)?;
    let (west, east) = split_west_east(&map.extent_m(), a.val_east_fraction);
    let opts = GenOptions {
        positives: a.positives,
        region: Some(if a.val_output.is_some() {
            west
        } else {
            map.extent_m()
        }),
        seed: a.seed,
        sim: sim_options(&a.style)?,
    };
    let train = generate_pairs(&map, &opts);
    if train.is_empty() {
        bail!(
            "{}: no landmark a VLM would report, so no pairs",
            a.map.display()
        );
    }
    write_pairs(&a.output, &train)?;
    let source = |split: &str| PairsSource {
        format: PAIRS_SOURCE_FORMAT.into(),
        map_source: map.source().to_owned(),
        map_file: a.map.clone(),
        split: split.into(),
    };
    let split = if a.val_output.is_some() {
        "train (west)"
    } else {
        "whole"
    };
    write_pairs_source(&a.output, &source(split))?;
    eprintln!("wrote {} pairs to {}", train.len(), a.output.display());
    if let Some(v) = &a.val_output {
        let share = a.val_east_fraction / (1.0 - a.val_east_fraction).max(1e-9);
        let val = generate_pairs(
            &map,
            &GenOptions {
                positives: ((a.positives as f64) * share).round() as usize,
                region: Some(east),
                seed: a.seed.wrapping_add(1),
                sim: sim_options(&a.style)?,
            },
        );
        write_pairs(v, &val)?;
        write_pairs_source(v, &source("validation (east)"))?;
        eprintln!(
            "wrote {} validation pairs (east {:.0} %) to {}",
            val.len(),
            100.0 * a.val_east_fraction,
            v.display()
        );
    }
    Ok(())
}

fn train_cmd(a: &TrainArgs) -> Result<()> {
    let mut inputs = vec![("--train", a.train.as_path())];
    if let Some(v) = &a.val {
        inputs.push(("--val", v.as_path()));
    }
    loci_core::io::refuse_output_over_inputs(&a.output, &inputs)?;
    if a.epochs == 0 {
        anyhow::bail!("--epochs must be at least 1 (the paper trains 20)");
    }
    if a.batch_size == 0 {
        anyhow::bail!("--batch-size must be at least 1 (pairs per gradient step)");
    }
    let encoder = a.encoder.build()?;
    eprintln!(
        "value encoder: {} ({} dimensions)",
        encoder.id(),
        encoder.dim()
    );
    let cached = CachedEncoder::new(encoder.clone());
    let mut table = ValueTable::new(encoder.dim());
    let tr = read(&a.train, a.bad_lines)?;
    let tr = encode_pairs(&tr, &mut table, &cached)?;
    let va = match &a.val {
        Some(v) => Some(encode_pairs(&read(v, a.bad_lines)?, &mut table, &cached)?),
        None => None,
    };
    let cfg = TrainConfig {
        epochs: a.epochs,
        batch_size: a.batch_size,
        lr: a.lr,
        seed: a.seed,
        ..Default::default()
    };
    let dims = Dims::paper(encoder.dim());
    eprintln!(
        "{} training pairs, {} validation pairs, {} parameters",
        tr.pairs.len(),
        va.as_ref().map_or(0, |v| v.pairs.len()),
        dims.parameters()
    );
    let per_epoch = tr.pairs.len().div_ceil(cfg.batch_size.max(2));
    let bar = loci_run::progress::bar((per_epoch * cfg.epochs) as u64, "training");
    let t0 = std::time::Instant::now();
    let trained = train(
        &tr,
        va.as_ref(),
        &table,
        dims,
        &cfg,
        &|| bar.inc(1),
        &mut |l| {
            let line = format!(
                "epoch {:2}: loss {:.4}  train ROC-AUC {}  val ROC-AUC {}  lr {:.2e}  ({:.1} s)",
                l.epoch,
                l.loss,
                l.train_roc_auc.map_or("-".into(), |v| format!("{v:.4}")),
                l.val_roc_auc.map_or("-".into(), |v| format!("{v:.4}")),
                l.lr,
                l.seconds
            );
            // The per-epoch log goes to stderr whether or not the bar is drawn.
            if bar.is_hidden() {
                eprintln!("{line}");
            } else {
                bar.println(line);
            }
        },
    )?;
    bar.finish_and_clear();
    let data = format!(
        "train {} ({} pairs){}",
        a.train.display(),
        tr.pairs.len(),
        a.val
            .as_ref()
            .map_or(String::new(), |v| format!(", validation {}", v.display()))
    );
    let maps = training_maps(a)?;
    let header = saved::save(&trained, encoder.as_ref(), &cfg, &data, &maps, &a.output)?;
    let best = &header.epochs[header
        .best_epoch
        .saturating_sub(1)
        .min(header.epochs.len().saturating_sub(1))];
    eprintln!(
        "kept epoch {} (train ROC-AUC {}, val ROC-AUC {}); trained in {:.1} s; wrote {} and {}",
        header.best_epoch,
        best.train_roc_auc.map_or("-".into(), |v| format!("{v:.4}")),
        best.val_roc_auc.map_or("-".into(), |v| format!("{v:.4}")),
        t0.elapsed().as_secs_f64(),
        a.output.display(),
        saved::header_path(&a.output).display()
    );
    Ok(())
}

/// The maps the training pairs came from (their `.source.json`), recorded in the model's
/// header.
fn training_maps(a: &TrainArgs) -> Result<Vec<String>> {
    let mut maps: Vec<String> = Vec::new();
    for f in std::iter::once(&a.train).chain(a.val.as_ref()) {
        match read_pairs_source(f)? {
            Some(s) if !maps.contains(&s.map_source) => maps.push(s.map_source),
            Some(_) => {}
            None => eprintln!(
                "note: {} has no {} (pairs not from `loci matcher pairs`): the model will not record its training map",
                f.display(),
                source_file_for(f).display()
            ),
        }
    }
    Ok(maps)
}

#[derive(Serialize)]
struct EvalOut {
    pairs: usize,
    positives: usize,
    roc_auc: Option<f64>,
    /// The hand-written tag-similarity matcher's ROC-AUC on the same pairs (the baseline).
    tag_similarity_roc_auc: Option<f64>,
    precision_at_0_5: f64,
    recall_at_0_5: f64,
    f1_at_0_5: f64,
    precision_at_0_8: f64,
    recall_at_0_8: f64,
    f1_at_0_8: f64,
    encoder: String,
    seconds: f64,
}

fn eval_cmd(a: &EvalArgs) -> Result<()> {
    let model = match &a.model {
        Some(m) => m.clone(),
        None => loci_registry::models::default_model().ok_or_else(|| {
            anyhow::anyhow!(
                "no --model given and the shipped model {} is missing",
                loci_registry::models::DEFAULT_MODEL
            )
        })?,
    };
    let header = saved::read_header(&model)?;
    let encoder = loci_registry::models::for_header(
        &header,
        &saved::header_path(&model),
        a.embeddings.as_deref(),
    )?;
    let loaded = saved::load(&model, encoder.as_ref())?;
    let records = eval_records(a, &header, &model)?;
    let cached = CachedEncoder::new(encoder.clone());
    let mut table = ValueTable::new(encoder.dim());
    let data = encode_pairs(&records, &mut table, &cached)?;
    let t0 = std::time::Instant::now();
    let scores = predict(
        &loaded.model,
        &data,
        &table.tensor(&candle_core::Device::Cpu)?,
    )?;
    let seconds = t0.elapsed().as_secs_f64();
    let (p5, p8) = (
        prf_at(&data.labels, &scores, 0.5),
        prf_at(&data.labels, &scores, 0.8),
    );
    let out = EvalOut {
        pairs: data.labels.len(),
        positives: data.labels.iter().filter(|&&l| l == 1).count(),
        roc_auc: roc_auc(&data.labels, &scores),
        tag_similarity_roc_auc: roc_auc(
            &records.iter().map(|r| r.label).collect::<Vec<u8>>(),
            &tag_similarity_scores(&records)?,
        ),
        precision_at_0_5: p5.precision,
        recall_at_0_5: p5.recall,
        f1_at_0_5: p5.f1,
        precision_at_0_8: p8.precision,
        recall_at_0_8: p8.recall,
        f1_at_0_8: p8.f1,
        encoder: encoder.id().to_owned(),
        seconds,
    };
    if let Some(path) = &a.dump_scores {
        loci_core::io::write_atomically(path, |w| {
            writeln!(w, "label,score")?;
            for (l, s) in data.labels.iter().zip(&scores) {
                writeln!(w, "{l},{s:.6}")?;
            }
            Ok(())
        })
        .with_context(|| format!("writing {}", path.display()))?;
    }
    print_eval(&out, a.json)
}

/// The pairs `loci matcher eval` scores: `--pairs`, or pairs generated from `--map`, with a
/// warning when they come from where `model` was trained.
fn eval_records(
    a: &EvalArgs,
    header: &saved::ModelHeader,
    model: &std::path::Path,
) -> Result<Vec<PairRecord>> {
    Ok(match (&a.pairs, &a.map) {
        (Some(p), _) => {
            if let Some(s) = read_pairs_source(p)?
                && header.trained_on_maps.contains(&s.map_source)
                && !s.split.starts_with("validation")
            {
                eprintln!(
                    "warning: {} comes from the {} part of {}, where {} was trained; these numbers measure fit, not generalization (use the held-out validation pairs or another map)",
                    p.display(),
                    s.split,
                    s.map_source,
                    model.display()
                );
            }
            read(p, a.bad_lines)?
        }
        (None, Some(m)) => {
            let map = load_map(m)?;
            if header.trained_on_maps.iter().any(|s| s == map.source()) {
                eprintln!(
                    "warning: {} was trained on pairs from {} — the map evaluated here; these numbers measure fit, not generalization (evaluate on another city's map, or with --pairs held out from training)",
                    model.display(),
                    map.source()
                );
            }
            generate_pairs(
                &map,
                &GenOptions {
                    positives: a.positives,
                    seed: a.seed,
                    region: None,
                    sim: sim_options(&a.style)?,
                },
            )
        }
        (None, None) => bail!("give --pairs FILE or --map FILE"),
    })
}

/// Prints `out`: one JSON object, or three lines.
fn print_eval(out: &EvalOut, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(out)?);
    } else {
        println!(
            "{} pairs ({} positive): ROC-AUC {} (tag-similarity matcher: {})\n  at 0.5: precision {:.3} recall {:.3} F1 {:.3}\n  at 0.8: precision {:.3} recall {:.3} F1 {:.3}",
            out.pairs,
            out.positives,
            out.roc_auc.map_or("-".into(), |v| format!("{v:.4}")),
            out.tag_similarity_roc_auc
                .map_or("-".into(), |v| format!("{v:.4}")),
            out.precision_at_0_5,
            out.recall_at_0_5,
            out.f1_at_0_5,
            out.precision_at_0_8,
            out.recall_at_0_8,
            out.f1_at_0_8
        );
    }
    Ok(())
}

/// The tag-similarity matcher's score of every pair (annotation side vs map side).
fn tag_similarity_scores(records: &[PairRecord]) -> Result<Vec<f32>> {
    use loci_core::{Matcher, TagBundle};
    let m = loci_matcher_baseline::TagSimilarityMatcher::new();
    let bundle = |t: &std::collections::BTreeMap<String, String>| {
        TagBundle::pruned(t.iter().map(|(k, v)| (k.as_str(), v.as_str())))
    };
    records
        .iter()
        .map(|r| {
            let mut s = [0.0f32];
            m.score(&[bundle(&r.pano_tags)], &[bundle(&r.map_tags)], &mut s)?;
            Ok(s[0])
        })
        .collect()
}

pub fn run(cmd: MatcherCommand) -> Result<()> {
    match cmd {
        MatcherCommand::Pairs(a) => pairs_cmd(&a),
        MatcherCommand::Train(a) => train_cmd(&a),
        MatcherCommand::Eval(a) => eval_cmd(&a),
    }
}
