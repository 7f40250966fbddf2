//! `loci plot SUMMARY.json -o FILE.png|svg|pdf`: the paper's convergence figure (mass within 50
//! and 100 m vs distance travelled, mean with its 95 % band, one line per method) from a
//! `loci demo` summary (every method) or a `loci run` summary (one method).

use anyhow::{Context, Result, bail};
use clap::Args;
use loci_eval::plot::{Curve, FigureOptions, Panel, convergence_figure_with};
use serde_json::Value;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct PlotArgs {
    /// `summary.json` of `loci demo` or of `loci run`.
    pub summary: PathBuf,
    /// Output figure; the extension picks the format (`.png`, `.svg` or `.pdf`).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Figure title (default: from the summary).
    #[arg(long)]
    pub title: Option<String>,
    #[command(flatten)]
    pub figure: FigureArgs,
}

/// Size and axes of a figure (`loci plot`, `loci compare`).
#[derive(Args, Clone, Debug, Default)]
pub struct FigureArgs {
    /// Width of the whole figure, pixels [default: 560 per panel].
    #[arg(long)]
    pub width_px: Option<u32>,
    /// Height of the figure, pixels [default: 460].
    #[arg(long)]
    pub height_px: Option<u32>,
    /// Right end of the distance axis, metres [default: the longest curve].
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub x_max_m: Option<f64>,
    /// A logarithmic distance axis.
    #[arg(long)]
    pub log_x: bool,
    /// Pixels per inch: the figure is width-px / dpi inches wide (PNG and PDF record it);
    /// text and lines scale with it [default: 96].
    #[arg(long)]
    #[arg(value_parser = crate::flags::finite_f64)]
    pub dpi: Option<f64>,
}

impl FigureArgs {
    /// The library's figure options.
    pub fn to_options(&self) -> FigureOptions {
        FigureOptions {
            width_px: self.width_px,
            height_px: self.height_px,
            x_max_m: self.x_max_m,
            log_x: self.log_x,
            dpi: self.dpi,
        }
    }
}

fn floats(v: &Value, what: &str, file: &Path) -> Result<Vec<f64>> {
    v.as_array()
        .with_context(|| format!("{}: `{what}` is not a list", file.display()))?
        .iter()
        .map(|x| {
            x.as_f64()
                .with_context(|| format!("{}: `{what}` holds a non-number", file.display()))
        })
        .collect()
}

/// A run summary's `mass_within` as its curves within 50 and 100 m (radii 25, 50, 100 m:
/// indices 1 and 2), labelled `label`.
fn mass_curves(mw: &Value, label: &str, file: &Path) -> Result<[Curve; 2]> {
    let d = floats(&mw["distance_m"], "mass_within.distance_m", file)?;
    let curve = |i: usize| -> Result<Curve> {
        Ok(Curve {
            label: label.to_owned(),
            distance_m: d.clone(),
            mean: floats(&mw["mean"][i], "mass_within.mean", file)?,
            ci95: floats(&mw["ci95"][i], "mass_within.ci95", file)?,
        })
    };
    Ok([curve(1)?, curve(2)?])
}

/// The panels of a summary file.
pub fn panels_of(summary: &Value, file: &Path) -> Result<(Vec<Panel>, String)> {
    if let Some(methods) = summary.get("methods").and_then(Value::as_object) {
        let d = floats(&summary["distance_m"], "distance_m", file)?;
        let mut panels = vec![
            Panel {
                radius_m: 50.0,
                curves: Vec::new(),
            },
            Panel {
                radius_m: 100.0,
                curves: Vec::new(),
            },
        ];
        // Demo order: the methods as the demo lists them (a BTreeMap sorts them), best first.
        let order = ["loci", "loci-baseline", "coarse", "odometry"];
        let mut names: Vec<&String> = methods.keys().collect();
        names.sort_by_key(|n| order.iter().position(|o| o == n).unwrap_or(order.len()));
        for name in names {
            let m = &methods[name];
            // A method entry is a run summary (its `mass_within` curves); demo summaries
            // written before issue 19 carried the curves flat.
            if let Some(mw) = m.get("mass_within") {
                for (panel, c) in panels.iter_mut().zip(mass_curves(mw, name, file)?) {
                    panel.curves.push(c);
                }
                continue;
            }
            for (panel, r) in panels.iter_mut().zip([50, 100]) {
                let mean = floats(
                    &m[format!("mass_{r}_by_distance")],
                    "mass_by_distance",
                    file,
                )?;
                let ci95 = match m.get(format!("mass_{r}_ci95_by_distance")) {
                    Some(v) => floats(v, "mass_ci95_by_distance", file)?,
                    None => vec![0.0; mean.len()],
                };
                panel.curves.push(Curve {
                    label: name.clone(),
                    distance_m: d[..mean.len().min(d.len())].to_vec(),
                    mean,
                    ci95,
                });
            }
        }
        let title = summary["map"]["source"]
            .as_str()
            .map_or("convergence".into(), |s| format!("{s}: convergence"));
        return Ok((panels, title));
    }
    if let Some(m) = summary.get("mass_within") {
        // The method's name as `loci run` labels its own figure.
        let experiment = &summary["config"]["experiment"];
        let types: Vec<&str> = experiment["experts"]
            .as_array()
            .map(|a| a.iter().filter_map(|e| e["type"].as_str()).collect())
            .unwrap_or_default();
        let label = loci_run::label_from(experiment["name"].as_str(), &types);
        let panels = [50.0, 100.0]
            .into_iter()
            .zip(mass_curves(m, &label, file)?)
            .map(|(radius_m, c)| Panel {
                radius_m,
                curves: vec![c],
            })
            .collect();
        return Ok((panels, label));
    }
    bail!(
        "{}: not a `loci demo` or `loci run` summary (no `methods`, no `mass_within`)",
        file.display()
    )
}

pub fn run(a: PlotArgs) -> Result<()> {
    loci_core::io::refuse_output_over_inputs(&a.output, &[("the summary argument", &a.summary)])?;
    let text = std::fs::read_to_string(&a.summary)
        .with_context(|| format!("cannot read {}", a.summary.display()))?;
    let v: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not JSON", a.summary.display()))?;
    let (panels, title) = panels_of(&v, &a.summary)?;
    convergence_figure_with(
        &a.output,
        a.title.as_deref().unwrap_or(&title),
        &panels,
        &a.figure.to_options(),
    )?;
    eprintln!("wrote {}", a.output.display());
    Ok(())
}
