//! # loci-rerun
//!
//! Streaming runs to Rerun: `--rerun FILE.rrd` (save) and `--rerun-connect [URL]` (a live
//! viewer) on `run`, `demo` and Lua experiments.
//!
//! Key design decision: **the run loop never waits for, or knows, Rerun.** A run hands its
//! [`loci_eval::runner::StepLogger`] to the loop; this crate implements it over a Rerun
//! stream, and without the `rerun` feature it compiles to a type with no values whose
//! `open` refuses a recording with an error that says how to get one — so the rest of the
//! workspace builds the same either way.
//!
//! Layout (entity paths), on the timelines `step` and `distance_m` (metres travelled):
//! - `map/landmarks/{points,polylines,polygons}` (static): the map landmarks in metres, batched
//!   by geometry, each labelled with its tags; `geo/landmarks` the same points in lat/lon for
//!   the map view;
//! - `{method}/paths/{id}/truth`, `/estimate` (points), `/truth_trail`, `/estimate_trail`
//!   (line strips), `/belief` (the belief as a heatmap image over the map extent, for the first
//!   `--rerun-beliefs` paths), `/annotations` (the panorama's annotations as text, each with
//!   how many landmarks it matched), `/matched_landmarks` (points at the map landmarks the
//!   annotations matched, coloured by annotation, labelled with tags and score; best 256),
//!   `/mass_within_50m`, `/mass_within_100m`, `/error_m` (scalars);
//!   `geo/{method}/paths/{id}/truth`, `/estimate` in lat/lon.
//!
//! A blueprint (the viewer's layout) goes with the recording and is re-sent as each method
//! starts: on the left one tab per method with the map, its trajectories and beliefs in
//! metres, and a lat/lon map tab; on the right the time series "probability mass within
//! 50 m", "… within 100 m" and "error of the mean (m)" over every path of every method, and
//! a tab per method with the annotations of its path 0. The viewer can still rearrange it; its "reset
//! blueprint" returns to this one.

use loci_config::LoggingConfig;

/// Errors opening or writing a recording. Each names the file or the viewer.
#[derive(Debug, thiserror::Error)]
pub enum RerunLogError {
    /// The recording file cannot be written.
    #[error("cannot write Rerun recording {path}: {message}")]
    Write {
        /// The `.rrd` file.
        path: String,
        /// What Rerun said.
        message: String,
    },
    /// The viewer cannot be reached.
    #[error("cannot connect to a Rerun viewer at {url}: {message}")]
    Connect {
        /// Its URL.
        url: String,
        /// What Rerun said.
        message: String,
    },
    /// Logging to the recording failed.
    #[error("cannot log to the Rerun recording {what}: {message}")]
    Log {
        /// The file or viewer.
        what: String,
        /// What Rerun said.
        message: String,
    },
    /// A recording was asked for from a build without the `rerun` feature.
    #[error("this loci was built without Rerun support (cargo feature `rerun`)")]
    NotBuilt,
}

/// Whether any Rerun output was asked for.
#[cfg_attr(feature = "rerun", allow(dead_code))]
fn enabled(logging: &LoggingConfig) -> bool {
    logging.rerun.is_some() || logging.rerun_connect.is_some()
}

#[cfg(feature = "rerun")]
mod imp {
    use super::RerunLogError;
    use loci_config::LoggingConfig;
    use loci_core::{CellGrid, Geometry, LandmarkMap, LocalFrame};
    use loci_eval::runner::{StepLogger, StepView};
    use std::collections::HashMap;
    use std::sync::Mutex;

    /// A recording stream (file or viewer).
    #[derive(Clone)]
    pub struct Recording {
        rec: rerun::RecordingStream,
        what: String,
        /// The methods logged so far with their path counts, in order: the blueprint's views.
        methods: std::sync::Arc<Mutex<Vec<(String, usize)>>>,
    }

    /// The most paths per method whose series the blueprint's time-series views list (the
    /// rest stay in the recording; the viewer adds them on request).
    pub const MAX_SERIES_PATHS: usize = 100;

