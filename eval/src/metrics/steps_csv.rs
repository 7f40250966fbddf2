//! `steps.csv`: one row per path and step (a prior row, `step = -1`, first), written from and
//! read by one column table, [`STEPS_COLUMNS`].

use super::{PathMetrics, StepRecord, bad, int, io_err, num, read};
use crate::error::EvalError;
use std::path::Path;

/// A column of `steps.csv`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Col {
    /// The path's id.
    PathId,
    /// The step (−1: the prior, before the first observation).
    Step,
    /// Distance travelled, metres.
    DistanceM,
    /// Belief mass within 25 m of the truth.
    MassWithin25,
    /// … within 50 m.
    MassWithin50,
    /// … within 100 m.
    MassWithin100,
    /// Error of the mean estimate, metres.
    ErrorMeanM,
    /// Error of the mode, metres.
    ErrorModeM,
    /// 1 when the step was observed.
    Observed,
    /// Mean estimate, metres in the map frame.
    MeanXM,
    /// See [`Col::MeanXM`].
    MeanYM,
    /// Mode, metres in the map frame.
    ModeXM,
    /// See [`Col::ModeXM`].
    ModeYM,
    /// Truth, metres in the map frame.
    TrueXM,
    /// See [`Col::TrueXM`].
    TrueYM,
    /// Mean estimate, WGS84 (derived from the metres; not read back).
    MeanLatDeg,
    /// See [`Col::MeanLatDeg`].
    MeanLonDeg,
    /// Mode, WGS84 (derived).
    ModeLatDeg,
    /// See [`Col::ModeLatDeg`].
    ModeLonDeg,
    /// Truth, WGS84 (derived).
    TrueLatDeg,
    /// See [`Col::TrueLatDeg`].
    TrueLonDeg,
    /// The pose's recorded time, seconds (empty without one).
    TimeS,
}

/// `steps.csv`'s columns in file order with their header names: the one table the writer
/// and the reader follow. Files of the layout before `time_s` (the first 21) are still read.
pub const STEPS_COLUMNS: [(Col, &str); 22] = [
    (Col::PathId, "path_id"),
    (Col::Step, "step"),
    (Col::DistanceM, "distance_m"),
    (Col::MassWithin25, "mass_within_25m"),
    (Col::MassWithin50, "mass_within_50m"),
    (Col::MassWithin100, "mass_within_100m"),
    (Col::ErrorMeanM, "error_mean_m"),
    (Col::ErrorModeM, "error_mode_m"),
    (Col::Observed, "observed"),
    (Col::MeanXM, "mean_x_m"),
    (Col::MeanYM, "mean_y_m"),
    (Col::ModeXM, "mode_x_m"),
    (Col::ModeYM, "mode_y_m"),
    (Col::TrueXM, "true_x_m"),
    (Col::TrueYM, "true_y_m"),
    (Col::MeanLatDeg, "mean_lat_deg"),
    (Col::MeanLonDeg, "mean_lon_deg"),
    (Col::ModeLatDeg, "mode_lat_deg"),
    (Col::ModeLonDeg, "mode_lon_deg"),
    (Col::TrueLatDeg, "true_lat_deg"),
    (Col::TrueLonDeg, "true_lon_deg"),
    (Col::TimeS, "time_s"),
];

/// The header of the first `n` columns.
fn steps_header(n: usize) -> String {
    let names: Vec<&str> = STEPS_COLUMNS
        .iter()
        .take(n)
        .map(|(_, name)| *name)
        .collect();
    names.join(",")
}

/// The position of column `c` in the file.
fn col(c: Col) -> usize {
    STEPS_COLUMNS
        .iter()
        .position(|(x, _)| *x == c)
        .unwrap_or(STEPS_COLUMNS.len())
}

/// `steps.csv`'s header line (without the line break).
pub(super) fn steps_header_line() -> String {
    steps_header(STEPS_COLUMNS.len())
}

