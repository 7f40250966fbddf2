//! `loci sweep merge`: finished tasks → one result per experiment, as `loci run` writes it.

use super::LOCI_VERSION;
use anyhow::{Context, Result, bail};
use clap::Args;
use loci_config::ExperimentConfig;
use loci_eval::Summary;
use loci_eval::metrics::{MeanCi, PathMetrics, read_results};
use loci_run::{PartialNote, RunFacts, fmt_ci, write_run_outputs};
use loci_sweep::state::{done_dir, read_done};
use loci_sweep::{DoneMarker, ExperimentEntry, Manifest, TaskEntry};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `loci sweep merge SWEEP -o RESULTS [--partial]`.
#[derive(Args)]
pub struct MergeArgs {
    /// The sweep folder.
    pub sweep: PathBuf,
    /// Where to write `<experiment>/{paths.csv,steps.csv,summary.json,timing.json,
    /// mass_within.svg}` and the table across experiments (`table.csv`, `table.md`).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// Merge what is complete when tasks are missing (each such summary says what is
    /// missing under `partial`); without it an incomplete sweep is refused.
    #[arg(long)]
    pub partial: bool,
}

/// `summary.json`'s `config`, as far as the merge reads it back.
#[derive(serde::Deserialize)]
struct TaskSummary {
    config: RunFacts,
    evaluation: loci_run::Evaluation,
}

struct Row {
    id: String,
    name: String,
    summary: Summary,
    complete: bool,
}

pub fn run(a: MergeArgs) -> Result<()> {
    let sweep = a
        .sweep
        .canonicalize()
        .with_context(|| format!("{}", a.sweep.display()))?;
    let manifest = Manifest::load(&sweep, LOCI_VERSION)?;
    if let Ok(out) = a.output.canonicalize()
        && (out == sweep || out.starts_with(&sweep))
    {
        bail!(
            "the results folder {} is inside the sweep folder; merge somewhere else",
            a.output.display()
        );
    }
    check_output_folder(&a.output, &manifest)?;
    let (markers, missing) = complete_tasks(&sweep, &manifest);
    if !missing.is_empty() && !a.partial {
        bail!(
            "{} of {} tasks are not complete:\n  {}\n`loci sweep submit {} --slurm --only-failed` (or --local) runs them; --partial merges what exists",
            missing.len(),
            manifest.tasks.len(),
            missing.join("\n  "),
            a.sweep.display()
        );
    }
    let mut rows = Vec::new();
    for e in &manifest.experiments {
        if let Some(row) = merge_experiment(&sweep, &manifest, e, &markers, &a.output)? {
            rows.push(row);
        }
    }
    write_tables(&a.output, &rows)?;
    eprintln!(
        "wrote {} experiments and {}/table.{{csv,md}}{}",
        rows.len(),
        a.output.display(),
        if missing.is_empty() {
            String::new()
        } else {
            format!(" — partial: {} tasks missing", missing.len())
        }
    );
    Ok(())
}