    /// The recording's layout for `methods` (name, path count) in order; see the module docs.
    pub fn blueprint(methods: &[(String, usize)]) -> rerun::blueprint::Blueprint {
        use rerun::blueprint::{
            Blueprint, ContainerLike, Horizontal, MapView, Spatial2DView, Tabs, TextDocumentView,
            TimeSeriesView, Vertical,
        };
        let mut tabs: Vec<ContainerLike> = methods
            .iter()
            .map(|(m, _)| {
                Spatial2DView::new(format!("{m}: map, belief, trajectories (m)"))
                    .with_origin("/")
                    .with_contents(["+ /map/**".to_owned(), format!("+ /{m}/paths/**")])
                    .into()
            })
            .collect();
        tabs.push(
            MapView::new("map (lat/lon)")
                .with_origin("/geo")
                .with_contents(["+ $origin/**"])
                .into(),
        );
        let series = |leaf: &str, title: &str| -> ContainerLike {
            TimeSeriesView::new(title)
                .with_origin("/")
                .with_contents(methods.iter().flat_map(|(m, n)| {
                    (0..(*n).min(MAX_SERIES_PATHS))
                        .map(move |id| format!("+ /{m}/paths/{id}/{leaf}"))
                }))
                .into()
        };
        let mut right = vec![
            series("mass_within_50m", "probability mass within 50 m"),
            series("mass_within_100m", "probability mass within 100 m"),
            series("error_m", "error of the mean (m)"),
        ];
        let notes: Vec<ContainerLike> = methods
            .iter()
            .map(|(m, _)| {
                TextDocumentView::new(format!("{m}: annotations, path 0"))
                    .with_origin(format!("/{m}/paths/0/annotations"))
                    .into()
            })
            .collect();
        if !notes.is_empty() {
            right.push(Tabs::new(notes).into());
        }
        Blueprint::new(
            Horizontal::new([Tabs::new(tabs).into(), Vertical::new(right).into()])
                .with_column_shares([3.0f32, 2.0]),
        )
    }

    impl Recording {
        /// Opens the recording asked for, or `None`.
        pub fn open(args: &LoggingConfig) -> Result<Option<Recording>, RerunLogError> {
            if let Some(path) = &args.rerun {
                let rec = rerun::RecordingStreamBuilder::new("loci")
                    .save(path)
                    .map_err(|e| RerunLogError::Write {
                        path: path.display().to_string(),
                        message: e.to_string(),
                    })?;
                return Ok(Some(Recording {
                    rec,
                    what: path.display().to_string(),
                    methods: Default::default(),
                }));
            }
            if let Some(url) = &args.rerun_connect {
                let rec = rerun::RecordingStreamBuilder::new("loci")
                    .connect_grpc_opts(url.clone())
                    .map_err(|e| RerunLogError::Connect {
                        url: url.clone(),
                        message: e.to_string(),
                    })?;
                return Ok(Some(Recording {
                    rec,
                    what: url.clone(),
                    methods: Default::default(),
                }));
            }
            Ok(None)
        }

        /// A logging failure, naming this recording.
        fn log_error(&self, e: impl std::fmt::Display) -> RerunLogError {
            RerunLogError::Log {
                what: self.what.clone(),
                message: e.to_string(),
            }
        }

        /// Logs the map's landmarks (static).
        pub fn log_map(&self, map: &LandmarkMap) -> Result<(), RerunLogError> {
            self.log_map_inner(map).map_err(|e| self.log_error(e))
        }

        fn log_map_inner(&self, map: &LandmarkMap) -> Result<(), rerun::RecordingStreamError> {
            let label = |b: u32| -> String {
                map.bundles()[b as usize]
                    .iter()
                    .map(|(k, v)| format!("{k}={v}"))
                    .collect::<Vec<_>>()
                    .join("; ")
            };
            let (mut pts, mut pt_labels) = (Vec::new(), Vec::new());
            let (mut lines, mut line_labels) = (Vec::new(), Vec::new());
            let (mut polys, mut poly_labels) = (Vec::new(), Vec::new());
            let mut geo = Vec::new();
            for l in map.landmarks() {
                match &l.geometry {
                    Geometry::Point(p) => {
                        pts.push([p.x as f32, p.y as f32]);
                        pt_labels.push(label(l.bundle));
                        let g = map.frame().to_geo(*p);
                        geo.push((g.lat_deg, g.lon_deg));
                    }
                    Geometry::Polyline(v) => {
                        lines.push(
                            v.iter()
                                .map(|p| [p.x as f32, p.y as f32])
                                .collect::<Vec<_>>(),
                        );
                        line_labels.push(label(l.bundle));
                    }
                    Geometry::Polygons(ps) => {
                        for poly in ps {
                            polys.push(
                                poly.exterior
                                    .iter()
                                    .map(|p| [p.x as f32, p.y as f32])
                                    .collect::<Vec<_>>(),
                            );
                            poly_labels.push(label(l.bundle));
                        }
                    }
                }
            }
            let r = &self.rec;
            r.log_static(
                "map/landmarks/points",
                &rerun::Points2D::new(pts)
                    .with_labels(pt_labels)
                    .with_radii([2.0f32]),
            )?;
            r.log_static(
                "map/landmarks/polylines",
                &rerun::LineStrips2D::new(lines).with_labels(line_labels),
            )?;
            r.log_static(
                "map/landmarks/polygons",
                &rerun::LineStrips2D::new(polys).with_labels(poly_labels),
            )?;
            r.log_static("geo/landmarks", &rerun::GeoPoints::from_lat_lon(geo))?;
            Ok(())
        }

