//! `loci compare RUN_OR_SUMMARY… -o DIR [--labels a,b,…]`: one table across runs,
//! experiments or seeds, and one overlaid convergence figure.
//!
//! Each input is a run's output folder (its `summary.json`), a `summary.json` itself, or a
//! folder whose subfolders are runs (a sweep's merged output, a demo's output): each such
//! subfolder becomes a row. Labels default to the experiment's `name`, else the folder's
//! name; rows whose names repeat get their folder's name added (`helsinki (loci)`). Writes `DIR/compare.csv` (one row per input: `label`, `source`, `paths`, and for
//! final error and EDC_25/50/100 the mean and its 1.96·SEM half-width, `mean_length_m`, `observations`, `truth_seen_by`, `path_set`: the path file's FNV-1a hash, else
//! `n=…,mean_m=…`), `compare.md` and `compare.tex` (mean ± 1.96·SEM), and `convergence.svg`/`.png`/`.pdf` (mass
//! within 50 and 100 m vs distance, every input overlaid). Each row also says where its
//! observations came from (`evaluation.observations`: simulated, real or mixed) and which
//! components saw the ground truth.
//!
//! `--paired` adds `DIR/paired.csv` and `paired.md`: for every pair of rows (a before b) and
//! every metric, the mean of the per-path differences a − b, its 1.96·SEM half-width
//! (sample sd of the differences / √n), the paths where a is lower, and the paths compared
//! ([`loci_eval::paired`]). The runs must be on the same paths (same ids and lengths, and the
//! same path file where both provenance blocks hash it).

use anyhow::{Context, Result, bail};
use clap::Args;
use loci_eval::metrics::csv_field;
use loci_eval::plot::{Panel, convergence_figure_with};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `loci compare`.
#[derive(Args)]
pub struct CompareArgs {
    /// Run folders, `summary.json` files, or folders of run folders.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output folder (created when missing).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// Labels for the rows, comma-separated, one per row in order.
    #[arg(long, value_delimiter = ',')]
    pub labels: Option<Vec<String>>,
    /// Figure title.
    #[arg(long, default_value = "convergence")]
    pub title: String,
    /// Also write paired.csv/.md: per pair of runs and metric, the mean per-path difference
    /// with its 95 % interval and the paths where the first is lower.
    #[arg(long)]
    pub paired: bool,
    #[command(flatten)]
    pub figure: crate::commands::plot::FigureArgs,
}

/// The metrics columns: summary key, column stem.
const METRICS: [(&str, &str); 4] = [
    ("final_error_m", "final_error_m"),
    ("edc_25_m", "edc_25_m"),
    ("edc_50_m", "edc_50_m"),
    ("edc_100_m", "edc_100_m"),
];

/// One row: a run's summary.
struct Row {
    label: String,
    source: PathBuf,
    summary: Value,
}

