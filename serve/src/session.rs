//! A live session: a [`Template`] built once from a configuration (map, grids, the filter's
//! factory, the observation side — shared by every session) and a [`Session`] per client,
//! each with its own belief.

use crate::ServeError;
use crate::checkpoint;
use crate::estimate::{LiveEstimate, LostTracker, estimate};
use crate::protocol::{
    DEFAULT_MAX_ANNOTATIONS, DEFAULT_MAX_LINE_BYTES, MAX_DISPLACEMENT_M, Message, PriorSpec,
    Region, error_reply,
};
use loci_config::ExperimentConfig;
use loci_core::annotations::StoredAnnotation;
use loci_core::{Annotation, CellGrid, LandmarkMap, LatLon, Panorama, PointM, VectorM};
use loci_eval::{FilterStart, Localizer, ObserveExtras, Observers};
use loci_registry::{BuildContext, Registry, Shared, SharedFilterFactory};
use std::sync::Arc;

/// Caps on what one message may carry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Longest line, bytes.
    pub max_line_bytes: usize,
    /// Most annotations per message.
    pub max_annotations: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_line_bytes: DEFAULT_MAX_LINE_BYTES,
            max_annotations: DEFAULT_MAX_ANNOTATIONS,
        }
    }
}

/// What every session of one configuration shares.
pub struct Template {
    /// The map.
    pub map: Arc<LandmarkMap>,
    /// The filter's grid.
    pub grid: CellGrid,
    /// Patch centres, map metres, in the experts' patch order.
    pub patch_centres_m: Vec<PointM>,
    /// The filter of a new session (uniform or the configured prior; never the truth).
    pub make_filter: SharedFilterFactory,
    /// The observation side (`None`: odometry only).
    pub observers: Option<Arc<Observers>>,
    /// The configuration's content hash (a checkpoint restores only into the same one).
    pub config_hash: u64,
    /// Message caps.
    pub limits: Limits,
}

impl Template {
    /// Builds everything a session needs from a resolved configuration (its `paths` and
    /// `output` are not used). A simulated extractor is left out (annotations come in the
    /// messages); a simulated expert (a component given the true position) is refused: a
    /// live localizer has no ground truth.
    pub fn build(
        config: &ExperimentConfig,
        registry: &Registry,
        limits: Limits,
    ) -> Result<Template, ServeError> {
        let map = Arc::new(loci_registry::setup::load_map(&config.map)?);
        Template::with_map(config, map, Some(&config.map), registry, limits)
    }

    /// [`Template::build`] on a map already loaded (or built in memory: `map_file` `None`;
    /// components that keep caches beside the map file then keep none); `config.map` is not
    /// read.
    pub fn with_map(
        config: &ExperimentConfig,
        map: Arc<LandmarkMap>,
        map_file: Option<&std::path::Path>,
        registry: &Registry,
        limits: Limits,
    ) -> Result<Template, ServeError> {
        let grid = loci_registry::setup::cells_of(&config.grid, &map)?;
        let patches = loci_registry::setup::patches_of(&config.grid, &map)?;
        // A simulated extractor (the default of `--observations msm`) is left out: a live
        // session's annotations come in its messages. A simulated expert is refused.
        let mut config = config.clone();
        if loci_run::truth_access(&config, registry)?.extractor {
            config.extractor = None;
        }
        let config = &config;
        let truth = loci_run::truth_access(config, registry)?;
        if truth.any() {
            return Err(ServeError::Config(
                "the configuration has a simulated expert (a component that is given the true position: oracle, wag-sim, a simulator plugin); a live localizer has no ground truth — use real components (the msm or wag expert, …)".into(),
            ));
        }
        let shared = Shared::default();
        let ctx = BuildContext::new(registry, &map, map_file, &patches, &grid, &shared);
        let inner = registry.build_filter(&config.filter, &ctx)?;
        let make_filter: SharedFilterFactory = Arc::new(move |s| {
            inner(&FilterStart {
                path_id: s.path_id,
                start_m: None,
            })
        });
        let observers = loci_run::build_observers(config, registry, &ctx)?.map(Arc::new);
        Ok(Template {
            patch_centres_m: patches.centres().to_vec(),
            map,
            grid,
            make_filter,
            observers,
            config_hash: config.content_hash(),
            limits,
        })
    }
}