/// Writes `steps.csv` (one row per path and step) atomically, the columns in the order of
/// [`STEPS_COLUMNS`]. The positions (mean, mode, truth) are written in the map frame and,
/// through `frame`, as latitude and longitude; the geographic columns are derived, so
/// reading ignores them.
pub fn write_steps_csv(
    path: &Path,
    paths: &[PathMetrics],
    frame: &loci_core::LocalFrame,
) -> Result<(), EvalError> {
    loci_core::io::write_atomically(path, |w| {
        writeln!(w, "{}", steps_header_line())?;
        for p in paths {
            write_step_rows(w, p, frame)?;
        }
        Ok(())
    })
    .map_err(io_err(path))
}

/// Writes the `steps.csv` rows of one path (its prior row first, when it has one).
pub(super) fn write_step_rows(
    w: &mut dyn std::io::Write,
    p: &PathMetrics,
    frame: &loci_core::LocalFrame,
) -> std::io::Result<()> {
    let prior = p.prior.iter().map(|r| (-1i64, r));
    let rows = p.records.iter().map(|r| (r.step as i64, r));
    for (step, r) in prior.chain(rows) {
        let geo = |q: [f64; 2]| frame.to_geo(loci_core::PointM::new(q[0], q[1]));
        let (mean, mode, truth) = (geo(r.mean_m), geo(r.mode_m), geo(r.truth_m));
        for (k, (c, _)) in STEPS_COLUMNS.iter().enumerate() {
            if k > 0 {
                w.write_all(b",")?;
            }
            match c {
                Col::PathId => write!(w, "{}", p.path_id)?,
                Col::Step => write!(w, "{step}")?,
                Col::DistanceM => write!(w, "{}", r.distance_m)?,
                Col::MassWithin25 => write!(w, "{}", r.mass_within[0])?,
                Col::MassWithin50 => write!(w, "{}", r.mass_within[1])?,
                Col::MassWithin100 => write!(w, "{}", r.mass_within[2])?,
                Col::ErrorMeanM => write!(w, "{}", r.error_mean_m)?,
                Col::ErrorModeM => write!(w, "{}", r.error_mode_m)?,
                Col::Observed => write!(w, "{}", r.observed as u8)?,
                Col::MeanXM => write!(w, "{}", r.mean_m[0])?,
                Col::MeanYM => write!(w, "{}", r.mean_m[1])?,
                Col::ModeXM => write!(w, "{}", r.mode_m[0])?,
                Col::ModeYM => write!(w, "{}", r.mode_m[1])?,
                Col::TrueXM => write!(w, "{}", r.truth_m[0])?,
                Col::TrueYM => write!(w, "{}", r.truth_m[1])?,
                Col::MeanLatDeg => write!(w, "{}", mean.lat_deg)?,
                Col::MeanLonDeg => write!(w, "{}", mean.lon_deg)?,
                Col::ModeLatDeg => write!(w, "{}", mode.lat_deg)?,
                Col::ModeLonDeg => write!(w, "{}", mode.lon_deg)?,
                Col::TrueLatDeg => write!(w, "{}", truth.lat_deg)?,
                Col::TrueLonDeg => write!(w, "{}", truth.lon_deg)?,
                Col::TimeS => {
                    if let Some(t) = r.time_s {
                        write!(w, "{t}")?;
                    }
                }
            }
        }
        writeln!(w)?;
    }
    Ok(())
}