/// Refuses an output folder that holds anything but an earlier merge of this sweep
/// (`table.csv`, `table.md` and one folder per experiment id): merging into a run's folder,
/// or any other folder of files, would mix the two.
fn check_output_folder(output: &Path, manifest: &Manifest) -> Result<()> {
    let entries = match std::fs::read_dir(output) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotADirectory => {
            bail!("{}: the results folder is a file", output.display())
        }
        Err(e) => return Err(e).with_context(|| format!("listing {}", output.display())),
    };
    for entry in entries {
        let entry = entry.with_context(|| format!("listing {}", output.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let is_dir = entry.file_type().is_ok_and(|t| t.is_dir());
        let ours = if is_dir {
            manifest.experiments.iter().any(|e| e.id == name)
        } else {
            name == "table.csv" || name == "table.md"
        };
        if !ours {
            bail!(
                "the results folder {} already holds {name}{}, which a merge of this sweep does not write; merge into a new or empty folder",
                output.display(),
                if name == "summary.json" {
                    " (it is a run's output)"
                } else {
                    ""
                }
            );
        }
    }
    Ok(())
}

/// Each task's completion marker (outputs checked against its hashes), by task index, and a
/// line for every task that is not complete.
fn complete_tasks(sweep: &Path, manifest: &Manifest) -> (Vec<Option<DoneMarker>>, Vec<String>) {
    let mut missing: Vec<String> = Vec::new();
    let mut markers = vec![None; manifest.tasks.len()];
    for t in &manifest.tasks {
        match read_done(sweep, t, true) {
            Ok(Some(m)) => markers[t.index] = Some(m),
            Ok(None) => missing.push(t.describe()),
            Err(e) => missing.push(format!("{} (bad outputs: {e})", t.describe())),
        }
    }
    (markers, missing)
}

/// The configuration a sweep stored for experiment `e`, which must read back to itself.
fn stored_config(sweep: &Path, e: &ExperimentEntry) -> Result<ExperimentConfig> {
    let cfg_path = sweep.join(&e.config_file);
    let text = std::fs::read_to_string(&cfg_path)
        .with_context(|| format!("reading {}", cfg_path.display()))?;
    let config = ExperimentConfig::from_json(&text, &cfg_path.display().to_string())?;
    // The stored configuration must be the one that was planned, bit for bit.
    if config.to_json_pretty() != text.trim_end() {
        bail!(
            "{}: does not read back to the configuration it holds (edited by hand?)",
            cfg_path.display()
        );
    }
    Ok(config)
}

/// The finished tasks of one experiment read back: their paths' metrics in task order, the
/// run facts they share (refused when two tasks differ) and their summed wall time.
fn gather(
    sweep: &Path,
    done: &[&TaskEntry],
    markers: &[Option<DoneMarker>],
    path_count: usize,
) -> Result<(Vec<PathMetrics>, Option<RunFacts>, f64)> {
    let mut results = Vec::with_capacity(path_count);
    let mut facts: Option<RunFacts> = None;
    let mut seconds = 0.0;
    for t in done {
        let dir = done_dir(sweep, t);
        let part = read_results(&dir.join("paths.csv"), &dir.join("steps.csv"))?;
        if part.len() != t.path_count() {
            bail!(
                "{}: {} holds {} paths, the task has {}",
                t.describe(),
                dir.join("paths.csv").display(),
                part.len(),
                t.path_count()
            );
        }
        results.extend(part);
        let s_path = dir.join("summary.json");
        let s: TaskSummary = serde_json::from_str(
            &std::fs::read_to_string(&s_path)
                .with_context(|| format!("reading {}", s_path.display()))?,
        )
        .with_context(|| format!("{}", s_path.display()))?;
        let mut task_facts = s.config;
        task_facts.evaluation = s.evaluation;
        match &facts {
            None => facts = Some(task_facts),
            Some(f) if *f != task_facts => bail!(
                "{}: the run differs from the experiment's other tasks (observers, grid, map or evaluation: {:?} vs {:?})",
                t.describe(),
                task_facts,
                f
            ),
            Some(_) => {}
        }
        if let Some(m) = &markers[t.index] {
            seconds += m.seconds;
        }
    }
    Ok((results, facts, seconds))
}

/// Merges experiment `e`'s finished tasks into `output/<id>` as one `loci run` would write
/// it; `None` when none of its tasks is complete.
fn merge_experiment(
    sweep: &Path,
    manifest: &Manifest,
    e: &ExperimentEntry,
    markers: &[Option<DoneMarker>],
    output: &Path,
) -> Result<Option<Row>> {
    let tasks: Vec<&TaskEntry> = manifest
        .tasks
        .iter()
        .filter(|t| t.experiment == e.id)
        .collect();
    let done: Vec<&TaskEntry> = tasks
        .iter()
        .copied()
        .filter(|t| markers[t.index].is_some())
        .collect();
    if done.is_empty() {
        eprintln!("{}: no task complete; left out", e.id);
        return Ok(None);
    }
    let config = stored_config(sweep, e)?;
    let (results, facts, seconds) = gather(sweep, &done, markers, e.path_count)?;
    let Some(mut facts) = facts else {
        return Ok(None);
    };
    // The experiment file, as a direct `loci run FILE` records it.
    facts.script = Some(e.source.clone());
    let missing: Vec<&&TaskEntry> = tasks
        .iter()
        .filter(|t| markers[t.index].is_none())
        .collect();
    let partial = (done.len() < tasks.len()).then(|| PartialNote {
        missing_tasks: missing.iter().map(|t| t.index).collect(),
        missing_paths: missing.iter().map(|t| t.path_count()).sum(),
        planned_paths: e.path_count,
    });
    let out = output.join(&e.id);
    let held = loci_core::io::OutputDir::lock(&out)?;
    let (summary, _) = write_run_outputs(
        &held,
        &config,
        &facts,
        &results,
        seconds,
        loci_run::Tasks {
            tasks: done.len(),
            partial: partial.as_ref(),
        },
        crate::provenance::of(&config, facts.script.as_deref()),
    )?;
    eprintln!(
        "{}: {} paths from {} tasks{} → {} (EDC100 {} m)",
        e.id,
        results.len(),
        done.len(),
        if partial.is_some() { " (partial)" } else { "" },
        out.display(),
        fmt_ci(&summary.edc_100_m)
    );
    Ok(Some(Row {
        id: e.id.clone(),
        name: e.name.clone().unwrap_or_default(),
        summary,
        complete: partial.is_none(),
    }))
}

fn ci(m: &MeanCi) -> String {
    m.ci95.map_or(String::new(), |c| c.to_string())
}

/// The table across experiments: `table.csv` (mean and 1.96·SEM columns) and `table.md`
/// (mean ± 1.96·SEM, metres).
fn write_tables(out: &std::path::Path, rows: &[Row]) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut csv = String::from(
        "experiment,name,paths,complete,final_error_m,final_error_ci95_m,edc_25_m,edc_25_ci95_m,edc_50_m,edc_50_ci95_m,edc_100_m,edc_100_ci95_m,mean_length_m\n",
    );
    let mut md = String::from(
        "| experiment | name | paths | final error (m) | EDC25 (m) | EDC50 (m) | EDC100 (m) | mean length (m) |\n|---|---|---:|---:|---:|---:|---:|---:|\n",
    );
    let quote = |s: &str| {
        if s.contains([',', '"', '\n']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_owned()
        }
    };
    for r in rows {
        let s = &r.summary;
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            quote(&r.id),
            quote(&r.name),
            s.paths,
            u8::from(r.complete),
            s.final_error_m.mean,
            ci(&s.final_error_m),
            s.edc_25_m.mean,
            ci(&s.edc_25_m),
            s.edc_50_m.mean,
            ci(&s.edc_50_m),
            s.edc_100_m.mean,
            ci(&s.edc_100_m),
            s.mean_length_m
        );
        let _ = writeln!(
            md,
            "| {}{} | {} | {} | {} | {} | {} | {} | {:.0} |",
            r.id.replace('|', "\\|"),
            if r.complete { "" } else { " (partial)" },
            r.name.replace('|', "\\|"),
            s.paths,
            fmt_ci(&s.final_error_m),
            fmt_ci(&s.edc_25_m),
            fmt_ci(&s.edc_50_m),
            fmt_ci(&s.edc_100_m),
            s.mean_length_m
        );
    }
    let p = out.join("table.csv");
    loci_core::io::write_atomically(&p, |w| w.write_all(csv.as_bytes()))
        .with_context(|| format!("writing {}", p.display()))?;
    let p = out.join("table.md");
    loci_core::io::write_atomically(&p, |w| w.write_all(md.as_bytes()))
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(())
}