/// One client's localizer.
pub struct Session {
    template: Arc<Template>,
    loc: Localizer<Arc<Observers>>,
    lost: LostTracker,
    last_id: Option<String>,
    messages: u64,
    scratch: Vec<f32>,
    before: Vec<f32>,
}

impl Session {
    /// A session with the configuration's prior (uniform by default).
    pub fn new(template: Arc<Template>) -> Result<Session, ServeError> {
        let filter = (template.make_filter)(&FilterStart {
            path_id: 0,
            start_m: None,
        })?;
        let loc = Localizer::new(filter, template.observers.clone(), template.grid.len(), 0);
        Ok(Session {
            template,
            loc,
            lost: LostTracker::default(),
            last_id: None,
            messages: 0,
            scratch: Vec::new(),
            before: Vec::new(),
        })
    }

    /// The template.
    pub fn template(&self) -> &Template {
        &self.template
    }

    /// The localizer.
    pub fn localizer(&self) -> &Localizer<Arc<Observers>> {
        &self.loc
    }

    /// Messages handled so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Handles one line; returns the lines to answer (none for `odometry`, `reset` and a
    /// written `checkpoint`). A bad line is answered with an `error` and changes nothing.
    pub fn handle_line(&mut self, line: &str) -> Vec<serde_json::Value> {
        let trimmed = line.trim();
        if trimmed.is_empty() {
            return Vec::new();
        }
        let message: Message = match serde_json::from_str(trimmed) {
            Ok(m) => m,
            Err(e) => return vec![error_reply(format!("not a message: {e}"))],
        };
        // A message counts from its own handling on (its estimate and its checkpoint
        // include it); a refused one does not count.
        self.messages += 1;
        match self.handle(message) {
            Ok(replies) => replies,
            Err(e) => {
                self.messages -= 1;
                vec![error_reply(e.to_string())]
            }
        }
    }

    /// Handles one parsed message (see [`Session::handle_line`]).
    pub fn handle(&mut self, message: Message) -> Result<Vec<serde_json::Value>, ServeError> {
        match message {
            Message::Odometry { dx_m, dy_m, .. } => {
                self.predict(dx_m, dy_m)?;
                Ok(Vec::new())
            }
            Message::Annotations { id, annotations } => {
                let e = self.observe_stored(&id, annotations)?;
                Ok(vec![to_value(&e)?])
            }
            Message::Panorama { id, path } => {
                if self
                    .template
                    .observers
                    .as_ref()
                    .is_none_or(|o| o.extractor.is_none())
                {
                    return Err(ServeError::Message(
                        "`panorama`: no extractor is configured (give --extractor vlm|ocr|…, or send `annotations`)".into(),
                    ));
                }
                let pano = Panorama {
                    id: id.clone(),
                    image_path: Some(path),
                    true_position_m: None,
                };
                let e = self.observe(pano, None)?;
                Ok(vec![to_value(&e)?])
            }
            Message::Reset { prior } => {
                self.reset(&prior)?;
                Ok(Vec::new())
            }
            Message::Checkpoint { path } => {
                checkpoint::write(self, &path)?;
                Ok(Vec::new())
            }
            Message::Estimate {} => Ok(vec![to_value(&self.estimate()?)?]),
            Message::Belief { path, top_k } => {
                Ok(vec![self.describe_belief(path.as_deref(), top_k)?])
            }
        }
    }

    /// Observes annotations as the annotation JSONL writes them (pruned to the vocabulary).
    pub fn observe_stored(
        &mut self,
        id: &str,
        annotations: Vec<StoredAnnotation>,
    ) -> Result<LiveEstimate, ServeError> {
        if annotations.len() > self.template.limits.max_annotations {
            return Err(ServeError::Message(format!(
                "`annotations`: {} annotations, more than the {} a message may carry",
                annotations.len(),
                self.template.limits.max_annotations
            )));
        }
        let (pruned, _) = StoredAnnotation::pruned(&annotations);
        let pano = Panorama {
            id: id.to_owned(),
            image_path: None,
            true_position_m: None,
        };
        self.observe(pano, Some(pruned))
    }

