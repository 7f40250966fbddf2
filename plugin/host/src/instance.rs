//! Configured plugin instances and their core-trait wrappers.

use loci_core::{
    Annotation, ComponentError, Estimate, Evidence, Expert, Extractor, Filter, FilterError,
    Matcher, Observation, Panorama, PointM, TagBundle, VectorM,
};
use loci_plugin::abi::{Handle, LociBuf, LociStr, STATUS_OK, STATUS_PANIC, Status, VTable};
use loci_plugin::wire::{WireAnnotation, WireObservation, WirePanorama, WirePast, tags_of};
use std::sync::{Arc, Mutex};

pub(crate) fn peek(b: &LociBuf) -> String {
    if b.ptr.is_null() || b.len == 0 {
        return String::new();
    }
    // SAFETY: a plugin buffer of `len` initialised bytes, not yet freed.
    String::from_utf8_lossy(unsafe { std::slice::from_raw_parts(b.ptr, b.len) }).into_owned()
}

pub(crate) fn take(t: &VTable, b: LociBuf) -> String {
    let s = peek(&b);
    // SAFETY: `b` came from this table's plugin and is freed once.
    unsafe { (t.free_buf)(b) };
    s
}

pub(crate) fn lstr(s: &str) -> LociStr {
    LociStr {
        ptr: s.as_ptr(),
        len: s.len(),
    }
}

/// One configured plugin instance.
pub(crate) struct Instance {
    pub(crate) _lib: Arc<libloading::Library>,
    pub(crate) handle: Handle,
    pub(crate) table: *const VTable,
    pub(crate) name: String,
    pub(crate) describe: String,
}

// SAFETY: plugin types are `Send + Sync` (the SDK requires it of `Configure`); the handle is
// only used through the table, and filters are behind the plugin-side lock.
unsafe impl Send for Instance {}
// SAFETY: as above.
unsafe impl Sync for Instance {}

impl Instance {
    pub(crate) fn table(&self) -> &VTable {
        // SAFETY: the table is static in the library, which `_lib` keeps loaded.
        unsafe { &*self.table }
    }

    fn check(&self, status: Status) -> Result<(), ComponentError> {
        let code = status.code;
        let msg = take(self.table(), status.message);
        match code {
            STATUS_OK => Ok(()),
            STATUS_PANIC => Err(ComponentError::new(&self.name, format!("plugin {msg}"))),
            _ => Err(ComponentError::new(&self.name, msg)),
        }
    }

    fn missing(&self, entry: &str) -> ComponentError {
        ComponentError::new(&self.name, format!("plugin has no `{entry}` entry"))
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        // SAFETY: the handle is live and destroyed exactly once, here.
        unsafe { (self.table().destroy)(self.handle) };
    }
}

/// A plugin expert as an [`Expert`].
pub struct PluginExpert {
    pub(crate) i: Instance,
    pub(crate) patches: usize,
}

impl Expert for PluginExpert {
    fn name(&self) -> &str {
        &self.i.name
    }
    fn describe(&self) -> String {
        format!("{} [plugin]", self.i.describe)
    }
    fn patches(&self) -> usize {
        self.patches
    }
    fn log_likelihood(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        let f = self
            .i
            .table()
            .expert_log_likelihood
            .ok_or_else(|| self.i.missing("expert_log_likelihood"))?;
        let wire = WireObservation {
            panorama: WirePanorama::from(observation.panorama),
            annotations: observation
                .annotations
                .iter()
                .map(WireAnnotation::from)
                .collect(),
            history: observation
                .history
                .iter()
                .map(|p| WirePast {
                    metres_ago: p.metres_ago,
                    annotations: p.annotations.iter().map(WireAnnotation::from).collect(),
                })
                .collect(),
        };
        let json = serde_json::to_string(&wire)
            .map_err(|e| ComponentError::new(&self.i.name, e.to_string()))?;
        let mut informative = 0u8;
        // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
        self.i.check(unsafe {
            f(
                self.i.handle,
                lstr(&json),
                patch_ll.as_mut_ptr(),
                patch_ll.len(),
                &mut informative,
            )
        })?;
        Ok(if informative == 1 {
            Evidence::Informative
        } else {
            Evidence::Uninformative
        })
    }
}

/// A plugin extractor as an [`Extractor`].
pub struct PluginExtractor(pub(crate) Instance);

impl Extractor for PluginExtractor {
    fn name(&self) -> &str {
        &self.0.name
    }
    fn extract(&self, panorama: &Panorama) -> Result<Vec<Annotation>, ComponentError> {
        let f = self
            .0
            .table()
            .extractor_extract
            .ok_or_else(|| self.0.missing("extractor_extract"))?;
        let json = serde_json::to_string(&WirePanorama::from(panorama))
            .map_err(|e| ComponentError::new(&self.0.name, e.to_string()))?;
        let mut out = LociBuf {
            ptr: std::ptr::null_mut(),
            len: 0,
            cap: 0,
        };
        // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
        self.0
            .check(unsafe { f(self.0.handle, lstr(&json), &mut out) })?;
        let text = take(self.0.table(), out);
        let wire: Vec<WireAnnotation> = serde_json::from_str(&text).map_err(|e| {
            ComponentError::new(
                &self.0.name,
                format!("plugin returned bad annotations: {e}"),
            )
        })?;
        wire.iter()
            .enumerate()
            .map(|(i, w)| {
                w.to_annotation().ok_or_else(|| {
                    ComponentError::new(
                        &self.0.name,
                        format!(
                            "plugin returned a far annotation without a finite `bearing_deg` (annotation {i} of panorama {:?})",
                            panorama.id
                        ),
                    )
                })
            })
            .collect()
    }
}

