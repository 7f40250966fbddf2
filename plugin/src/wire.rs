//! The JSON shapes that cross the plugin boundary, and the configuration a plugin receives.

use loci_core::{
    Annotation, Confidence, Panorama, PastPanorama, PointM, SightRange, TagBundle,
    normalize_bearing_deg,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// What the host knows about the experiment, given to every plugin at `configure`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PluginContext {
    /// The landmark map file (`.lmap`) of the experiment, when there is one.
    #[serde(default)]
    pub map_path: Option<PathBuf>,
    /// Patch side, metres (experts score these patches).
    #[serde(default)]
    pub patch_side_m: Option<f64>,
    /// Patch centres in the map frame, metres, in patch index order.
    #[serde(default)]
    pub patch_centres_m: Vec<[f64; 2]>,
    /// The filter's cell grid: south-west corner, metres.
    #[serde(default)]
    pub cell_origin_m: Option<[f64; 2]>,
    /// Cell side, metres.
    #[serde(default)]
    pub cell_size_m: Option<f64>,
    /// Cell columns and rows.
    #[serde(default)]
    pub cell_cols_rows: Option<[usize; 2]>,
    /// For a filter: the id of the path it runs on (one instance per path; a seeded filter
    /// derives its per-path stream from it, as the built-in does).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_id: Option<usize>,
    /// For a filter configured with `prior = "start"` only: the path's true start, metres —
    /// an oracle input for tracking studies, recorded in `summary.json`'s
    /// `evaluation.truth_seen_by`. Absent for every other filter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_start_m: Option<[f64; 2]>,
}

impl PluginContext {
    /// Loads the map the context names; errors say what is missing or wrong, as a plugin's
    /// `configure` reports them.
    pub fn load_map(&self) -> Result<loci_core::LandmarkMap, String> {
        let path = self
            .map_path
            .as_ref()
            .ok_or("the context names no map file (`map_path`)")?;
        loci_core::LandmarkMap::load(path).map_err(|e| e.to_string())
    }

    /// The filter's cell grid of the context.
    pub fn cell_grid(&self) -> Result<loci_core::CellGrid, String> {
        let [x, y] = self
            .cell_origin_m
            .ok_or("the context has no `cell_origin_m`")?;
        let size = self.cell_size_m.ok_or("the context has no `cell_size_m`")?;
        let [cols, rows] = self
            .cell_cols_rows
            .ok_or("the context has no `cell_cols_rows`")?;
        if !(size.is_finite() && size > 0.0) || cols == 0 || rows == 0 {
            return Err(format!(
                "the context's cell grid ({cols} × {rows} cells of {size} m) is empty"
            ));
        }
        if cols.checked_mul(rows).is_none() {
            return Err(format!(
                "the context's cell grid ({cols} × {rows}) overflows"
            ));
        }
        Ok(loci_core::CellGrid::new(
            PointM::new(x, y),
            size,
            cols,
            rows,
        ))
    }

    /// The patch grid of the context (side and centres, in patch order).
    pub fn patch_grid(&self) -> Result<loci_core::PatchGrid, String> {
        let side = self
            .patch_side_m
            .ok_or("the context has no `patch_side_m`")?;
        let centres: Vec<PointM> = self
            .patch_centres_m
            .iter()
            .map(|&[x, y]| PointM::new(x, y))
            .collect();
        loci_core::PatchGrid::from_centres(centres, side).map_err(|e| e.to_string())
    }
}

/// `configure`'s argument: the context and the component's own options (the option table of
/// a Lua experiment, or `{}`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PluginConfig {
    /// The context.
    #[serde(default)]
    pub context: PluginContext,
    /// The component's options; the plugin parses them strictly.
    #[serde(default)]
    pub options: serde_json::Value,
}

