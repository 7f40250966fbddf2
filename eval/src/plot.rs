//! The paper's convergence figure with plotters: probability mass within 50 m and within
//! 100 m of the truth against distance travelled, one line per method (mean over paths) with
//! its 95 % band (± 1.96·SEM), side by side. PNG, SVG or PDF by the file extension; text is
//! drawn with the embedded DejaVu Sans, so no system fonts are needed. Written atomically.
//!
//! Size and resolution work as in print: `width_px × height_px` is the image's size in pixels
//! and `dpi` its pixels per inch, so the figure is `width_px / dpi` inches wide. Text, lines and
//! markers are sized in points and scale with `dpi` (at the default 96 dpi, 12 px labels are
//! 9 pt): `--width-px 2100 --height-px 860 --dpi 300` is the default figure's look at
//! 7 × 2.9 in and 300 dpi. PNG files record the dpi (`pHYs`), PDF pages are
//! `width_px / dpi · 72` pt wide with the text embedded (selectable, the font subset); SVG is
//! in CSS pixels (96 per inch), as SVG readers assume.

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

/// The figures' font (DejaVu Sans, `data/fonts/`).
const FONT: &[u8] = include_bytes!("../../data/fonts/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // Registration fails only for bytes that are not a font; the bytes are fixed.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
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
    /// Pixels per inch [default: 96]: the physical size of PNG and PDF output, and the scale
    /// of text, lines and markers (see the module docs).
    pub dpi: Option<f64>,
}

/// The resolution the figure's layout is drawn at when no dpi is given (CSS pixels).
pub const DEFAULT_DPI: f64 = 96.0;

impl FigureOptions {
    /// Checks the sizes: each in 100..=10000 px, `x_max_m` positive and finite, `dpi` in
    /// 24..=1200.
    pub fn check(&self) -> Result<(), loci_core::ValueError> {
        if let Some(d) = self.dpi
            && !(24.0..=1200.0).contains(&d)
        {
            return Err(loci_core::ValueError::out_of_range(
                "dpi",
                d,
                "the resolution must be 24..=1200 pixels per inch",
            ));
        }
        for (name, v) in [("width_px", self.width_px), ("height_px", self.height_px)] {
            if let Some(v) = v
                && !(100..=10_000).contains(&v)
            {
                return Err(loci_core::ValueError::out_of_range(
                    name,
                    v,
                    "a figure side must be 100..=10000 px",
                ));
            }
        }
        if let Some(x) = self.x_max_m
            && !(x > 0.0 && x.is_finite())
        {
            return Err(loci_core::ValueError::out_of_range(
                "x_max_m",
                x,
                "must be a positive distance",
            ));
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
    let dpi = opts.dpi.unwrap_or(DEFAULT_DPI);
    let scale = dpi / DEFAULT_DPI;
    // The default size grows with the dpi, so the default figure keeps its inches.
    let size = (
        opts.width_px
            .unwrap_or((560.0 * panels.len().max(1) as f64 * scale).round() as u32),
        opts.height_px.unwrap_or((460.0 * scale).round() as u32),
    );
    register_font();
    match ext.as_deref() {
        Some("png") => {
            {
                let root = BitMapBackend::new(&tmp, size).into_drawing_area();
                draw(&root, title, panels, opts, scale).map_err(|e| plot_err(path, e))?;
                root.present().map_err(|e| plot_err(path, e))?;
            }
            let png = std::fs::read(&tmp).map_err(|source| EvalError::Io {
                path: tmp.clone(),
                source,
            })?;
            let png = with_png_dpi(png, dpi).map_err(|m| plot_err(path, m))?;
            std::fs::write(&tmp, png).map_err(|source| EvalError::Io {
                path: tmp.clone(),
                source,
            })?;
        }
        Some("svg") => {
            let root = SVGBackend::new(&tmp, size).into_drawing_area();
            draw(&root, title, panels, opts, scale).map_err(|e| plot_err(path, e))?;
            root.present().map_err(|e| plot_err(path, e))?;
        }
        Some("pdf") => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
                draw(&root, title, panels, opts, scale).map_err(|e| plot_err(path, e))?;
                root.present().map_err(|e| plot_err(path, e))?;
            }
            let pdf = svg_to_pdf(&svg, dpi).map_err(|m| plot_err(path, m))?;
            std::fs::write(&tmp, pdf).map_err(|source| EvalError::Io {
                path: tmp.clone(),
                source,
            })?;
        }
        _ => {
            return Err(plot_err(
                path,
                "unknown plot format: the file must end in .png, .svg or .pdf",
            ));
        }
    }
    std::fs::rename(&tmp, path).map_err(|source| EvalError::Io {
        path: path.to_owned(),
        source,
    })
}