        /// A step logger for one method's run over `paths` paths; (re)sends the blueprint
        /// with this method's views added.
        pub fn logger(
            &self,
            method: &str,
            paths: usize,
            map: &LandmarkMap,
            grid: CellGrid,
            logging: &LoggingConfig,
        ) -> Result<RerunLogger, RerunLogError> {
            let layout = {
                // A poisoned lock only means another logging thread panicked: keep going.
                let mut methods = match self.methods.lock() {
                    Ok(g) => g,
                    Err(p) => p.into_inner(),
                };
                methods.retain(|(m, _)| m != method);
                methods.push((method.to_owned(), paths));
                blueprint(&methods)
            };
            layout
                .send(&self.rec, rerun::blueprint::BlueprintActivation::default())
                .map_err(|e| self.log_error(e))?;
            let beliefs = logging.rerun_beliefs;
            let frame = *map.frame();
            // Where each bundle's landmarks are (one point per landmark), for the matches.
            let mut bundle_points = vec![Vec::new(); map.bundles().len()];
            for l in map.landmarks() {
                if let Some(p) = representative_point(&l.geometry) {
                    bundle_points[l.bundle as usize].push([p.x as f32, p.y as f32]);
                }
            }
            let bundle_labels = map.bundles().iter().map(bundle_text).collect();
            // The belief image: pixel (0, 0) is the north-west cell; one pixel per cell
            // (or per block of cells on large grids), placed over the map extent.
            let block = ((grid.cols * grid.rows) as f64 / 512.0 / 512.0)
                .sqrt()
                .ceil()
                .max(1.0) as usize;
            let top = grid.origin_m.y + grid.rows as f64 * grid.cell_size_m;
            for id in 0..beliefs {
                self.rec
                    .log_static(
                        format!("{method}/paths/{id}/belief"),
                        &rerun::Transform3D::from_translation_scale(
                            [grid.origin_m.x as f32, top as f32, 0.0],
                            rerun::Scale3D::from([
                                (grid.cell_size_m * block as f64) as f32,
                                -(grid.cell_size_m * block as f64) as f32,
                                1.0,
                            ]),
                        ),
                    )
                    .map_err(|e| self.log_error(e))?;
            }
            Ok(RerunLogger {
                rec: self.rec.clone(),
                method: method.to_owned(),
                grid,
                block,
                frame,
                beliefs,
                trails: Mutex::new(HashMap::new()),
                bundle_points,
                bundle_labels,
                budget_bytes: (logging.rerun_max_mb * 1e6) as u64,
                logged_bytes: std::sync::atomic::AtomicU64::new(0),
                over_budget: std::sync::atomic::AtomicBool::new(false),
            })
        }