    /// Observes a panorama (its annotations given, or read by the configured extractor):
    /// the lost statistic is taken against the belief before the update.
    pub fn observe(
        &mut self,
        pano: Panorama,
        annotations: Option<Vec<Annotation>>,
    ) -> Result<LiveEstimate, ServeError> {
        if pano.id.len() > 1024 {
            return Err(ServeError::Message("`id` is longer than 1024 bytes".into()));
        }
        // The lost statistic needs the belief before the update only while converged.
        let converged = crate::estimate::is_converged(self.loc.filter())?;
        let had_belief = converged && self.loc.filter().log_belief(&mut self.before);
        let step = self.loc.observations();
        let done = self.loc.observe(
            &pano,
            annotations,
            ObserveExtras {
                step: Some(step),
                ..ObserveExtras::default()
            },
        )?;
        if done.informative && (had_belief || !converged) {
            self.lost
                .add(&self.before, self.loc.last_cell_log_likelihood(), converged);
        }
        self.last_id = Some(pano.id);
        self.estimate()
    }

    /// The motion update; a displacement that is not finite or longer than
    /// [`MAX_DISPLACEMENT_M`] is refused.
    pub fn predict(&mut self, dx_m: f64, dy_m: f64) -> Result<(), ServeError> {
        if !(dx_m.is_finite() && dy_m.is_finite()) || dx_m.hypot(dy_m) > MAX_DISPLACEMENT_M {
            return Err(ServeError::Message(format!(
                "`dx_m`/`dy_m` = ({}, {}): a displacement must be finite and at most {MAX_DISPLACEMENT_M} m",
                loci_core::error::number(dx_m),
                loci_core::error::number(dy_m)
            )));
        }
        // A filter that can save its state is restored when the update fails, so the belief
        // is untouched by a refused message.
        let saved = self.loc.filter().save_state();
        if let Err(e) = self.loc.predict(VectorM::new(dx_m, dy_m)) {
            if let Some(s) = saved {
                self.loc.filter_mut().restore_state(&s)?;
            }
            return Err(e.into());
        }
        Ok(())
    }

    /// The estimate now.
    pub fn estimate(&mut self) -> Result<LiveEstimate, ServeError> {
        let t = &self.template;
        let mut e = estimate(
            self.loc.filter(),
            &t.grid,
            t.map.frame(),
            &self.lost,
            &mut self.scratch,
        )?;
        e.id.clone_from(&self.last_id);
        e.observations = self.loc.observations();
        e.messages = self.messages;
        Ok(e)
    }

    /// Replaces the belief: uniform, or uniform over a circle or polygon of the map.
    pub fn reset(&mut self, prior: &PriorSpec) -> Result<(), ServeError> {
        let grid = self.template.grid;
        let frame = *self.template.map.frame();
        let inside: Box<dyn Fn(PointM) -> bool> = match prior {
            PriorSpec::Named(n) if n == "uniform" => Box::new(|_| true),
            PriorSpec::Named(n) => {
                return Err(ServeError::Message(format!(
                    "`prior`: unknown prior `{n}`; known: \"uniform\", {{\"circle\": …}}, {{\"polygon\": …}}"
                )));
            }
            PriorSpec::Region(Region::Circle {
                lat_deg,
                lon_deg,
                radius_m,
            }) => {
                let c = frame.to_local(check_latlon(*lat_deg, *lon_deg)?);
                if !(radius_m.is_finite() && *radius_m > 0.0) {
                    return Err(ServeError::Message(format!(
                        "`prior.circle.radius_m` = {}: must be a positive finite number",
                        loci_core::error::number(*radius_m)
                    )));
                }
                let r = *radius_m;
                Box::new(move |p: PointM| (p - c).norm() <= r)
            }
            PriorSpec::Region(Region::Npy { path }) => {
                let log_p = self.read_belief(path)?;
                return self.reset_to(&log_p);
            }
            PriorSpec::Region(Region::Polygon { latlon_deg }) => {
                if latlon_deg.len() < 3 || latlon_deg.len() > 10_000 {
                    return Err(ServeError::Message(
                        "`prior.polygon.latlon_deg`: 3 to 10000 corners".into(),
                    ));
                }
                let pts: Vec<PointM> = latlon_deg
                    .iter()
                    .map(|&[la, lo]| check_latlon(la, lo).map(|g| frame.to_local(g)))
                    .collect::<Result<_, _>>()?;
                Box::new(move |p: PointM| point_in_polygon(p, &pts))
            }
        };
        let log_p: Vec<f32> = (0..grid.len())
            .map(|i| {
                if inside(grid.centre(i / grid.cols, i % grid.cols)) {
                    0.0
                } else {
                    f32::NEG_INFINITY
                }
            })
            .collect();
        if log_p.iter().all(|v| *v == f32::NEG_INFINITY) {
            return Err(ServeError::Message(
                "`prior`: the region holds no cell centre of the map's grid".into(),
            ));
        }
        self.reset_to(&log_p)
    }