/// `png` with a `pHYs` chunk saying `dpi` (pixels per metre, as PNG stores it) right after
/// the header, so document tools place it at its physical size.
fn with_png_dpi(mut png: Vec<u8>, dpi: f64) -> Result<Vec<u8>, String> {
    // Signature (8) + IHDR chunk (4 length + 4 type + 13 data + 4 CRC).
    const AFTER_IHDR: usize = 33;
    if png.len() < AFTER_IHDR || png.get(12..16) != Some(b"IHDR".as_slice()) {
        return Err("the PNG encoder wrote no IHDR header".into());
    }
    let per_m = (dpi / 0.0254).round() as u32;
    let mut chunk = Vec::with_capacity(21);
    chunk.extend_from_slice(&9u32.to_be_bytes());
    let body_at = chunk.len();
    chunk.extend_from_slice(b"pHYs");
    chunk.extend_from_slice(&per_m.to_be_bytes());
    chunk.extend_from_slice(&per_m.to_be_bytes());
    chunk.push(1); // unit: metre
    let crc = crc32fast::hash(&chunk[body_at..]);
    chunk.extend_from_slice(&crc.to_be_bytes());
    png.splice(AFTER_IHDR..AFTER_IHDR, chunk);
    Ok(png)
}

/// The SVG figure as a one-page PDF at `dpi`, with the embedded font.
fn svg_to_pdf(svg: &str, dpi: f64) -> Result<Vec<u8>, String> {
    use svg2pdf::usvg;
    let mut options = usvg::Options::default();
    {
        let db = options.fontdb_mut();
        db.load_font_data(FONT.to_vec());
        db.set_sans_serif_family("DejaVu Sans");
    }
    options.font_family = "DejaVu Sans".into();
    let tree = usvg::Tree::from_str(svg, &options).map_err(|e| format!("SVG for PDF: {e}"))?;
    svg2pdf::to_pdf(
        &tree,
        svg2pdf::ConversionOptions::default(),
        svg2pdf::PageOptions { dpi: dpi as f32 },
    )
    .map_err(|e| format!("PDF conversion: {e}"))
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    panels: &[Panel],
    opts: &FigureOptions,
    scale: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 18.0 * scale))?;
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
            draw_panel(area, panel, (x_min..x_max).log_scale(), x_max, scale)?;
        } else {
            draw_panel(area, panel, 0.0..x_max, x_max, scale)?;
        }
    }
    Ok(())
}

/// A length of the 96-dpi layout at `scale`, pixels (at least 1).
fn px(v: f64, scale: f64) -> u32 {
    (v * scale).round().max(1.0) as u32
}

/// Line patterns by curve index (solid, dashed, dotted, long dashes) at 96 dpi, so lines
/// that overlap stay distinguishable in print; markers differ by index too.
const DASHES: [Option<(u32, u32)>; 4] = [None, Some((9, 5)), Some((2, 4)), Some((16, 6))];

fn marker<DB: DrawingBackend>(
    i: usize,
    at: (i32, i32),
    colour: RGBColor,
    scale: f64,
) -> DynElement<'static, DB, (i32, i32)> {
    let style = colour.filled();
    let (r3, r4) = (px(3.0, scale), px(4.0, scale));
    let h = r3 as i32;
    match i % 4 {
        0 => Circle::new(at, r3, style).into_dyn(),
        1 => TriangleMarker::new(at, r4, style).into_dyn(),
        2 => Rectangle::new([(at.0 - h, at.1 - h), (at.0 + h, at.1 + h)], style).into_dyn(),
        _ => Cross::new(at, r4, colour.stroke_width(px(2.0, scale))).into_dyn(),
    }
}