        /// Flushes and closes the recording, each within `CLOSE_TIMEOUT`: a viewer that is
        /// gone (or never listened) is a warning, never a stalled run. The stream is dropped
        /// on a helper thread; if its sink still blocks after the timeout, the thread is
        /// left behind (the process exits without it — every output is already written).
        pub fn finish(self) {
            let Recording { rec, what, .. } = self;
            match rec.flush_with_timeout(CLOSE_TIMEOUT) {
                Err(e) => eprintln!(
                    "warning: Rerun recording {what}: {e} (gave up after {} s)",
                    CLOSE_TIMEOUT.as_secs()
                ),
                Ok(()) => eprintln!("rerun: logged to {what}"),
            }
            let (done_tx, done_rx) = std::sync::mpsc::channel();
            let spawned = std::thread::Builder::new()
                .name("rerun-close".into())
                .spawn(move || {
                    drop(rec);
                    let _ = done_tx.send(());
                });
            if spawned.is_ok() && done_rx.recv_timeout(CLOSE_TIMEOUT).is_err() {
                eprintln!(
                    "warning: Rerun recording {what}: the connection did not close within {} s; leaving it",
                    CLOSE_TIMEOUT.as_secs()
                );
            }
        }
    }

    /// The longest a recording's final flush, and then its close, may take.
    pub const CLOSE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

    /// The true and estimated trajectories of one path so far, metres.
    type Trails = (Vec<[f32; 2]>, Vec<[f32; 2]>);

    /// Logs every step of one method's run.
    pub struct RerunLogger {
        rec: rerun::RecordingStream,
        method: String,
        grid: CellGrid,
        block: usize,
        frame: LocalFrame,
        beliefs: usize,
        trails: Mutex<HashMap<usize, Trails>>,
        /// Per bundle, a point per landmark carrying it (metres).
        bundle_points: Vec<Vec<[f32; 2]>>,
        /// Per bundle, its tags as text.
        bundle_labels: Vec<String>,
        /// The recording's size budget, bytes (`logging.rerun_max_mb`).
        budget_bytes: u64,
        /// Bytes logged so far (estimated: images, points, text).
        logged_bytes: std::sync::atomic::AtomicU64,
        /// Set once the budget is reached (warned once).
        over_budget: std::sync::atomic::AtomicBool,
    }

    impl RerunLogger {
        /// What one step adds to the recording, bytes (an estimate that errs high: the
        /// heatmap, the trails, the points and texts, and a fixed overhead per entity).
        fn step_bytes(&self, v: &StepView<'_>) -> u64 {
            let (g, b) = (&self.grid, self.block);
            let image = if v.log_belief.is_some() {
                (g.cols.div_ceil(b) * g.rows.div_ceil(b)) as u64
            } else {
                0
            };
            let trail = 16 * (v.record.step as u64 + 1);
            let texts: u64 = v
                .annotations
                .iter()
                .map(|a| 64 + a.tags.len() as u64 * 32)
                .sum();
            let matched = 48 * v.matches.len().min(MAX_MATCHED_LANDMARKS) as u64;
            image + trail + texts + matched + 2048
        }
    }

    /// Most matched landmarks drawn per step (best scores first).
    const MAX_MATCHED_LANDMARKS: usize = 256;

    /// Colours of annotations 1, 2, … (and their matched landmarks): the project's one
    /// palette, the same as the figures'.
    const PALETTE: [[u8; 3]; 8] = loci_eval::plot::PALETTE_RGB;
    /// Truth in green and the estimate in red, as in the figures' palette.
    const TRUTH_RGB: [u8; 3] = loci_eval::plot::PALETTE_RGB[2];
    const ESTIMATE_RGB: [u8; 3] = loci_eval::plot::PALETTE_RGB[0];

    fn bundle_text(b: &loci_core::TagBundle) -> String {
        b.iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join("; ")
    }

    /// A point for a landmark: the point itself, a polyline's middle vertex, a polygon's
    /// vertex mean.
    fn representative_point(g: &Geometry) -> Option<loci_core::PointM> {
        match g {
            Geometry::Point(p) => Some(*p),
            Geometry::Polyline(v) => v.get(v.len() / 2).copied(),
            Geometry::Polygons(ps) => {
                let ring = &ps.first()?.exterior;
                if ring.is_empty() {
                    return None;
                }
                let n = ring.len() as f64;
                let (x, y) = ring.iter().fold((0.0, 0.0), |(x, y), p| (x + p.x, y + p.y));
                Some(loci_core::PointM::new(x / n, y / n))
            }
        }
    }

