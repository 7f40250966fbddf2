//! The panoramas of a batch: a directory in the VIGOR naming or a CSV `path,lat,lon[,id]`.

use super::{BatchError, io};
use std::path::{Path, PathBuf};

/// One panorama to extract.
#[derive(Clone, Debug, PartialEq)]
pub struct PanoramaInput {
    /// Its id.
    pub id: String,
    /// The image file.
    pub path: PathBuf,
    /// Latitude, degrees, when known.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, when known.
    pub lon_deg: Option<f64>,
}

/// The panoramas of a directory in the VIGOR naming (`<id>,<lat>,<lon>,.jpg`; other image
/// files are taken with their stem as id and no position) or of a CSV file with columns
/// `path,lat,lon` and optionally `id` (header required; relative paths are relative to the
/// CSV). Sorted by id.
pub fn list_panoramas(spec: &Path) -> Result<Vec<PanoramaInput>, BatchError> {
    let mut out = if spec.is_dir() {
        panoramas_in_dir(spec)?
    } else {
        panoramas_in_csv(spec)?
    };
    if out.is_empty() {
        return Err(BatchError::Empty {
            path: spec.to_owned(),
        });
    }
    out.sort_by(|a, b| a.id.cmp(&b.id));
    Ok(out)
}

/// The pictures of directory `spec`: VIGOR names give id and position, other names the id.
fn panoramas_in_dir(spec: &Path) -> Result<Vec<PanoramaInput>, BatchError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(spec).map_err(io(spec))? {
        let p = e.map_err(io(spec))?.path();
        let ext = p
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        if !p.is_file() || !["jpg", "jpeg", "png"].contains(&ext.as_str()) {
            continue;
        }
        let stem = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let parts: Vec<&str> = stem.split(',').collect();
        let vigor = (parts.len() >= 3)
            .then(|| Some((parts[1].parse::<f64>().ok()?, parts[2].parse::<f64>().ok()?)))
            .flatten();
        out.push(match vigor {
            Some((lat, lon)) => PanoramaInput {
                id: parts[0].to_owned(),
                path: p,
                lat_deg: Some(lat),
                lon_deg: Some(lon),
            },
            None => PanoramaInput {
                id: stem,
                path: p,
                lat_deg: None,
                lon_deg: None,
            },
        });
    }
    Ok(out)
}

/// The rows of the CSV `spec` (`path,lat,lon[,id]`, header required; paths relative to it).
fn panoramas_in_csv(spec: &Path) -> Result<Vec<PanoramaInput>, BatchError> {
    let mut out = Vec::new();
    let text = std::fs::read_to_string(spec).map_err(io(spec))?;
    let base = spec.parent().unwrap_or(Path::new("."));
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let header: Vec<String> = match lines.next() {
        Some((_, h)) => h
            .split(',')
            .map(|c| c.trim().to_ascii_lowercase())
            .collect(),
        None => {
            return Err(BatchError::Empty {
                path: spec.to_owned(),
            });
        }
    };
    let col = |name: &str| header.iter().position(|c| c == name);
    let bad = |line: usize, message: String| BatchError::BadLine {
        path: spec.to_owned(),
        line,
        message,
    };
    let Some(path_col) = col("path") else {
        return Err(bad(1, format!("no `path` column in the header {header:?}")));
    };
    let (lat_col, lon_col, id_col) = (col("lat"), col("lon"), col("id"));
    for (n, l) in lines {
        let cells: Vec<&str> = l.split(',').map(str::trim).collect();
        let get = |c: Option<usize>| {
            c.and_then(|c| cells.get(c).copied())
                .filter(|s| !s.is_empty())
        };
        let Some(p) = get(Some(path_col)) else {
            return Err(bad(n + 1, "no path".into()));
        };
        let num = |c: Option<usize>, what: &str| -> Result<Option<f64>, BatchError> {
            get(c)
                .map(|s| {
                    s.parse::<f64>()
                        .map_err(|_| bad(n + 1, format!("{what} {s:?} is not a number")))
                })
                .transpose()
        };
        let path = base.join(p);
        let id = get(id_col).map(str::to_owned).unwrap_or_else(|| {
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        });
        out.push(PanoramaInput {
            id,
            path,
            lat_deg: num(lat_col, "lat")?,
            lon_deg: num(lon_col, "lon")?,
        });
    }
    Ok(out)
}