    /// A new filter holding `log_p` (log-probabilities per cell, up to a constant).
    fn reset_to(&mut self, log_p: &[f32]) -> Result<(), ServeError> {
        let mut filter = (self.template.make_filter)(&FilterStart {
            path_id: 0,
            start_m: None,
        })?;
        filter.set_log_belief(log_p)?;
        self.loc.replace_filter(filter);
        self.lost.clear();
        Ok(())
    }

    /// The belief as probabilities per cell, row-major (row 0 the southernmost), when the
    /// filter gives it.
    pub fn belief(&mut self) -> Option<Vec<f32>> {
        if !self.loc.filter().log_belief(&mut self.scratch) {
            return None;
        }
        Some(self.scratch.iter().map(|&lp| lp.exp()).collect())
    }

    /// The `belief` answer: the grid, the `top_k` most probable cells (centre in metres and
    /// lat/lon, probability; most probable first), and the belief written to `path` as
    /// `.npy` (rows × cols) when given.
    fn describe_belief(
        &mut self,
        path: Option<&std::path::Path>,
        top_k: Option<usize>,
    ) -> Result<serde_json::Value, ServeError> {
        let grid = self.template.grid;
        let frame = *self.template.map.frame();
        if path.is_none() && top_k.is_none() {
            return Err(ServeError::Message(
                "`belief`: give `path` (a .npy to write) or `top_k` (cells to list), or both"
                    .into(),
            ));
        }
        let k = top_k.unwrap_or(0);
        if k > 10_000 {
            return Err(ServeError::Message(format!(
                "`top_k` = {k}: at most 10000 cells"
            )));
        }
        let data = self.belief().ok_or_else(|| {
            ServeError::Message(format!(
                "`belief`: the `{}` filter does not give its belief",
                self.loc.filter().name()
            ))
        })?;
        let mut order: Vec<usize> = (0..data.len()).collect();
        let k = k.min(data.len());
        if k > 0 {
            order.select_nth_unstable_by(k - 1, |&a, &b| data[b].total_cmp(&data[a]));
            order.truncate(k);
            order.sort_by(|&a, &b| data[b].total_cmp(&data[a]).then(a.cmp(&b)));
        } else {
            order.clear();
        }
        let cells: Vec<serde_json::Value> = order
            .iter()
            .map(|&i| {
                let c = grid.centre(i / grid.cols, i % grid.cols);
                let g = frame.to_geo(c);
                serde_json::json!({
                    "row": i / grid.cols, "col": i % grid.cols,
                    "x_m": c.x, "y_m": c.y, "lat_deg": g.lat_deg, "lon_deg": g.lon_deg,
                    "probability": data[i],
                })
            })
            .collect();
        if let Some(p) = path {
            loci_expert_wag::npy::write(
                p,
                &loci_expert_wag::npy::Array2 {
                    rows: grid.rows,
                    dim: grid.cols,
                    data,
                },
            )
            .map_err(|e| ServeError::Message(format!("`belief`: {e}")))?;
        }
        Ok(serde_json::json!({
            "type": "belief",
            "path": path.map(|p| p.display().to_string()),
            "rows": grid.rows,
            "cols": grid.cols,
            "cell_size_m": grid.cell_size_m,
            "origin_x_m": grid.origin_m.x,
            "origin_y_m": grid.origin_m.y,
            "top_cells": cells,
        }))
    }