/// Reads `steps.csv` into the paths `out` read from `paths.csv` (see [`read_results`]).
pub(super) fn read_steps_into(steps_csv: &Path, out: &mut [PathMetrics]) -> Result<(), EvalError> {
    let text = read(steps_csv)?;
    let mut lines = text.lines();
    // The current header, or the one before `time_s` was added (its rows have no times).
    let header = lines.next().unwrap_or("");
    let fields = if header == steps_header(STEPS_COLUMNS.len()) {
        STEPS_COLUMNS.len()
    } else if header == steps_header(STEPS_COLUMNS.len() - 1) {
        STEPS_COLUMNS.len() - 1
    } else {
        return Err(bad(
            steps_csv,
            1,
            format!("expected the header {}", steps_header(STEPS_COLUMNS.len())),
        ));
    };
    let mut current = 0usize;
    for (i, l) in lines.enumerate() {
        let line = i + 2;
        let f: Vec<&str> = l.split(',').collect();
        if f.len() != fields {
            return Err(bad(
                steps_csv,
                line,
                format!("{} fields, expected {fields}", f.len()),
            ));
        }
        let path_id = int(steps_csv, line, "path_id", f[col(Col::PathId)])?;
        // Rows come grouped by path, in paths.csv's order.
        if let Some(p) = out.get(current)
            && p.path_id != path_id
        {
            if p.records.len() != p.steps {
                return Err(bad(
                    steps_csv,
                    line,
                    format!(
                        "path {} has {} step rows, paths.csv says {}",
                        p.path_id,
                        p.records.len(),
                        p.steps
                    ),
                ));
            }
            current += 1;
        }
        let Some(p) = out.get_mut(current).filter(|p| p.path_id == path_id) else {
            return Err(bad(
                steps_csv,
                line,
                format!("path {path_id} is out of order or not in paths.csv"),
            ));
        };
        let record = step_row(steps_csv, line, &f)?;
        if f[col(Col::Step)] == "-1" {
            if p.prior.is_some() || !p.records.is_empty() {
                return Err(bad(
                    steps_csv,
                    line,
                    format!("path {path_id}: a prior row (step -1) after its first row"),
                ));
            }
            p.prior = Some(StepRecord { step: 0, ..record });
        } else {
            let step = int(steps_csv, line, "step", f[col(Col::Step)])?;
            if p.records.len() >= p.steps {
                return Err(bad(
                    steps_csv,
                    line,
                    format!(
                        "path {path_id} has more than the {} steps paths.csv gives",
                        p.steps
                    ),
                ));
            }
            p.records.push(StepRecord { step, ..record });
        }
    }
    if let Some(p) = out.iter().find(|p| p.records.len() != p.steps) {
        return Err(bad(
            steps_csv,
            text.lines().count(),
            format!(
                "path {} has {} step rows, paths.csv says {}",
                p.path_id,
                p.records.len(),
                p.steps
            ),
        ));
    }
    Ok(())
}

/// One row of `steps.csv` (its fields split) as a record with step 0; `line` for messages.
fn step_row(steps_csv: &Path, line: usize, f: &[&str]) -> Result<StepRecord, EvalError> {
    Ok(StepRecord {
        step: 0,
        distance_m: num(steps_csv, line, "distance_m", f[col(Col::DistanceM)])?,
        mass_within: [
            num(
                steps_csv,
                line,
                "mass_within_25m",
                f[col(Col::MassWithin25)],
            )?,
            num(
                steps_csv,
                line,
                "mass_within_50m",
                f[col(Col::MassWithin50)],
            )?,
            num(
                steps_csv,
                line,
                "mass_within_100m",
                f[col(Col::MassWithin100)],
            )?,
        ],
        error_mean_m: num(steps_csv, line, "error_mean_m", f[col(Col::ErrorMeanM)])?,
        error_mode_m: num(steps_csv, line, "error_mode_m", f[col(Col::ErrorModeM)])?,
        mean_m: [
            num(steps_csv, line, "mean_x_m", f[col(Col::MeanXM)])?,
            num(steps_csv, line, "mean_y_m", f[col(Col::MeanYM)])?,
        ],
        mode_m: [
            num(steps_csv, line, "mode_x_m", f[col(Col::ModeXM)])?,
            num(steps_csv, line, "mode_y_m", f[col(Col::ModeYM)])?,
        ],
        truth_m: [
            num(steps_csv, line, "true_x_m", f[col(Col::TrueXM)])?,
            num(steps_csv, line, "true_y_m", f[col(Col::TrueYM)])?,
        ],
        time_s: match f.get(col(Col::TimeS)) {
            None | Some(&"") => None,
            Some(t) => Some(num(steps_csv, line, "time_s", t)?),
        },
        observed: match f[col(Col::Observed)] {
            "0" => false,
            "1" => true,
            o => {
                return Err(bad(
                    steps_csv,
                    line,
                    format!("observed: {o:?} is not 0 or 1"),
                ));
            }
        },
    })
}
