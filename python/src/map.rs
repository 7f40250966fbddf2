//! `loci.Map`: a landmark map, opened from an `.lmap` or built from an OpenStreetMap PBF.

use crate::{loci_err, loci_msg};
use loci_core::{LandmarkMap, LatLon, PointM};
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;

/// A landmark map (the `.lmap` of `loci map build`), shared by every localizer built on it.
#[pyclass(module = "loci._loci", frozen)]
pub struct Map {
    pub(crate) inner: Arc<LandmarkMap>,
    /// Its file, when it has one (components keep caches beside it).
    pub(crate) path: Option<PathBuf>,
}

#[pymethods]
impl Map {
    /// Opens an `.lmap` (checksum and format checked).
    #[staticmethod]
    fn open(py: Python<'_>, path: PathBuf) -> PyResult<Map> {
        let p = path.clone();
        let map = py
            .detach(move || loci_registry::setup::load_map(&p))
            .map_err(loci_err)?;
        Ok(Map {
            inner: Arc::new(map),
            path: Some(path),
        })
    }

    /// Builds the map of an `.osm.pbf` as `loci map build` does (landmarks in the file's
    /// extent grown by `margin_fraction` on each side; 10 % by default, docs/method.md) and
    /// writes it to `output` when given (atomically: a temporary file, then a rename).
    #[staticmethod]
    #[pyo3(signature = (pbf, output = None, margin_fraction = 0.1))]
    fn build(
        py: Python<'_>,
        pbf: PathBuf,
        output: Option<PathBuf>,
        margin_fraction: f64,
    ) -> PyResult<Map> {
        if !(margin_fraction.is_finite() && margin_fraction >= 0.0) {
            return Err(loci_msg(format!(
                "margin_fraction = {margin_fraction}: must be a finite number >= 0"
            )));
        }
        if let Some(o) = &output {
            loci_core::io::refuse_output_over_inputs(o, &[("the PBF", &pbf)]).map_err(loci_err)?;
        }
        let opts = loci_osm::BuildOptions {
            bbox: None,
            margin_fraction,
        };
        let (p, o) = (pbf.clone(), output.clone());
        let map = py.detach(move || -> Result<LandmarkMap, String> {
            let (map, _) =
                loci_osm::build_map(&p, &opts).map_err(|e| loci_core::error::chain(&e))?;
            if let Some(o) = &o {
                map.save(o).map_err(|e| loci_core::error::chain(&e))?;
            }
            Ok(map)
        });
        let map = map.map_err(|e| loci_msg(format!("{}: {e}", pbf.display())))?;
        Ok(Map {
            inner: Arc::new(map),
            path: output,
        })
    }

    /// The map's file (`None` for a map built in memory).
    #[getter]
    fn path(&self) -> Option<PathBuf> {
        self.path.clone()
    }

    /// Number of landmarks.
    #[getter]
    fn landmarks(&self) -> usize {
        self.inner.landmarks().len()
    }

    /// Number of distinct pruned tag bundles.
    #[getter]
    fn unique_tag_bundles(&self) -> usize {
        self.inner.bundles().len()
    }

    /// The map's metric extent `(x_min_m, y_min_m, x_max_m, y_max_m)` in the map frame
    /// (metres east and north of the map's origin).
    #[getter]
    fn extent_m(&self) -> (f64, f64, f64, f64) {
        let r = self.inner.extent_m();
        (r.min.x, r.min.y, r.max.x, r.max.y)
    }

    /// The source it was built from (the PBF's file name).
    #[getter]
    fn source(&self) -> String {
        self.inner.source().to_owned()
    }

    /// Map metres `(x_m, y_m)` of a WGS84 point.
    fn to_map_m(&self, lat_deg: f64, lon_deg: f64) -> PyResult<(f64, f64)> {
        if !(lat_deg.is_finite() && lon_deg.is_finite())
            || lat_deg.abs() > 90.0
            || lon_deg.abs() > 180.0
        {
            return Err(loci_msg(format!(
                "({lat_deg}, {lon_deg}) is not a latitude/longitude in degrees"
            )));
        }
        let p = self.inner.frame().to_local(LatLon::new(lat_deg, lon_deg));
        Ok((p.x, p.y))
    }

    /// WGS84 `(lat_deg, lon_deg)` of a point in map metres.
    fn to_latlon(&self, x_m: f64, y_m: f64) -> PyResult<(f64, f64)> {
        if !(x_m.is_finite() && y_m.is_finite()) {
            return Err(loci_msg(format!("({x_m}, {y_m}) is not a finite point")));
        }
        let g = self.inner.frame().to_geo(PointM::new(x_m, y_m));
        Ok((g.lat_deg, g.lon_deg))
    }

    fn __repr__(&self) -> String {
        format!(
            "loci.Map({}, {} landmarks{})",
            self.inner.source(),
            self.inner.landmarks().len(),
            self.path
                .as_ref()
                .map(|p| format!(", {}", p.display()))
                .unwrap_or_default()
        )
    }
}