impl PluginConfig {
    /// The options parsed strictly into `T` (`null` counts as `{}`).
    pub fn options<T: serde::de::DeserializeOwned>(&self) -> Result<T, String> {
        let v = if self.options.is_null() {
            serde_json::Value::Object(Default::default())
        } else {
            self.options.clone()
        };
        serde_json::from_value(v).map_err(|e| format!("options: {e}"))
    }
}

/// A tag bundle on the wire: `{"key": "value", …}`.
pub type WireTags = BTreeMap<String, String>;

/// Tags of a bundle.
pub fn tags_of(b: &TagBundle) -> WireTags {
    b.iter()
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// An annotation on the wire.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WireAnnotation {
    /// Its tags (pruned to the vocabulary on arrival).
    pub tags: WireTags,
    /// The extractor's confidence.
    #[serde(default)]
    pub confidence: Option<Confidence>,
    /// Bearing at which it is seen, degrees clockwise from north (wrapped to [0, 360) on
    /// arrival; a value that is not finite drops the bearing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bearing_deg: Option<f64>,
    /// `near` (default) or `far`; a far annotation needs a finite bearing
    /// ([`WireAnnotation::to_annotation`]).
    #[serde(default)]
    pub range: SightRange,
}

impl From<&Annotation> for WireAnnotation {
    fn from(a: &Annotation) -> Self {
        WireAnnotation {
            tags: tags_of(&a.tags),
            confidence: a.confidence,
            bearing_deg: a.bearing_deg.map(f64::from),
            range: a.range,
        }
    }
}

impl WireAnnotation {
    /// The annotation it carries, its tags pruned and its bearing normalised; `None` for a far
    /// annotation without a finite bearing (nothing can use it).
    pub fn to_annotation(&self) -> Option<Annotation> {
        let bearing_deg = self.bearing_deg.and_then(normalize_bearing_deg);
        if self.range == SightRange::Far && bearing_deg.is_none() {
            return None;
        }
        Some(Annotation {
            tags: TagBundle::pruned(self.tags.iter()),
            confidence: self.confidence,
            bearing_deg,
            range: self.range,
        })
    }
}

/// A panorama on the wire.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WirePanorama {
    /// Identifier.
    pub id: String,
    /// Image path.
    #[serde(default)]
    pub image_path: Option<PathBuf>,
    /// True position, metres: sent only to a plugin whose manifest declares it a simulator
    /// (`loci_plugin_manifest`, `"simulator": true`); absent for every other plugin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_position_m: Option<[f64; 2]>,
}

impl From<&Panorama> for WirePanorama {
    fn from(p: &Panorama) -> Self {
        WirePanorama {
            id: p.id.clone(),
            image_path: p.image_path.clone(),
            true_position_m: p.true_position_m.map(|q| [q.x, q.y]),
        }
    }
}

impl From<&WirePanorama> for Panorama {
    fn from(p: &WirePanorama) -> Self {
        Panorama {
            id: p.id.clone(),
            image_path: p.image_path.clone(),
            true_position_m: p.true_position_m.map(|[x, y]| PointM::new(x, y)),
        }
    }
}

/// An observation on the wire.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WireObservation {
    /// The panorama.
    pub panorama: WirePanorama,
    /// Its annotations.
    pub annotations: Vec<WireAnnotation>,
    /// The earlier panoramas of the path, most recent first (`Observation::history`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub history: Vec<WirePast>,
}

/// An earlier panorama on the wire.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WirePast {
    /// Metres travelled since.
    pub metres_ago: f64,
    /// Its annotations.
    pub annotations: Vec<WireAnnotation>,
}

impl WirePast {
    /// The past panorama it carries (far annotations without a finite bearing dropped); `None`
    /// when `metres_ago` is not a finite distance ≥ 0.
    pub fn to_past(&self) -> Option<PastPanorama> {
        (self.metres_ago.is_finite() && self.metres_ago >= 0.0).then(|| PastPanorama {
            metres_ago: self.metres_ago,
            annotations: self
                .annotations
                .iter()
                .filter_map(WireAnnotation::to_annotation)
                .collect(),
        })
    }
}
