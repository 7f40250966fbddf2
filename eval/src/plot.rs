//! The paper's convergence figure with plotters: probability mass within 50 m and within
//! 100 m of the truth against distance travelled, one line per method (mean over paths) with
//! its 95 % band (± 1.96·SEM), side by side. PNG or SVG by the file extension; text is drawn
//! with the embedded DejaVu Sans, so no system fonts are needed. Written atomically.

use crate::error::EvalError;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use std::path::Path;

/// One method's curve at one radius.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// Legend label.
    pub label: String,
    /// Distance travelled, metres.
    pub distance_m: Vec<f64>,
    /// Mean mass at each distance, in [0, 1].
    pub mean: Vec<f64>,
    /// 1.96·SEM at each distance (same length as `mean`; zeros for one path).
    pub ci95: Vec<f64>,
}

/// One panel: a radius and its curves.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// Radius, metres (the panel's title says "within {radius} m").
    pub radius_m: f64,
    /// Curves, in legend order.
    pub curves: Vec<Curve>,
}

/// The one palette of the project's figures and Rerun recordings (sRGB), in the order
/// methods, annotations and series are coloured: the first method is red, the second blue, …
pub const PALETTE_RGB: [[u8; 3]; 8] = [
    [214, 39, 40],
    [31, 119, 180],
    [44, 160, 44],
    [127, 127, 127],
    [255, 127, 14],
    [148, 103, 189],
    [140, 86, 75],
    [23, 190, 207],
];

/// Colour `i` of [`PALETTE_RGB`] (cycling).
pub fn palette(i: usize) -> [u8; 3] {
    PALETTE_RGB[i % PALETTE_RGB.len()]
}

const PALETTE: [RGBColor; 8] = {
    let mut out = [RGBColor(0, 0, 0); 8];
    let mut i = 0;
    while i < 8 {
        let [r, g, b] = PALETTE_RGB[i];
        out[i] = RGBColor(r, g, b);
        i += 1;
    }
    out
};

/// The figure's two panels (mass within 50 m and within 100 m) for runs given as (legend
/// label, their mass-within curves), in legend order.
pub fn mass_panels(runs: &[(&str, &crate::metrics::MassCurves)]) -> Vec<Panel> {
    [(1usize, 50.0), (2usize, 100.0)]
        .iter()
        .map(|&(i, radius_m)| Panel {
            radius_m,
            curves: runs
                .iter()
                .map(|(label, c)| Curve {
                    label: (*label).to_owned(),
                    distance_m: c.distance_m.clone(),
                    mean: c.mean[i].clone(),
                    ci95: c.ci95[i].clone(),
                })
                .collect(),
        })
        .collect()
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../data/fonts/DejaVuSans.ttf");
        // Registration fails only for bytes that are not a font; the bytes are fixed.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Io {
        path: path.to_owned(),
        source: std::io::Error::other(e.to_string()),
    }
}

/// Size and axes of a figure. The defaults are the project's figure: 560 × 460 px per panel,
/// the x axis from 0 to the longest curve, linear.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FigureOptions {
    /// Width of the whole figure, pixels (PNG; SVG user units).
    pub width_px: Option<u32>,
    /// Height, pixels.
    pub height_px: Option<u32>,
    /// Right end of the distance axis, metres (default: the longest curve).
    pub x_max_m: Option<f64>,
    /// A logarithmic distance axis (from the first positive distance).
    pub log_x: bool,
}

impl FigureOptions {
    /// Checks the sizes: each in 100..=10000 px, `x_max_m` positive and finite.
    pub fn check(&self) -> Result<(), String> {
        for (name, v) in [("width_px", self.width_px), ("height_px", self.height_px)] {
            if let Some(v) = v
                && !(100..=10_000).contains(&v)
            {
                return Err(format!(
                    "{name} = {v}: a figure side must be 100..=10000 px"
                ));
            }
        }
        if let Some(x) = self.x_max_m
            && !(x > 0.0 && x.is_finite())
        {
            return Err(format!("x_max_m = {x} must be a positive distance"));
        }
        Ok(())
    }
}