    impl RerunLogger {
        fn heatmap(&self, log_belief: &[f32]) -> (Vec<u8>, [u32; 2]) {
            let (g, b) = (&self.grid, self.block);
            let (w, h) = (g.cols.div_ceil(b), g.rows.div_ceil(b));
            let mut px = vec![0.0f32; w * h];
            for r in 0..g.rows {
                for c in 0..g.cols {
                    let p = log_belief[r * g.cols + c].exp();
                    // Image row 0 is north.
                    let (ir, ic) = ((g.rows - 1 - r) / b, c / b);
                    let v = &mut px[ir * w + ic];
                    *v = v.max(p);
                }
            }
            let max = px.iter().copied().fold(0.0f32, f32::max);
            let bytes = px
                .iter()
                .map(|&v| {
                    if max > 0.0 {
                        (255.0 * v / max).round() as u8
                    } else {
                        0
                    }
                })
                .collect();
            (bytes, [w as u32, h as u32])
        }

        /// One line per annotation: its tags and how many landmarks it matched.
        fn annotation_lines(&self, v: &StepView<'_>) -> Vec<String> {
            v.annotations
                .iter()
                .enumerate()
                .map(|(i, a)| {
                    let mine = v.matches.iter().filter(|m| m.annotation == i);
                    let (n, best) = mine.fold((0usize, 0.0f32), |(n, b), m| {
                        (
                            n + self.bundle_points[m.bundle as usize].len(),
                            b.max(m.score),
                        )
                    });
                    let tags = bundle_text(&a.tags);
                    if n == 0 {
                        format!("{}. {tags}  (no match)", i + 1)
                    } else {
                        format!(
                            "{}. {tags}  → {n} landmarks matched (best {best:.2})",
                            i + 1
                        )
                    }
                })
                .collect()
        }

        /// The matched landmarks' points (at most [`MAX_MATCHED_LANDMARKS`]), labels and
        /// colours (one colour per annotation).
        fn matched_points(
            &self,
            v: &StepView<'_>,
        ) -> (Vec<[f32; 2]>, Vec<String>, Vec<rerun::Color>) {
            let (mut pts, mut labels, mut colors) = (Vec::new(), Vec::new(), Vec::new());
            'all: for m in v.matches {
                let [cr, cg, cb] = PALETTE[m.annotation % PALETTE.len()];
                for p in &self.bundle_points[m.bundle as usize] {
                    if pts.len() == MAX_MATCHED_LANDMARKS {
                        break 'all;
                    }
                    pts.push(*p);
                    labels.push(format!(
                        "{}. {} ({:.2})",
                        m.annotation + 1,
                        self.bundle_labels[m.bundle as usize],
                        m.score
                    ));
                    colors.push(rerun::Color::from_rgb(cr, cg, cb));
                }
            }
            (pts, labels, colors)
        }