    /// A belief file (`.npy` of the grid's shape, non-negative finite weights) as
    /// log-probabilities up to a constant.
    fn read_belief(&self, path: &std::path::Path) -> Result<Vec<f32>, ServeError> {
        let grid = self.template.grid;
        let a = loci_expert_wag::npy::read(path)
            .map_err(|e| ServeError::Message(format!("`prior.npy`: {e}")))?;
        if (a.rows, a.dim) != (grid.rows, grid.cols) {
            return Err(ServeError::Message(format!(
                "`prior.npy`: {} is {} × {}, the grid {} × {}",
                path.display(),
                a.rows,
                a.dim,
                grid.rows,
                grid.cols
            )));
        }
        log_of_weights(&a.data, &format!("`prior.npy`: {}", path.display()))
    }

    /// Replaces the belief with `weights` (one per cell, row-major, row 0 the southernmost;
    /// non-negative and finite, not all zero; normalised here).
    pub fn reset_weights(&mut self, weights: &[f32]) -> Result<(), ServeError> {
        let cells = self.template.grid.len();
        if weights.len() != cells {
            return Err(ServeError::Message(format!(
                "prior belief: {} weights, the grid has {cells} cells",
                weights.len()
            )));
        }
        let log_p = log_of_weights(weights, "prior belief")?;
        self.reset_to(&log_p)
    }

    /// Parts a checkpoint holds: the lost window, the last id, the counts.
    pub(crate) fn parts(&self) -> checkpoint::SessionParts {
        checkpoint::SessionParts {
            lost: self.lost.clone(),
            last_id: self.last_id.clone(),
            messages: self.messages,
            observations: self.loc.observations(),
        }
    }

    /// Restores the parts and the filter state of a checkpoint.
    pub(crate) fn restore_parts(
        &mut self,
        parts: checkpoint::SessionParts,
        filter_state: &[u8],
    ) -> Result<(), ServeError> {
        self.loc.filter_mut().restore_state(filter_state)?;
        self.loc.set_observations(parts.observations);
        self.lost = parts.lost;
        self.last_id = parts.last_id;
        self.messages = parts.messages;
        Ok(())
    }
}

fn to_value(e: &LiveEstimate) -> Result<serde_json::Value, ServeError> {
    serde_json::to_value(e).map_err(|e| ServeError::Message(e.to_string()))
}

/// `ln w` of non-negative finite weights, not all zero; `what` names them in errors.
fn log_of_weights(weights: &[f32], what: &str) -> Result<Vec<f32>, ServeError> {
    if let Some(i) = weights.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(ServeError::Message(format!(
            "{what}: cell {i} holds {}, not a non-negative finite weight",
            weights[i]
        )));
    }
    if weights.iter().all(|v| *v == 0.0) {
        return Err(ServeError::Message(format!("{what}: every weight is zero")));
    }
    Ok(weights.iter().map(|v| v.ln()).collect())
}

fn check_latlon(lat_deg: f64, lon_deg: f64) -> Result<LatLon, ServeError> {
    if !(lat_deg.is_finite() && lon_deg.is_finite())
        || lat_deg.abs() > 90.0
        || lon_deg.abs() > 180.0
    {
        return Err(ServeError::Message(format!(
            "({}, {}) is not a latitude/longitude in degrees",
            loci_core::error::number(lat_deg),
            loci_core::error::number(lon_deg)
        )));
    }
    Ok(LatLon::new(lat_deg, lon_deg))
}

/// Even-odd rule.
fn point_in_polygon(p: PointM, poly: &[PointM]) -> bool {
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}