/// Writes the figure to `path` (`.png` or `.svg`), `title` above the panels.
pub fn convergence_figure(path: &Path, title: &str, panels: &[Panel]) -> Result<(), EvalError> {
    convergence_figure_with(path, title, panels, &FigureOptions::default())
}

/// [`convergence_figure`] with a size and axes ([`FigureOptions`]).
pub fn convergence_figure_with(
    path: &Path,
    title: &str,
    panels: &[Panel],
    opts: &FigureOptions,
) -> Result<(), EvalError> {
    opts.check().map_err(|m| plot_err(path, m))?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let tmp = path.with_extension(format!("tmp.{}", ext.clone().unwrap_or_default()));
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| EvalError::Io {
            path: dir.to_owned(),
            source,
        })?;
    }
    let size = (
        opts.width_px.unwrap_or(560 * panels.len().max(1) as u32),
        opts.height_px.unwrap_or(460),
    );
    register_font();
    match ext.as_deref() {
        Some("png") => {
            let root = BitMapBackend::new(&tmp, size).into_drawing_area();
            draw(&root, title, panels, opts).map_err(|e| plot_err(path, e))?;
            root.present().map_err(|e| plot_err(path, e))?;
        }
        Some("svg") => {
            let root = SVGBackend::new(&tmp, size).into_drawing_area();
            draw(&root, title, panels, opts).map_err(|e| plot_err(path, e))?;
            root.present().map_err(|e| plot_err(path, e))?;
        }
        _ => {
            return Err(plot_err(
                path,
                "unknown plot format: the file must end in .png or .svg",
            ));
        }
    }
    std::fs::rename(&tmp, path).map_err(|source| EvalError::Io {
        path: path.to_owned(),
        source,
    })
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    panels: &[Panel],
    opts: &FigureOptions,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 18))?;
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (area, panel) in areas.iter().zip(panels) {
        let longest = panel
            .curves
            .iter()
            .flat_map(|c| c.distance_m.last().copied())
            .fold(1.0, f64::max);
        let x_max = opts.x_max_m.unwrap_or(longest);
        if opts.log_x {
            let x_min = panel
                .curves
                .iter()
                .flat_map(|c| c.distance_m.iter().copied().find(|d| *d > 0.0))
                .fold(x_max, f64::min)
                .min(x_max / 10.0);
            draw_panel(area, panel, (x_min..x_max).log_scale(), x_max)?;
        } else {
            draw_panel(area, panel, 0.0..x_max, x_max)?;
        }
    }
    Ok(())
}

/// Line patterns by curve index (solid, dashed, dotted, long dashes), so lines that overlap
/// stay distinguishable in print; markers differ by index too.
const DASHES: [Option<(u32, u32)>; 4] = [None, Some((9, 5)), Some((2, 4)), Some((16, 6))];

fn marker<DB: DrawingBackend>(
    i: usize,
    at: (i32, i32),
    colour: RGBColor,
) -> DynElement<'static, DB, (i32, i32)> {
    let style = colour.filled();
    match i % 4 {
        0 => Circle::new(at, 3, style).into_dyn(),
        1 => TriangleMarker::new(at, 4, style).into_dyn(),
        2 => Rectangle::new([(at.0 - 3, at.1 - 3), (at.0 + 3, at.1 + 3)], style).into_dyn(),
        _ => Cross::new(at, 4, colour.stroke_width(2)).into_dyn(),
    }
}