fn draw_panel<DB, X>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    x_spec: X,
    x_max: f64,
    scale: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("probability mass within {} m", panel.radius_m),
            ("sans-serif", 15.0 * scale),
        )
        .margin(px(12.0, scale))
        .x_label_area_size(px(40.0, scale))
        .y_label_area_size(px(52.0, scale))
        .build_cartesian_2d(x_spec, 0.0..1.0)?;
    chart
        .configure_mesh()
        .x_desc("distance travelled (m)")
        .y_desc(format!("probability mass within {} m", panel.radius_m))
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.1}"))
        .label_style(("sans-serif", 12.0 * scale))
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
        let line = colour.stroke_width(px(2.0, scale));
        let annotated = match DASHES[i % DASHES.len()] {
            None => chart.draw_series(LineSeries::new(points.clone(), line))?,
            Some((dash, gap)) => chart.draw_series(DashedLineSeries::new(
                points.clone(),
                px(dash as f64, scale),
                px(gap as f64, scale),
                line,
            ))?,
        };
        let sample = px(22.0, scale) as i32;
        annotated.label(c.label.clone()).legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (sample, 0)], line)
                + marker::<DB>(i, (sample / 2, 0), colour, scale)
        });
        // About eight markers per curve, offset by curve so they do not sit on each other.
        let every = (points.len() / 8).max(1);
        let offset = (i * every / 4) % every;
        chart.draw_series(
            points
                .iter()
                .skip(offset)
                .step_by(every)
                .map(|&p| EmptyElement::at(p) + marker::<DB>(i, (0, 0), colour, scale)),
        )?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .legend_area_size(px(30.0, scale))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font(("sans-serif", 12.0 * scale))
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
    fn png_svg_and_pdf_are_written_and_other_formats_refused() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("c.png");
        convergence_figure(&png, "test", &panels()).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let svg = dir.path().join("c.svg");
        convergence_figure(&svg, "test", &panels()).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains("<svg") && text.contains("coarse") && text.contains("within 100 m"));
        let pdf = dir.path().join("c.pdf");
        convergence_figure(&pdf, "test", &panels()).unwrap();
        let bytes = std::fs::read(&pdf).unwrap();
        assert!(bytes.starts_with(b"%PDF-"));
        let text = String::from_utf8_lossy(&bytes);
        // 1120 × 460 px at 96 dpi = 840 × 345 pt; the text is embedded (the font subset).
        assert!(text.contains("/MediaBox [0 0 840 345]"), "{text:.400}");
        assert!(text.contains("DejaVuSans") && text.contains("/FontFile2"));
        let err = convergence_figure(&dir.path().join("c.jpg"), "t", &panels())
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains(".png, .svg or .pdf"), "{err}");
        // Nothing but the three figures is left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3);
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
            dpi: Some(300.0),
        };
        convergence_figure_with(&png, "t", &panels(), &opts).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        // IHDR: width and height, big-endian, at bytes 16..24.
        let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
        assert_eq!((w, h), (900, 300));
        // pHYs right after IHDR: 300 dpi = 11811 px per metre, unit metre.
        assert_eq!(&bytes[37..41], b"pHYs");
        assert_eq!(u32::from_be_bytes(bytes[41..45].try_into().unwrap()), 11811);
        assert_eq!(bytes[49], 1);
        let pdf = dir.path().join("c.pdf");
        convergence_figure_with(&pdf, "t", &panels(), &opts).unwrap();
        let text = String::from_utf8_lossy(&std::fs::read(&pdf).unwrap()).into_owned();
        // 900 × 300 px at 300 dpi = 3 × 1 in = 216 × 72 pt.
        assert!(text.contains("/MediaBox [0 0 216 72]"), "{text:.400}");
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
        let bad = FigureOptions {
            dpi: Some(0.0),
            ..FigureOptions::default()
        };
        let e = convergence_figure_with(&dir.path().join("x.pdf"), "t", &panels(), &bad)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("dpi = 0"), "{e}");
    }
}