        fn log(&self, v: &StepView<'_>) -> Result<(), rerun::RecordingStreamError> {
            let r = &self.rec;
            r.set_time_sequence("step", v.record.step as i64);
            r.set_time_sequence("distance_m", v.record.distance_m.round() as i64);
            let base = format!("{}/paths/{}", self.method, v.path_id);
            let truth = [v.truth_m.x as f32, v.truth_m.y as f32];
            let est = [v.estimate.mean_m.x as f32, v.estimate.mean_m.y as f32];
            r.log(
                format!("{base}/truth"),
                &rerun::Points2D::new([truth])
                    .with_colors([rerun::Color::from_rgb(
                        TRUTH_RGB[0],
                        TRUTH_RGB[1],
                        TRUTH_RGB[2],
                    )])
                    .with_radii([6.0f32]),
            )?;
            r.log(
                format!("{base}/estimate"),
                &rerun::Points2D::new([est])
                    .with_colors([rerun::Color::from_rgb(
                        ESTIMATE_RGB[0],
                        ESTIMATE_RGB[1],
                        ESTIMATE_RGB[2],
                    )])
                    .with_radii([6.0f32]),
            )?;
            let (tt, et) = {
                // A poisoned lock only means another logging thread panicked: keep going.
                let mut trails = match self.trails.lock() {
                    Ok(g) => g,
                    Err(p) => p.into_inner(),
                };
                let t = trails.entry(v.path_id).or_default();
                if v.record.step == 0 {
                    t.0.clear();
                    t.1.clear();
                }
                t.0.push(truth);
                t.1.push(est);
                (t.0.clone(), t.1.clone())
            };
            r.log(
                format!("{base}/truth_trail"),
                &rerun::LineStrips2D::new([tt]),
            )?;
            r.log(
                format!("{base}/estimate_trail"),
                &rerun::LineStrips2D::new([et]),
            )?;
            r.log(
                format!("{base}/mass_within_50m"),
                &rerun::Scalars::single(v.record.mass_within[1]),
            )?;
            r.log(
                format!("{base}/mass_within_100m"),
                &rerun::Scalars::single(v.record.mass_within[2]),
            )?;
            r.log(
                format!("{base}/error_m"),
                &rerun::Scalars::single(v.record.error_mean_m),
            )?;
            let text = self.annotation_lines(v);
            let (pts, labels, colors) = self.matched_points(v);
            r.log(
                format!("{base}/matched_landmarks"),
                &rerun::Points2D::new(pts)
                    .with_labels(labels)
                    .with_colors(colors)
                    .with_radii([4.0f32]),
            )?;
            r.log(
                format!("{base}/annotations"),
                &rerun::TextDocument::new(if text.is_empty() {
                    "(no annotations)".to_owned()
                } else {
                    text.join("\n")
                }),
            )?;
            let (gt, ge) = (
                self.frame.to_geo(v.truth_m),
                self.frame.to_geo(v.estimate.mean_m),
            );
            r.log(
                format!("geo/{base}/truth"),
                &rerun::GeoPoints::from_lat_lon([(gt.lat_deg, gt.lon_deg)]),
            )?;
            r.log(
                format!("geo/{base}/estimate"),
                &rerun::GeoPoints::from_lat_lon([(ge.lat_deg, ge.lon_deg)]),
            )?;
            if let Some(b) = v.log_belief {
                let (bytes, size) = self.heatmap(b);
                r.log(
                    format!("{base}/belief"),
                    &rerun::Image::from_l8(bytes, size),
                )?;
            }
            Ok(())
        }
    }

    impl StepLogger for RerunLogger {
        fn wants_belief(&self, path_id: usize) -> bool {
            path_id < self.beliefs
        }

        fn step(&self, view: &StepView<'_>) {
            use std::sync::atomic::Ordering;
            let add = self.step_bytes(view);
            let before = self.logged_bytes.fetch_add(add, Ordering::Relaxed);
            if before + add > self.budget_bytes {
                if !self.over_budget.swap(true, Ordering::Relaxed) {
                    eprintln!(
                        "warning: the Rerun recording reached its budget of {} MB (--rerun-max-mb) at path {} step {} of `{}`; later steps are not logged",
                        self.budget_bytes as f64 / 1e6,
                        view.path_id,
                        view.record.step,
                        self.method
                    );
                }
                return;
            }
            if let Err(e) = self.log(view) {
                eprintln!(
                    "warning: Rerun logging failed at path {} step {}: {e}",
                    view.path_id, view.record.step
                );
            }
        }
    }
}

#[cfg(feature = "rerun")]
pub use imp::Recording;

/// Without the `rerun` feature there is no recording; asking for one is an error that says
/// how to get it.
#[cfg(not(feature = "rerun"))]
pub enum Recording {}

#[cfg(not(feature = "rerun"))]
impl Recording {
    /// An error when Rerun output was asked for.
    pub fn open(args: &LoggingConfig) -> Result<Option<Recording>, RerunLogError> {
        if enabled(args) {
            return Err(RerunLogError::NotBuilt);
        }
        Ok(None)
    }
    /// Unreachable (no value exists).
    pub fn log_map(&self, _map: &loci_core::LandmarkMap) -> Result<(), RerunLogError> {
        match *self {}
    }
    /// Unreachable (no value exists).
    pub fn logger(
        &self,
        _method: &str,
        _paths: usize,
        _map: &loci_core::LandmarkMap,
        _grid: loci_core::CellGrid,
        _logging: &LoggingConfig,
    ) -> Result<NoLogger, RerunLogError> {
        match *self {}
    }
    /// Unreachable (no value exists).
    pub fn finish(self) {
        match self {}
    }
}

/// Stand-in logger type without the `rerun` feature.
#[cfg(not(feature = "rerun"))]
pub enum NoLogger {}

#[cfg(not(feature = "rerun"))]
impl loci_eval::runner::StepLogger for NoLogger {
    fn wants_belief(&self, _path_id: usize) -> bool {
        match *self {}
    }
    fn step(&self, _view: &loci_eval::runner::StepView<'_>) {
        match *self {}
    }
}