/// A summary file as JSON (errors name it).
pub fn read_summary(file: &Path) -> Result<Value> {
    let text = loci_core::io::read_text(file)
        .with_context(|| format!("cannot read {}", file.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not JSON", file.display()))
}

fn is_run_summary(v: &Value) -> bool {
    v.get("mass_within").is_some() && v.get("edc_100_m").is_some()
}

fn default_label(v: &Value, dir: &Path) -> String {
    v["config"]["experiment"]["name"]
        .as_str()
        .map(str::to_owned)
        .or_else(|| dir.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| dir.display().to_string())
}

/// The rows an input stands for.
fn rows_of(input: &Path) -> Result<Vec<Row>> {
    let (file, dir) = if input.is_file() {
        (
            input.to_owned(),
            input.parent().map(Path::to_path_buf).unwrap_or_default(),
        )
    } else {
        (input.join("summary.json"), input.to_owned())
    };
    if file.is_file() {
        let v = read_summary(&file)?;
        if is_run_summary(&v) {
            return Ok(vec![Row {
                label: default_label(&v, &dir),
                source: file,
                summary: v,
            }]);
        }
        if input.is_file() {
            // A file names one run; its folder's other runs are not what was asked for.
            bail!(
                "{}: not a run's summary.json (it has no `mass_within`/`edc_100_m`); pass a run's folder, its summary.json, or a folder of runs",
                input.display()
            );
        }
    }
    if dir.is_dir() {
        let mut subs: Vec<PathBuf> = std::fs::read_dir(&dir)
            .with_context(|| format!("cannot list {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("summary.json").is_file())
            .collect();
        subs.sort();
        let mut rows = Vec::new();
        for s in subs {
            let f = s.join("summary.json");
            let v = read_summary(&f)?;
            if is_run_summary(&v) {
                rows.push(Row {
                    label: default_label(&v, &s),
                    source: f,
                    summary: v,
                });
            }
        }
        if !rows.is_empty() {
            return Ok(rows);
        }
    }
    bail!(
        "{}: neither a run's output (a summary.json with metrics) nor a folder of runs",
        input.display()
    )
}

/// `(mean, ci95)` of a metric; `ci95` is empty for one path.
fn metric(v: &Value, key: &str, source: &Path) -> Result<(f64, Option<f64>)> {
    let m = &v[key];
    let mean = m["mean"]
        .as_f64()
        .with_context(|| format!("{}: `{key}.mean` is not a number", source.display()))?;
    Ok((mean, m["ci95"].as_f64()))
}

fn pm(mean: f64, ci: Option<f64>) -> String {
    match ci {
        Some(c) => format!("{mean:.1} ± {c:.1}"),
        None => format!("{mean:.1}"),
    }
}

fn latex_escape(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        match c {
            '_' | '%' | '&' | '#' | '$' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '\\' => out.push_str("\\textbackslash{}"),
            _ => out.push(c),
        }
    }
    out
}

/// `compare.{csv,md,tex}` (and no figure) for run folders `inputs` into `output`, labelled
/// by default; returns where they are (the demo tables its methods with it).
pub fn write_tables(inputs: &[PathBuf], output: &Path) -> Result<String> {
    let a = CompareArgs {
        inputs: inputs.to_vec(),
        output: output.to_owned(),
        labels: None,
        title: String::new(),
        paired: true,
        figure: crate::commands::plot::FigureArgs::default(),
    };
    compare(&a, false)?;
    Ok(format!(
        "{}/compare.{{csv,md,tex}}, paired.{{csv,md}}",
        output.display()
    ))
}

/// `evaluation.observations` of a summary, or `unknown` for one written before it existed.
fn observations_of(v: &Value) -> String {
    v["evaluation"]["observations"]
        .as_str()
        .unwrap_or("unknown")
        .to_owned()
}

/// `evaluation.truth_seen_by`, joined by `; ` (empty when none or unknown).
fn truth_seen_by(v: &Value) -> String {
    v["evaluation"]["truth_seen_by"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(Value::as_str)
                .collect::<Vec<_>>()
                .join("; ")
        })
        .unwrap_or_default()
}

/// The per-path metrics of a row (its folder's `paths.csv`).
fn paths_of(r: &Row) -> Result<Vec<loci_eval::metrics::PathMetrics>> {
    let csv = r
        .source
        .parent()
        .map(|d| d.join("paths.csv"))
        .unwrap_or_else(|| PathBuf::from("paths.csv"));
    loci_eval::metrics::read_paths_csv(&csv).with_context(|| {
        format!(
            "--paired reads each run's per-path metrics, {} (beside {})",
            csv.display(),
            r.source.display()
        )
    })
}

/// A row's path set: the FNV-1a hash of its path file when provenance records one, else its
/// path count and mean length (`n=…,mean_m=…`) — rows with different path sets are not
/// comparable path by path.
fn path_set(v: &Value) -> String {
    match path_file_hash(v) {
        Some(h) => h.to_owned(),
        None => format!(
            "n={},mean_m={:.1}",
            v["paths"].as_u64().unwrap_or(0),
            v["mean_length_m"].as_f64().unwrap_or(f64::NAN)
        ),
    }
}

/// A warning when the rows ran over more than one path set (also printed on stderr).
fn path_sets_note(rows: &[Row]) -> Option<String> {
    let mut sets: Vec<String> = rows.iter().map(|r| path_set(&r.summary)).collect();
    sets.sort();
    sets.dedup();
    if sets.len() < 2 {
        return None;
    }
    let by_row: Vec<String> = rows
        .iter()
        .map(|r| format!("{}: {}", r.label, path_set(&r.summary)))
        .collect();
    Some(format!(
        "warning: these rows ran over {} different path sets ({}); their means are over different paths, not a like-for-like comparison",
        sets.len(),
        by_row.join("; ")
    ))
}

/// The hash of the path file a summary's provenance records, when it does.
fn path_file_hash(v: &Value) -> Option<&str> {
    v["provenance"]["files"]
        .as_array()?
        .iter()
        .find(|f| f["role"] == "paths")?["fnv1a64"]
        .as_str()
}

/// `paired.csv` and `paired.md` for every pair of rows.
fn write_paired(rows: &[Row], output: &Path) -> Result<String> {
    let mut csv = String::from("a,b,metric,mean_diff,ci95,wins_a,paths\n");
    let mut md = String::from(
        "| a | b | metric | mean a − b (m) | paths where a is lower |\n|---|---|---|---:|---:|\n",
    );
    let per_path: Vec<_> = rows.iter().map(paths_of).collect::<Result<_>>()?;
    for i in 0..rows.len() {
        for j in i + 1..rows.len() {
            let (a, b) = (&rows[i], &rows[j]);
            if let (Some(ha), Some(hb)) = (path_file_hash(&a.summary), path_file_hash(&b.summary))
                && ha != hb
            {
                bail!(
                    "--paired: {} and {} ran on different path files (FNV-1a {ha} vs {hb}); paired differences need the same paths",
                    a.source.display(),
                    b.source.display()
                );
            }
            let diffs =
                loci_eval::paired::compare_runs(&per_path[i], &per_path[j]).with_context(|| {
                    format!(
                        "--paired: {} and {}",
                        a.source.display(),
                        b.source.display()
                    )
                })?;
            for (metric, d) in diffs {
                writeln!(
                    csv,
                    "{},{},{metric},{},{},{},{}",
                    csv_field(&a.label),
                    csv_field(&b.label),
                    d.mean_diff,
                    d.ci95.map(|c| c.to_string()).unwrap_or_default(),
                    d.wins_a,
                    d.paths
                )?;
                writeln!(
                    md,
                    "| {} | {} | {metric} | {} | {} of {} |",
                    a.label,
                    b.label,
                    pm(d.mean_diff, d.ci95),
                    d.wins_a,
                    d.paths
                )?;
            }
        }
    }
    for (name, text) in [("paired.csv", &csv), ("paired.md", &md)] {
        let path = output.join(name);
        loci_core::io::write_atomically(&path, |w| w.write_all(text.as_bytes()))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(md)
}

/// Runs the command.
pub fn run(a: CompareArgs) -> Result<()> {
    compare(&a, true)
}

fn compare(a: &CompareArgs, figure: bool) -> Result<()> {
    let inputs: Vec<(&str, &Path)> = a.inputs.iter().map(|i| ("an input", i.as_path())).collect();
    loci_core::io::refuse_output_over_inputs(&a.output, &inputs)?;
    let mut rows = Vec::new();
    for i in &a.inputs {
        rows.extend(rows_of(i)?);
    }
    label_rows(&mut rows, a.labels.as_deref())?;
    if let Some(note) = path_sets_note(&rows) {
        eprintln!("{note}");
    }
    let Tables {
        csv,
        md,
        tex,
        panels,
    } = tables(&rows)?;
    std::fs::create_dir_all(&a.output)
        .with_context(|| format!("creating {}", a.output.display()))?;
    for (name, text) in [
        ("compare.csv", &csv),
        ("compare.md", &md),
        ("compare.tex", &tex),
    ] {
        let path = a.output.join(name);
        loci_core::io::write_atomically(&path, |w| w.write_all(text.as_bytes()))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let paired = if a.paired {
        Some(write_paired(&rows, &a.output)?)
    } else {
        None
    };
    if !figure {
        return Ok(());
    }
    let opts = a.figure.to_options();
    for name in ["convergence.svg", "convergence.png", "convergence.pdf"] {
        convergence_figure_with(&a.output.join(name), &a.title, &panels, &opts)?;
    }
    print!("{md}");
    if let Some(p) = &paired {
        print!(
            "\npaired differences (the same paths in both runs; mean ± 1.96·SEM of a − b):\n{p}"
        );
    }
    eprintln!(
        "wrote {} rows to {}/compare.{{csv,md,tex}}{} and convergence.{{svg,png,pdf}}",
        rows.len(),
        a.output.display(),
        if paired.is_some() {
            ", paired.{csv,md}"
        } else {
            ""
        }
    );
    Ok(())
}

/// Sets the rows' labels: `labels` in order, or — without them — each row's own label, told
/// apart by its folder where experiments share a name (scripts including one base).
fn label_rows(rows: &mut [Row], labels: Option<&[String]>) -> Result<()> {
    if let Some(labels) = labels {
        if labels.len() != rows.len() {
            bail!(
                "--labels has {} labels for {} rows ({})",
                labels.len(),
                rows.len(),
                rows.iter()
                    .map(|r| r.source.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        for (r, l) in rows.iter_mut().zip(labels) {
            r.label = l.clone();
        }
    } else {
        // Experiments that share a name (scripts including one base) are told apart by
        // their folders.
        let names: Vec<String> = rows.iter().map(|r| r.label.clone()).collect();
        for r in rows.iter_mut() {
            if names.iter().filter(|n| **n == r.label).count() > 1
                && let Some(folder) = r.source.parent().and_then(Path::file_name)
            {
                r.label = format!("{} ({})", r.label, folder.to_string_lossy());
            }
        }
    }
    Ok(())
}

/// The comparison as CSV, Markdown and LaTeX (booktabs) text, and the overlaid convergence
/// panels.
struct Tables {
    csv: String,
    md: String,
    tex: String,
    panels: Vec<Panel>,
}

/// The rows as [`Tables`].
fn tables(rows: &[Row]) -> Result<Tables> {
    let mut csv = String::from("label,source,paths");
    for (_, stem) in METRICS {
        write!(csv, ",{stem}_mean,{stem}_ci95")?;
    }
    csv.push_str(",mean_length_m,observations,truth_seen_by,path_set\n");
    let mut md = String::from(
        "| method | paths | final error (m) | EDC25 (m) | EDC50 (m) | EDC100 (m) | observations |\n|---|---:|---:|---:|---:|---:|---|\n",
    );
    let mut tex = String::from(
        "% loci compare: mean ± 1.96·SEM over paths (needs \\usepackage{booktabs})\n\\begin{tabular}{lrrrrr}\n\\toprule\nmethod & paths & final error (m) & EDC$_{25}$ (m) & EDC$_{50}$ (m) & EDC$_{100}$ (m) \\\\\n\\midrule\n",
    );
    let mut panels: Vec<Panel> = Vec::new();
    for r in rows {
        let paths = r.summary["paths"].as_u64().unwrap_or(0);
        write!(
            csv,
            "{},{},{paths}",
            csv_field(&r.label),
            csv_field(&r.source.display().to_string())
        )?;
        let mut cells = Vec::new();
        for (key, _) in METRICS {
            let (mean, ci) = metric(&r.summary, key, &r.source)?;
            write!(
                csv,
                ",{mean},{}",
                ci.map(|c| c.to_string()).unwrap_or_default()
            )?;
            cells.push((mean, ci));
        }
        let observations = observations_of(&r.summary);
        writeln!(
            csv,
            ",{},{observations},{},{}",
            r.summary["mean_length_m"].as_f64().unwrap_or(f64::NAN),
            csv_field(&truth_seen_by(&r.summary)),
            path_set(&r.summary)
        )?;
        let shown: Vec<String> = cells.iter().map(|&(m, c)| pm(m, c)).collect();
        writeln!(
            md,
            "| {} | {paths} | {} | {observations} |",
            r.label,
            shown.join(" | ")
        )?;
        let shown_tex: Vec<String> = cells
            .iter()
            .map(|&(m, c)| match c {
                Some(c) => format!("${m:.1} \\pm {c:.1}$"),
                None => format!("${m:.1}$"),
            })
            .collect();
        writeln!(
            tex,
            "{} & {paths} & {} \\\\",
            latex_escape(&r.label),
            shown_tex.join(" & ")
        )?;
        let (mut p, _) = crate::commands::plot::panels_of(&r.summary, &r.source)?;
        for panel in &mut p {
            for c in &mut panel.curves {
                c.label = r.label.clone();
            }
        }
        if panels.is_empty() {
            panels = p;
        } else {
            for (dst, src) in panels.iter_mut().zip(p) {
                dst.curves.extend(src.curves);
            }
        }
    }
    tex.push_str("\\bottomrule\n\\end{tabular}\n");
    if let Some(note) = path_sets_note(rows) {
        writeln!(md, "\n{note}")?;
        writeln!(tex, "% {note}")?;
    }
    Ok(Tables {
        csv,
        md,
        tex,
        panels,
    })
}
