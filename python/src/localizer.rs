//! `loci.Localizer`: one `loci serve` session driven by method calls.
//!
//! The Python layer sends the protocol's messages as JSON lines to `Localizer.handle`, so a
//! notebook and a robot on `loci serve --stdio` get the same answers, errors and counts from
//! the same code (loci_serve::Session); arrays come back as little-endian bytes.

use crate::map::Map;
use crate::{loci_err, loci_msg, registry_with};
use loci_config::ExperimentConfig;
use loci_serve::{Limits, Session, Template};
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use serde_json::Value;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};

/// A live localizer over one map and configuration.
#[pyclass(module = "loci._loci", frozen)]
pub struct Localizer {
    session: Mutex<Session>,
    /// The resolved configuration, as `loci print-config` prints it.
    config_json: String,
}

/// `config_json` (the experiment schema, every key optional) completed for a localizer on
/// `map`: `paths` and `output` are not used (empty when absent); `map`, when given, must name
/// the map's own file.
fn localizer_config(config_json: &str, map: &Map) -> PyResult<ExperimentConfig> {
    let mut v: Value = serde_json::from_str(config_json)
        .map_err(|e| loci_msg(format!("config: not JSON: {e}")))?;
    let Some(o) = v.as_object_mut() else {
        return Err(loci_msg(
            "config: give a dict (the schema `loci print-config` prints)",
        ));
    };
    let own = map.path.as_ref().map(|p| p.display().to_string());
    match (o.get("map"), &own) {
        (None, _) => {
            o.insert("map".into(), own.unwrap_or_default().into());
        }
        (Some(Value::String(s)), Some(p)) if s == p => {}
        (Some(given), Some(p)) => {
            return Err(loci_msg(format!(
                "config: `map` is {given}, but the Map is {p}; leave `map` out (the Map is the map)"
            )));
        }
        (Some(_), None) => {
            return Err(loci_msg(
                "config: `map` is given, but the Map was built in memory; leave `map` out",
            ));
        }
    }
    for key in ["paths", "output"] {
        o.entry(key).or_insert_with(|| Value::String(String::new()));
    }
    ExperimentConfig::from_json(&v.to_string(), "config").map_err(loci_err)
}

impl Localizer {
    fn lock(&self) -> PyResult<MutexGuard<'_, Session>> {
        self.session.lock().map_err(|_| {
            loci_msg("this localizer failed in an earlier call (a panic) and cannot be used")
        })
    }
}

#[pymethods]
impl Localizer {
    /// A localizer on `map` with the configuration `config_json` and the Python experts
    /// `experts` (name, the wrapper's callable), starting from the configuration's prior
    /// (uniform by default).
    #[new]
    #[pyo3(signature = (map, config_json, experts))]
    fn new(
        py: Python<'_>,
        map: PyRef<'_, Map>,
        config_json: &str,
        experts: Vec<(String, Py<PyAny>)>,
    ) -> PyResult<Localizer> {
        let mut config = localizer_config(config_json, &map)?;
        let registry = registry_with(&config, &experts)?;
        registry.resolve_config(&mut config).map_err(loci_err)?;
        let inner = map.inner.clone();
        let map_file = map.path.clone();
        let config_json = config.to_json_pretty();
        let session = py.detach(move || -> Result<Session, loci_serve::ServeError> {
            let template = Template::with_map(
                &config,
                inner,
                map_file.as_deref(),
                &registry,
                Limits::default(),
            )?;
            Session::new(Arc::new(template))
        });
        let session = session.map_err(loci_err)?;
        Ok(Localizer {
            session: Mutex::new(session),
            config_json,
        })
    }

    /// Handles one protocol line (`loci serve`'s messages); returns the replies as a JSON
    /// array (an `estimate` after an observation, an `error` for a bad message, which
    /// changes nothing).
    fn handle(&self, py: Python<'_>, line: &str) -> PyResult<String> {
        let line = line.to_owned();
        let replies = py.detach(|| -> PyResult<Vec<Value>> {
            let mut s = self.lock()?;
            Ok(s.handle_line(&line))
        })?;
        Ok(Value::Array(replies).to_string())
    }

    /// The belief as `(float32 little-endian bytes, rows, cols)`, row-major with row 0 the
    /// southernmost; `None` for a filter that does not give it.
    fn belief<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<Option<(Bound<'py, PyBytes>, usize, usize)>> {
        let (data, rows, cols) = py.detach(|| -> PyResult<_> {
            let mut s = self.lock()?;
            let g = s.template().grid;
            Ok((s.belief(), g.rows, g.cols))
        })?;
        Ok(data.map(|d| (PyBytes::new(py, &f32_bytes(&d)), rows, cols)))
    }

    /// The last informative observation's fused log-likelihood per cell (float32 bytes, the
    /// belief's layout; empty before the first).
    fn last_log_likelihood<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let s = self.lock()?;
        Ok(PyBytes::new(
            py,
            &f32_bytes(s.localizer().last_cell_log_likelihood()),
        ))
    }

    /// The patch centres, map metres, in the experts' patch order: float64 bytes of
    /// `[P, 2]` (x east, y north).
    fn patch_centres_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let s = self.lock()?;
        let mut out = Vec::with_capacity(s.template().patch_centres_m.len() * 16);
        for c in &s.template().patch_centres_m {
            out.extend_from_slice(&c.x.to_le_bytes());
            out.extend_from_slice(&c.y.to_le_bytes());
        }
        Ok(PyBytes::new(py, &out))
    }

    /// The filter's grid: `(rows, cols, cell_size_m, origin_x_m, origin_y_m)`; cell
    /// `(row, col)` covers `origin + (col, row)·cell_size_m` to one cell further.
    fn grid(&self) -> PyResult<(usize, usize, f64, f64, f64)> {
        let s = self.lock()?;
        let g = s.template().grid;
        Ok((g.rows, g.cols, g.cell_size_m, g.origin_m.x, g.origin_m.y))
    }

    /// Replaces the belief with one weight per cell (float32 little-endian bytes, the
    /// belief's layout; non-negative, finite, not all zero).
    fn reset_weights(&self, py: Python<'_>, weights: &[u8]) -> PyResult<()> {
        if !weights.len().is_multiple_of(4) {
            return Err(loci_msg("prior belief: the bytes are not float32 values"));
        }
        let w: Vec<f32> = weights.chunks_exact(4).map(f32_from_le).collect();
        py.detach(|| -> PyResult<()> {
            let mut s = self.lock()?;
            s.reset_weights(&w).map_err(loci_err)
        })
    }

    /// Restores a checkpoint written by this configuration (a `checkpoint` message, or
    /// `loci serve --checkpoint-every`).
    fn restore(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| -> PyResult<()> {
            let mut s = self.lock()?;
            loci_serve::checkpoint::restore(&mut s, &path).map_err(loci_err)
        })
    }

    /// The resolved configuration as JSON (what `loci print-config` prints).
    fn config(&self) -> String {
        self.config_json.clone()
    }

    /// The observation side in one line.
    fn describe(&self) -> PyResult<String> {
        let s = self.lock()?;
        Ok(s.template()
            .observers
            .as_ref()
            .map_or_else(|| "odometry only".to_owned(), |o| o.describe()))
    }
}

/// A float32 of four little-endian bytes; NaN (refused by every caller's checks) for any
/// other length.
pub(crate) fn f32_from_le(b: &[u8]) -> f32 {
    <[u8; 4]>::try_from(b).map_or(f32::NAN, f32::from_le_bytes)
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
