//! An expert written in Python: a callable registered by name (`experts={name: fn}`) and
//! fused like any expert.

use loci_core::annotations::StoredAnnotation;
use loci_core::{ComponentError, Evidence, Expert, Observation};
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use std::sync::Arc;

/// A Python expert. It calls the wrapper python/loci/__init__.py made around the user's
/// function: `call(panorama_id: str, annotations_json: str) -> bytes | None`, where the bytes
/// are the function's `[P]` array as little-endian `float32` (the wrapper checks its shape)
/// and `None` says the expert has nothing to say about this panorama.
pub struct PyExpert {
    name: String,
    call: Arc<Py<PyAny>>,
    patches: usize,
}

impl PyExpert {
    /// An expert `name` over `patches` patches.
    pub fn new(name: String, call: Arc<Py<PyAny>>, patches: usize) -> PyExpert {
        PyExpert {
            name,
            call,
            patches,
        }
    }
}

impl Expert for PyExpert {
    fn name(&self) -> &str {
        &self.name
    }

    fn describe(&self) -> String {
        format!("{} (python)", self.name)
    }

    fn patches(&self) -> usize {
        self.patches
    }

    /// Calls the function; its answer must hold one value per patch, each finite or −∞, not
    /// all −∞. An exception is this expert's error (with the Python message).
    fn log_likelihood(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        let err = |m: String| ComponentError::new(self.name.clone(), m);
        let stored: Vec<StoredAnnotation> = observation
            .annotations
            .iter()
            .map(StoredAnnotation::from)
            .collect();
        let json = serde_json::to_string(&stored).map_err(|e| err(e.to_string()))?;
        let id = observation.panorama.id.as_str();
        let answer: Option<Vec<u8>> = Python::attach(|py| {
            let r = self
                .call
                .call1(py, (id, json))
                .map_err(|e| err(format!("the Python function raised {e}")))?;
            if r.is_none(py) {
                return Ok(None);
            }
            let b = r.bind(py).cast::<PyBytes>().map_err(|_| {
                err("the wrapper's answer is not bytes (call experts through loci.Localizer or loci.run)".into())
            })?;
            Ok::<_, ComponentError>(Some(b.as_bytes().to_vec()))
        })?;
        let Some(bytes) = answer else {
            return Ok(Evidence::Uninformative);
        };
        if bytes.len() != patch_ll.len() * 4 || patch_ll.len() != self.patches {
            return Err(err(format!(
                "panorama `{id}`: {} values for {} patches",
                bytes.len() / 4,
                self.patches
            )));
        }
        for (i, (out, b)) in patch_ll.iter_mut().zip(bytes.chunks_exact(4)).enumerate() {
            let v = crate::localizer::f32_from_le(b);
            if v.is_nan() || v == f32::INFINITY {
                return Err(err(format!(
                    "panorama `{id}`: patch {i} has log-likelihood {v}; give finite values or -inf"
                )));
            }
            *out = v;
        }
        if patch_ll.iter().all(|v| *v == f32::NEG_INFINITY) {
            return Err(err(format!(
                "panorama `{id}`: every patch is -inf (return None to say nothing)"
            )));
        }
        Ok(Evidence::Informative)
    }
}