fn draw_panel<DB, X>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    x_spec: X,
    x_max: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("probability mass within {} m", panel.radius_m),
            ("sans-serif", 15),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(52)
        .build_cartesian_2d(x_spec, 0.0..1.0)?;
    chart
        .configure_mesh()
        .x_desc("distance travelled (m)")
        .y_desc(format!("probability mass within {} m", panel.radius_m))
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.1}"))
        .label_style(("sans-serif", 12))
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .draw()?;
    for (i, c) in panel.curves.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let n = c.distance_m.len().min(c.mean.len()).min(c.ci95.len());
        let keep = |k: &usize| c.distance_m[*k] <= x_max;
        let upper: Vec<(f64, f64)> = (0..n)
            .filter(keep)
            .map(|k| (c.distance_m[k], (c.mean[k] + c.ci95[k]).min(1.0)))
            .collect();
        let lower: Vec<(f64, f64)> = (0..n)
            .rev()
            .filter(keep)
            .map(|k| (c.distance_m[k], (c.mean[k] - c.ci95[k]).max(0.0)))
            .collect();
        let band: Vec<(f64, f64)> = upper.into_iter().chain(lower).collect();
        chart.draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15))))?;
        let points: Vec<(f64, f64)> = (0..n)
            .filter(keep)
            .map(|k| (c.distance_m[k], c.mean[k]))
            .collect();
        let line = colour.stroke_width(2);
        let annotated = match DASHES[i % DASHES.len()] {
            None => chart.draw_series(LineSeries::new(points.clone(), line))?,
            Some((dash, gap)) => {
                chart.draw_series(DashedLineSeries::new(points.clone(), dash, gap, line))?
            }
        };
        annotated.label(c.label.clone()).legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (22, 0)], line)
                + marker::<DB>(i, (11, 0), colour)
        });
        // About eight markers per curve, offset by curve so they do not sit on each other.
        let every = (points.len() / 8).max(1);
        let offset = (i * every / 4) % every;
        chart.draw_series(
            points
                .iter()
                .skip(offset)
                .step_by(every)
                .map(|&p| EmptyElement::at(p) + marker::<DB>(i, (0, 0), colour)),
        )?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font(("sans-serif", 12))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panels() -> Vec<Panel> {
        let d: Vec<f64> = (0..50).map(|k| 10.0 * k as f64).collect();
        let curve = |label: &str, rate: f64| Curve {
            label: label.into(),
            distance_m: d.clone(),
            mean: d.iter().map(|x| 1.0 - (-x * rate).exp()).collect(),
            ci95: vec![0.05; d.len()],
        };
        [50.0, 100.0]
            .iter()
            .map(|&r| Panel {
                radius_m: r,
                curves: vec![curve("loci", 0.01), curve("coarse", 0.003)],
            })
            .collect()
    }

    #[test]
    fn png_and_svg_are_written_and_other_formats_refused() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("c.png");
        convergence_figure(&png, "test", &panels()).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let svg = dir.path().join("c.svg");
        convergence_figure(&svg, "test", &panels()).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains("<svg") && text.contains("coarse") && text.contains("within 100 m"));
        let err = convergence_figure(&dir.path().join("c.pdf"), "t", &panels())
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains(".png or .svg"), "{err}");
        // Nothing but the two figures is left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[test]
    fn figure_options_give_the_requested_size_axes_and_refuse_nonsense() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("sub/dir/c.png");
        let opts = FigureOptions {
            width_px: Some(900),
            height_px: Some(300),
            x_max_m: Some(200.0),
            log_x: true,
        };
        convergence_figure_with(&png, "t", &panels(), &opts).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        // IHDR: width and height, big-endian, at bytes 16..24.
        let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
        assert_eq!((w, h), (900, 300));
        let svg = dir.path().join("c.svg");
        convergence_figure_with(&svg, "t", &panels(), &opts).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains(r#"width="900""#) && text.contains("distance travelled (m)"));
        let bad = FigureOptions {
            width_px: Some(5),
            ..FigureOptions::default()
        };
        let e = convergence_figure_with(&dir.path().join("x.png"), "t", &panels(), &bad)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("width_px = 5"), "{e}");
    }
}