/// A plugin matcher as a [`Matcher`]. The bundles are sent once per bundle slice (keyed by
/// its address and length) and kept by the plugin.
pub struct PluginMatcher {
    pub(crate) i: Instance,
    pub(crate) bundles_key: Mutex<Option<(usize, usize)>>,
}

impl Matcher for PluginMatcher {
    fn name(&self) -> &str {
        &self.i.name
    }
    fn score(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        self.score_at_least(annotations, bundles, 0.0, scores)
    }
    fn score_at_least(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        threshold: f32,
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        loci_core::traits::check_scores_len(
            &self.i.name,
            annotations.len(),
            bundles.len(),
            scores,
        )?;
        let t = self.i.table();
        let (set, score) = match (t.matcher_set_bundles, t.matcher_score) {
            (Some(a), Some(b)) => (a, b),
            _ => return Err(self.i.missing("matcher_score")),
        };
        let err = |e: &dyn std::fmt::Display| ComponentError::new(&self.i.name, e.to_string());
        {
            let mut key = self.bundles_key.lock().map_err(|e| err(&e))?;
            let k = (bundles.as_ptr() as usize, bundles.len());
            if *key != Some(k) {
                let wire: Vec<_> = bundles.iter().map(tags_of).collect();
                let json = serde_json::to_string(&wire).map_err(|e| err(&e))?;
                // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
                self.i.check(unsafe { set(self.i.handle, lstr(&json)) })?;
                *key = Some(k);
            }
        }
        let wire: Vec<_> = annotations.iter().map(tags_of).collect();
        let json = serde_json::to_string(&wire).map_err(|e| err(&e))?;
        // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
        self.i.check(unsafe {
            score(
                self.i.handle,
                lstr(&json),
                threshold,
                scores.as_mut_ptr(),
                scores.len(),
            )
        })
    }
}

/// A plugin filter as a [`Filter`].
pub struct PluginFilter(pub(crate) Instance);

impl Filter for PluginFilter {
    fn name(&self) -> &str {
        &self.0.name
    }
    fn predict(&mut self, odometry_m: VectorM) -> Result<(), FilterError> {
        let f = self
            .0
            .table()
            .filter_predict
            .ok_or_else(|| self.0.missing("filter_predict"))?;
        // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
        Ok(self
            .0
            .check(unsafe { f(self.0.handle, odometry_m.x, odometry_m.y) })?)
    }
    fn update(&mut self, cell_ll: &[f32]) -> Result<(), FilterError> {
        let f = self
            .0
            .table()
            .filter_update
            .ok_or_else(|| self.0.missing("filter_update"))?;
        Ok(self
            .0
            // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
            .check(unsafe { f(self.0.handle, cell_ll.as_ptr(), cell_ll.len()) })?)
    }
    fn estimate(&self) -> Result<Estimate, FilterError> {
        let f = self
            .0
            .table()
            .filter_estimate
            .ok_or_else(|| self.0.missing("filter_estimate"))?;
        let mut out = [f64::NAN; 4];
        // SAFETY: the instance's own handle; the buffer passed is ours, 4 f64 as the ABI says.
        self.0
            .check(unsafe { f(self.0.handle, out.as_mut_ptr()) })?;
        if out.iter().any(|v| !v.is_finite()) {
            return Err(ComponentError::new(
                &self.0.name,
                format!("filter_estimate returned a non-finite estimate {out:?}"),
            )
            .into());
        }
        Ok(Estimate {
            mean_m: PointM::new(out[0], out[1]),
            mode_m: PointM::new(out[2], out[3]),
        })
    }
    fn mass_within(&self, point_m: PointM, radius_m: f64) -> Result<f64, FilterError> {
        let f = self
            .0
            .table()
            .filter_mass_within
            .ok_or_else(|| self.0.missing("filter_mass_within"))?;
        // SAFETY: the instance's handle.
        let m = unsafe { f(self.0.handle, point_m.x, point_m.y, radius_m) };
        // The ABI entry returns NaN when the plugin failed or panicked.
        if !(0.0..=1.0 + 1e-6).contains(&m) {
            return Err(ComponentError::new(
                &self.0.name,
                format!(
                    "filter_mass_within({:.1}, {:.1}, r = {radius_m} m) failed (returned {m}; NaN means the plugin reported an error or panicked)",
                    point_m.x, point_m.y
                ),
            )
            .into());
        }
        Ok(m)
    }
}
