//! # loci-python
//!
//! The `loci._loci` extension module behind the `loci` Python package (python/loci): maps
//! ([`map::Map`]), the live localizer ([`localizer::Localizer`], a `loci serve` session
//! driven by method calls), experts written in Python ([`expert::PyExpert`]) and whole runs
//! (`run`, and `paths` for evaluation paths).
//!
//! Key decision: **the native layer speaks JSON text and little-endian bytes, the Python
//! layer speaks dicts and numpy.** Configurations, annotations and estimates cross as the
//! JSON that `loci print-config`, the annotation JSONL and `loci serve` already define (one
//! schema, checked by the same strict parsers); arrays cross as `bytes` that
//! python/loci/__init__.py views with `numpy.frombuffer`. So this crate needs no numpy C API,
//! builds as one abi3 wheel for every CPython ≥ 3.9, and every check on untrusted input stays
//! in the Rust crates that own it.
//!
//! Threads: every call that runs the filter or the experts releases the interpreter
//! (`Python::detach`); a Python expert takes it back for its own call (`Python::attach`),
//! from whichever thread the observation side runs it on.

pub mod expert;
pub mod localizer;
pub mod map;

use pyo3::prelude::*;
use std::sync::Arc;

pyo3::create_exception!(
    _loci,
    LociError,
    pyo3::exceptions::PyException,
    "An error of LOCI-rs: bad input (named, with where it is) or a failed component."
);

/// A [`LociError`] carrying `e`'s chain.
pub(crate) fn loci_err(e: impl std::error::Error + 'static) -> PyErr {
    LociError::new_err(loci_core::error::chain(&e))
}

/// A [`LociError`] with `message`.
pub(crate) fn loci_msg(message: impl Into<String>) -> PyErr {
    LociError::new_err(message.into())
}

/// The registry of a configuration: built-ins, `LOCI_PLUGIN_PATH`, its `plugins`, then the
/// Python experts (name → the wrapper's callable).
pub(crate) fn registry_with(
    config: &loci_config::ExperimentConfig,
    experts: &[(String, Py<PyAny>)],
) -> PyResult<loci_registry::Registry> {
    let mut registry = loci_registry::Registry::new(&config.plugins).map_err(loci_err)?;
    for (name, call) in experts {
        let call = Arc::new(Python::attach(|py| call.clone_ref(py)));
        let expert_name = name.clone();
        registry
            .register_host_expert(
                name,
                &format!("python function `{name}`"),
                true,
                move |ctx| {
                    let e: Arc<dyn loci_core::Expert> = Arc::new(expert::PyExpert::new(
                        expert_name.clone(),
                        call.clone(),
                        ctx.patches.len(),
                    ));
                    Ok(e)
                },
            )
            .map_err(loci_err)?;
    }
    Ok(registry)
}

/// Runs an experiment as `loci run` does (its `map`, `paths` and `output` are needed) and
/// returns `summary.json` as JSON text; `experts` are Python experts by name.
#[pyfunction]
#[pyo3(signature = (config_json, experts))]
fn run(py: Python<'_>, config_json: &str, experts: Vec<(String, Py<PyAny>)>) -> PyResult<String> {
    let mut config =
        loci_config::ExperimentConfig::from_json(config_json, "config").map_err(loci_err)?;
    let registry = registry_with(&config, &experts)?;
    registry.resolve_config(&mut config).map_err(loci_err)?;
    let summary = py.detach(move || -> Result<String, String> {
        let map =
            loci_registry::setup::load_map(&config.map).map_err(|e| loci_core::error::chain(&e))?;
        let map = Arc::new(map);
        let set =
            loci_eval::PathSet::load(&config.paths).map_err(|e| loci_core::error::chain(&e))?;
        let out = loci_run::execute(
            &config,
            &registry,
            &map,
            &set,
            &loci_registry::Shared::default(),
            None,
            loci_run::RunOrigin {
                script: None,
                provenance: serde_json::json!({ "by": "the loci Python package" }),
            },
        )
        .map_err(|e| loci_core::error::chain(&e))?;
        serde_json::to_string(&out.summary_json).map_err(|e| e.to_string())
    });
    summary.map_err(loci_msg)
}

/// Random walks over `map`'s road graph with seeded noisy odometry, as `loci paths` makes
/// them (paper §Path Experiment Setup: σ_n = 0.141 m/√m); written to `output` (the
/// `loci-paths` JSON, atomically). Returns the number of poses.
#[pyfunction]
#[pyo3(signature = (map, output, count = 100, length_m = loci_eval::paths::DEFAULT_LENGTH_M, step_m = loci_eval::paths::DEFAULT_STEP_M, seed = 0))]
fn paths(
    py: Python<'_>,
    map: PyRef<'_, map::Map>,
    output: std::path::PathBuf,
    count: usize,
    length_m: f64,
    step_m: f64,
    seed: u64,
) -> PyResult<usize> {
    let m = map.inner.clone();
    py.detach(move || -> Result<usize, String> {
        let graph = loci_eval::RoadGraph::from_map(&m, &m.extent_m());
        let (set, _) = loci_eval::paths::random_walks_reported(
            &graph,
            m.frame(),
            &loci_eval::WalkOptions {
                count,
                length_m,
                step_m,
                turn_temperature: loci_eval::paths::DEFAULT_TURN_TEMPERATURE,
                sigma_n_m_per_sqrt_m: loci_filter_histogram::DEFAULT_SIGMA_N_M_PER_SQRT_M,
                seed,
            },
        )
        .map_err(|e| loci_core::error::chain(&e))?;
        set.save(&output).map_err(|e| loci_core::error::chain(&e))?;
        Ok(set.paths.iter().map(|p| p.positions_m.len()).sum())
    })
    .map_err(loci_msg)
}

/// The module.
#[pymodule]
fn _loci(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("LociError", m.py().get_type::<LociError>())?;
    m.add_class::<map::Map>()?;
    m.add_class::<localizer::Localizer>()?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(paths, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
