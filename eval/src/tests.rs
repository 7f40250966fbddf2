use crate::paths::walks::walk_vertices;
use crate::paths::*;
use crate::roads::RoadGraph;
use crate::runner::{FilterStart, Observers, TruthAccess, run_paths};
use loci_core::{
    CellGrid, Filter, GeoBox, Geometry, LandmarkInput, LandmarkMap, LatLon, LocalFrame, OsmKind,
    OsmRef, PointM, RectM, TagBundle,
};
use loci_filter_histogram::{HistogramFilter, HistogramOptions, Prior};
use rand::SeedableRng;
use std::io::Write;

fn frame() -> LocalFrame {
    LocalFrame::new(LatLon::new(60.17, 24.94))
}

/// A map whose roads form an n×n lattice of `block_m` blocks, one way per lattice line.
fn lattice_map(n: usize, block_m: f64) -> LandmarkMap {
    let mut inputs = Vec::new();
    let size = n as f64 * block_m;
    for i in 0..=n {
        let t = i as f64 * block_m;
        let line = |horizontal: bool| -> Vec<PointM> {
            (0..=n)
                .map(|j| {
                    let s = j as f64 * block_m;
                    if horizontal {
                        PointM::new(s, t)
                    } else {
                        PointM::new(t, s)
                    }
                })
                .collect()
        };
        for (k, horizontal) in [false, true].into_iter().enumerate() {
            inputs.push(LandmarkInput {
                osm: OsmRef {
                    kind: OsmKind::Way,
                    id: (2 * i + k) as i64,
                },
                geometry: Geometry::Polyline(line(horizontal)),
                tags: TagBundle::pruned([("highway", "residential")]),
            });
        }
    }
    let f = frame();
    LandmarkMap::new(
        f,
        GeoBox {
            west_deg: 24.9,
            south_deg: 60.1,
            east_deg: 25.0,
            north_deg: 60.2,
        },
        // A 300 m margin keeps beliefs near the outer roads off the grid edge.
        RectM::new(
            PointM::new(-300.0, -300.0),
            PointM::new(size + 300.0, size + 300.0),
        ),
        "lattice".into(),
        inputs,
    )
}

#[test]
fn road_graph_joins_ways_at_shared_vertices() {
    let m = lattice_map(4, 100.0);
    let g = RoadGraph::from_map(&m, &m.extent_m());
    assert_eq!(g.len(), 25);
    // Interior vertices have degree 4, corners 2.
    let deg4 = g.adjacency.iter().filter(|a| a.len() == 4).count();
    assert_eq!(deg4, 9);
    assert!((g.total_length_m() - 2.0 * 5.0 * 400.0).abs() < 1e-9);
    assert_eq!(g.largest_component().len(), 25);
}

#[test]
fn random_walks_are_spaced_long_deterministic_and_avoid_revisits() {
    let m = lattice_map(20, 100.0);
    let g = RoadGraph::from_map(&m, &m.extent_m());
    let opts = WalkOptions {
        count: 8,
        length_m: 1500.0,
        step_m: 10.0,
        seed: 3,
        ..Default::default()
    };
    let set = random_walks(&g, &frame(), &opts).unwrap();
    assert_eq!(set.paths.len(), 8);
    for p in &set.paths {
        assert_eq!(p.positions_m.len(), 151, "one pose every 10 m over 1500 m");
        assert_eq!(p.odometry_m.len(), 150);
        for k in 0..150 {
            let d = p.step_length_m(k);
            // Exactly 10 m along straight stretches, shorter across a turn.
            assert!(d <= 10.0 + 1e-9 && d > 7.0, "step {k}: {d}");
        }
        assert!(
            p.positions_m
                .iter()
                .all(|q| m.extent_m().contains(PointM::new(q[0], q[1])))
        );
    }
    assert_eq!(set, random_walks(&g, &frame(), &opts).unwrap());
    // On a 21×21 lattice a 1.5 km walk never needs to revisit a vertex.
    let comp = g.largest_component();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for _ in 0..20 {
        let seq = walk_vertices(&g, &comp, 1500.0, 0.1, &mut rng).unwrap();
        let mut u = seq.clone();
        u.sort();
        u.dedup();
        assert_eq!(u.len(), seq.len(), "walk revisited a vertex: {seq:?}");
    }
}

#[test]
fn walks_back_out_of_dead_ends_and_are_dropped_when_too_long_for_the_roads() {
    // A 5×5 lattice of 100 m holds 4 km of road: 3 km walks exist only as winding simple
    // paths, so most starts back up out of dead ends; 8 km walks cannot exist at all.
    let m = lattice_map(4, 100.0);
    let g = RoadGraph::from_map(&m, &m.extent_m());
    let opts = WalkOptions {
        count: 6,
        length_m: 1500.0,
        step_m: 10.0,
        seed: 1,
        ..Default::default()
    };
    let (set, report) = random_walks_reported(&g, &frame(), &opts).unwrap();
    assert_eq!(report.produced + report.dropped, 6);
    assert_eq!(set.paths.len(), report.produced);
    assert!(report.produced > 0, "{report}");
    for (i, p) in set.paths.iter().enumerate() {
        assert_eq!(p.id, i, "kept paths are numbered consecutively");
        let len: f64 = (0..p.odometry_m.len()).map(|k| p.step_length_m(k)).sum();
        assert!(len > 1400.0, "path {i} is {len} m");
    }
    assert!(report.length_m[0] > 1400.0 && report.length_m[2] <= 1500.0 + 1e-6);
    let too_long = WalkOptions {
        length_m: 8000.0,
        ..opts
    };
    let e = random_walks_reported(&g, &frame(), &too_long)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("4000 m of road"), "{e}");
}

#[test]
fn odometry_noise_has_the_paper_variance() {
    let pts: Vec<PointM> = (0..20_001)
        .map(|i| PointM::new(10.0 * i as f64, 0.0))
        .collect();
    let odo = noisy_odometry(&pts, 0.141, 5, 0);
    let res: Vec<f64> = odo.iter().flat_map(|o| [o[0] - 10.0, o[1]]).collect();
    let var = res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64;
    let expect = 0.141f64.powi(2) * 10.0;
    assert!((var / expect - 1.0).abs() < 0.03, "{var} vs {expect}");
    // Streams are independent of each other and reproducible.
    assert_eq!(odo, noisy_odometry(&pts, 0.141, 5, 0));
    assert_ne!(odo, noisy_odometry(&pts, 0.141, 5, 1));
}

#[test]
fn downsampling_keeps_min_spacing() {
    let pts: Vec<PointM> = (0..11).map(|i| PointM::new(2.0 * i as f64, 0.0)).collect();
    assert_eq!(downsample(&pts, 5.0), vec![0, 3, 6, 9]);
}

fn write_csv(dir: &std::path::Path, name: &str, body: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::File::create(&p)
        .unwrap()
        .write_all(body.as_bytes())
        .unwrap();
    p
}

#[test]
fn trajectory_windows_forward_and_reversed() {
    let f = frame();
    // 5 km due east, a point every 2.5 m.
    let mut body = String::from("time,lat,lon\n");
    for i in 0..=2000 {
        let g = f.to_geo(PointM::new(-2500.0 + 2.5 * i as f64, 0.0));
        body += &format!("{},{:.9},{:.9}\n", i as f64 * 0.5, g.lat_deg, g.lon_deg);
    }
    let dir = tempfile::tempdir().unwrap();
    let csv = write_csv(dir.path(), "t.csv", &body);
    let traj = read_trajectory_csv(&csv).unwrap();
    assert_eq!(traj.len(), 2001);
    assert_eq!(traj[1].time_s, Some(0.5));
    let bounds = RectM::new(PointM::new(-3000.0, -100.0), PointM::new(3000.0, 100.0));
    let opts = WindowOptions {
        count: 5,
        ..Default::default()
    };
    let set = trajectory_windows(&traj, &f, &bounds, &csv, &opts).unwrap();
    assert_eq!(set.paths.len(), 5);
    let fwd: Vec<_> = set.paths.iter().filter(|p| !p.reversed).collect();
    let rev: Vec<_> = set.paths.iter().filter(|p| p.reversed).collect();
    assert_eq!((fwd.len(), rev.len()), (3, 2));
    // Kept points are 5 or 7.5 m apart (2.5 m input, rounding decides), so a window starts
    // at the first kept point at or after its start distance.
    let max_gap = 7.5 + 1e-6;
    // The downsampled track ends at the last forward window's last pose; forward starts are
    // spread evenly over [0, total − 3000].
    let end_x = fwd[2].positions_m.last().unwrap()[0];
    let total = end_x + 2500.0;
    assert!(total > 4990.0 && total <= 5000.0 + 1e-6, "{total}");
    let span = total - 3000.0;
    for (p, x0) in fwd
        .iter()
        .zip([-2500.0, -2500.0 + span / 2.0, -2500.0 + span])
    {
        let x = p.positions_m[0][0];
        assert!(x >= x0 - 1e-3 && x < x0 + max_gap, "{x} vs {x0}");
        let len = p.length_m();
        assert!(
            len <= 3000.0 + 1e-6 && len >= 3000.0 - 2.0 * max_gap,
            "{len}"
        );
        assert!(p.positions_m[1][0] > x);
        assert!(p.source_rows.windows(2).all(|w| w[0] < w[1]));
    }
    // Reversed windows run west, starting 0 and `span` metres from the east end.
    for (p, x0) in rev.iter().zip([end_x, end_x - span]) {
        let x = p.positions_m[0][0];
        assert!(x <= x0 + 1e-3 && x > x0 - max_gap, "{x} vs {x0}");
        assert!(p.positions_m[1][0] < x);
        assert!(p.source_rows.windows(2).all(|w| w[0] > w[1]));
    }
    // Poses are the downsampled points: at least 5 m apart.
    assert!((0..fwd[0].odometry_m.len()).all(|k| fwd[0].step_length_m(k) >= 5.0 - 1e-6));
}

#[test]
fn bad_trajectories_name_the_row() {
    let dir = tempfile::tempdir().unwrap();
    let f = frame();
    let bounds = RectM::new(PointM::new(-3000.0, -3000.0), PointM::new(3000.0, 3000.0));
    let csv = write_csv(dir.path(), "bad.csv", "lat,lon\n60.17,24.94\n60.17,x\n");
    let e = read_trajectory_csv(&csv).unwrap_err().to_string();
    assert!(
        e.contains("bad.csv") && e.contains("row 2") && e.contains("lon"),
        "{e}"
    );
    let csv = write_csv(dir.path(), "hdr.csv", "y,x\n1,2\n");
    let e = read_trajectory_csv(&csv).unwrap_err().to_string();
    assert!(e.contains("row 0") && e.contains("`lat`"), "{e}");
    let csv = write_csv(dir.path(), "far.csv", "lat,lon\n60.17,24.94\n61.0,24.94\n");
    let traj = read_trajectory_csv(&csv).unwrap();
    let e = trajectory_windows(&traj, &f, &bounds, &csv, &WindowOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("row 2") && e.contains("outside the map extent"),
        "{e}"
    );
    let csv = write_csv(
        dir.path(),
        "short.csv",
        "lat,lon\n60.17,24.94\n60.171,24.94\n",
    );
    let traj = read_trajectory_csv(&csv).unwrap();
    let e = trajectory_windows(&traj, &f, &bounds, &csv, &WindowOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("shorter than"), "{e}");
}

#[test]
fn path_files_round_trip_and_are_checked_against_the_map() {
    let m = lattice_map(10, 100.0);
    let set = walks_on(&m, 2, 500.0);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("p.json");
    set.save(&file).unwrap();
    let back = PathSet::load(&file).unwrap();
    assert_eq!(back, set);
    back.check_against(m.frame(), &m.extent_m(), &file).unwrap();
    let small = RectM::new(PointM::new(0.0, 0.0), PointM::new(50.0, 50.0));
    let e = back
        .check_against(m.frame(), &small, &file)
        .unwrap_err()
        .to_string();
    assert!(e.contains("leaves the filter grid"), "{e}");
    let other = LocalFrame::new(LatLon::new(41.0, -87.0));
    assert!(back.check_against(&other, &m.extent_m(), &file).is_err());
}

#[test]
fn odometry_only_runs_track_from_a_known_start_and_stay_uniform_from_a_uniform_one() {
    let m = lattice_map(20, 100.0);
    let set = walks_on(&m, 4, 1000.0);
    let grid = CellGrid::covering(m.extent_m(), 20.0).unwrap();
    let tracked = |p: &FilterStart| -> Result<Box<dyn Filter>, loci_core::FilterError> {
        Ok(Box::new(HistogramFilter::new(
            grid,
            HistogramOptions::default(),
            Prior::Gaussian {
                centre_m: p.start_m.expect("the runner offers the start"),
                sigma_m: 20.0,
            },
        )?))
    };
    let res = run_paths(&set, grid.len(), &tracked, None, &|| {}).unwrap();
    for r in &res {
        // Dead reckoning with 0.141 m/√m noise drifts ~4.5 m over 1 km, so the mean follows
        // the truth. The belief widens: bilinear shifts of half a cell add 0.25 cell² of
        // variance per step (the paper's motion model has this numerical diffusion too), so
        // after 10 steps σ ≈ √(20² + 10·100) ≈ 37 m and ~97 % of the mass is within 100 m.
        let worst_err = r.records.iter().map(|s| s.error_mean_m).fold(0.0, f64::max);
        assert!(
            worst_err < 25.0,
            "path {}: mean error up to {worst_err} m",
            r.path_id
        );
        assert!(r.records[10].mass_within[2] > 0.9, "{:?}", r.records[10]);
        assert!(r.edc_m[2] < 0.8 * r.length_m);
    }
    let uniform = |_: &FilterStart| -> Result<Box<dyn Filter>, loci_core::FilterError> {
        Ok(Box::new(HistogramFilter::new(
            grid,
            HistogramOptions::default(),
            Prior::Uniform,
        )?))
    };
    let res = run_paths(&set, grid.len(), &uniform, None, &|| {}).unwrap();
    for r in &res {
        // Uniform over 6.76 km² (16,900 cells); a 100 m disc holds ~79 cells.
        assert!(r.records[0].mass_within[2] < 0.01);
        assert!(r.edc_m[2] > 0.95 * r.length_m);
    }
}

/// `count` random walks of `length_m` (default options) on the roads of `m`.
fn walks_on(m: &LandmarkMap, count: usize, length_m: f64) -> PathSet {
    let g = RoadGraph::from_map(m, &m.extent_m());
    random_walks(
        &g,
        m.frame(),
        &WalkOptions {
            count,
            length_m,
            ..Default::default()
        },
    )
    .unwrap()
}

/// `count` random walks of `length_m` on a 10 × 10 lattice of 100 m blocks, with 25 m cells
/// and the paper's 73 m patches at 50 % overlap.
fn small_walks(count: usize, length_m: f64) -> (PathSet, CellGrid, loci_core::PatchGrid) {
    let m = lattice_map(10, 100.0);
    let set = walks_on(&m, count, length_m);
    let grid = CellGrid::covering(m.extent_m(), 25.0).unwrap();
    let patches = loci_core::PatchGrid::lattice(m.extent_m(), 73.0, 36.5).unwrap();
    (set, grid, patches)
}

/// An expert that records, per call, whether the panorama it got carried the truth.
struct Probe {
    patches: usize,
    saw_truth: std::sync::Mutex<Vec<bool>>,
    saw_picture: std::sync::Mutex<Vec<bool>>,
}

impl loci_core::Expert for Probe {
    fn name(&self) -> &str {
        "probe"
    }
    fn patches(&self) -> usize {
        self.patches
    }
    fn log_likelihood(
        &self,
        o: &loci_core::Observation<'_>,
        _ll: &mut [f32],
    ) -> Result<loci_core::Evidence, loci_core::ComponentError> {
        self.saw_truth
            .lock()
            .unwrap()
            .push(o.panorama.true_position_m.is_some());
        self.saw_picture
            .lock()
            .unwrap()
            .push(o.panorama.image_path.is_some());
        Ok(loci_core::Evidence::Uninformative)
    }
}

#[test]
fn only_simulators_are_handed_the_truth_and_every_component_the_picture() {
    let (set, grid, patches) = small_walks(2, 200.0);
    let probe = || {
        std::sync::Arc::new(Probe {
            patches: patches.len(),
            saw_truth: Default::default(),
            saw_picture: Default::default(),
        })
    };
    let (real, sim) = (probe(), probe());
    // Pictures for the first path only.
    let images: crate::runner::PanoramaImages = (0..set.paths[0].positions_m.len())
        .map(|k| (set.paths[0].panorama_id(k), "pano.jpg".into()))
        .collect();
    let observers = Observers {
        extractor: None,
        experts: vec![real.clone(), sim.clone()],
        cells: std::sync::Arc::new(loci_core::CellPatchMap::build(&grid, &patches)),
        patches: patches.len(),
        weights: Vec::new(),
        rule: None,
        truth: TruthAccess {
            extractor: false,
            experts: vec![false, true],
        },
        images: Some(std::sync::Arc::new(images)),
    };
    let starts = std::sync::Mutex::new(Vec::new());
    let uniform = |s: &FilterStart| -> Result<Box<dyn Filter>, loci_core::FilterError> {
        starts.lock().unwrap().push(s.start_m);
        Ok(Box::new(HistogramFilter::new(
            grid,
            HistogramOptions::default(),
            Prior::Uniform,
        )?))
    };
    run_paths(&set, grid.len(), &uniform, Some(&observers), &|| {}).unwrap();
    let poses: usize = set.paths.iter().map(|p| p.positions_m.len()).sum();
    let real_saw = real.saw_truth.lock().unwrap().clone();
    let sim_saw = sim.saw_truth.lock().unwrap().clone();
    assert_eq!((real_saw.len(), sim_saw.len()), (poses, poses));
    assert!(
        real_saw.iter().all(|&t| !t),
        "a non-simulator saw the truth"
    );
    assert!(sim_saw.iter().all(|&t| t), "the simulator missed the truth");
    let pictures = real
        .saw_picture
        .lock()
        .unwrap()
        .iter()
        .filter(|&&p| p)
        .count();
    assert_eq!(pictures, set.paths[0].positions_m.len());
    // The runner offers the factory the start; the binary's gate decides who gets it.
    assert!(starts.lock().unwrap().iter().all(Option::is_some));
}

/// An expert (a simulator) that counts its calls and peaks at the true position.
struct Beacon {
    centres: Vec<loci_core::PointM>,
    sigma_m: f64,
    calls: std::sync::atomic::AtomicUsize,
}

impl loci_core::Expert for Beacon {
    fn name(&self) -> &str {
        "beacon"
    }
    fn patches(&self) -> usize {
        self.centres.len()
    }
    fn log_likelihood(
        &self,
        o: &loci_core::Observation<'_>,
        ll: &mut [f32],
    ) -> Result<loci_core::Evidence, loci_core::ComponentError> {
        self.calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let t = o.panorama.true_position_m.unwrap();
        for (v, c) in ll.iter_mut().zip(&self.centres) {
            *v = (-(c - t).norm_squared() / (2.0 * self.sigma_m * self.sigma_m)) as f32;
        }
        Ok(loci_core::Evidence::Informative)
    }
}

/// Runs together share an expert instance's answer per pose (it is called once per pose,
/// not once per run) and each run's metrics are those it gets alone, bit for bit.
#[test]
fn runs_together_share_one_instance_per_pose_and_match_their_runs_alone() {
    use crate::runner::{RunSpec, run_paths_together};
    let (set, grid, patches) = small_walks(3, 400.0);
    let beacon = |sigma_m: f64| {
        std::sync::Arc::new(Beacon {
            centres: patches.centres().to_vec(),
            sigma_m,
            calls: Default::default(),
        })
    };
    let (shared, own) = (beacon(60.0), beacon(90.0));
    let side = |experts: Vec<std::sync::Arc<dyn loci_core::Expert>>, weights: Vec<f32>| {
        let n = experts.len();
        Observers {
            extractor: None,
            experts,
            cells: std::sync::Arc::new(loci_core::CellPatchMap::build(&grid, &patches)),
            patches: patches.len(),
            weights,
            rule: None,
            truth: TruthAccess {
                extractor: false,
                experts: vec![true; n],
            },
            images: None,
        }
    };
    let a = side(vec![shared.clone()], vec![1.0]);
    let b = side(vec![shared.clone(), own.clone()], vec![0.5, 1.0]);
    let uniform = |_: &FilterStart| -> Result<Box<dyn Filter>, loci_core::FilterError> {
        Ok(Box::new(HistogramFilter::new(
            grid,
            HistogramOptions::default(),
            Prior::Uniform,
        )?))
    };
    let alone_a = run_paths(&set, grid.len(), &uniform, Some(&a), &|| {}).unwrap();
    let alone_b = run_paths(&set, grid.len(), &uniform, Some(&b), &|| {}).unwrap();
    let poses: usize = set.paths.iter().map(|p| p.positions_m.len()).sum();
    let calls = |e: &Beacon| e.calls.swap(0, std::sync::atomic::Ordering::Relaxed);
    assert_eq!((calls(&shared), calls(&own)), (2 * poses, poses));
    let spec = |o| RunSpec {
        cells: grid.len(),
        make_filter: &uniform,
        observers: Some(o),
        logger: None,
    };
    let together = run_paths_together(&set, &[spec(&a), spec(&b)], &|| {}).unwrap();
    // The shared instance answered once per pose for both runs.
    assert_eq!((calls(&shared), calls(&own)), (poses, poses));
    let ids: Vec<usize> = set.paths.iter().map(|p| p.id).collect();
    for (alone, got) in [(&alone_a, &together[0]), (&alone_b, &together[1])] {
        // In path order, as the paths were dealt to the workers and handed on.
        assert_eq!(got.iter().map(|m| m.path_id).collect::<Vec<_>>(), ids);
        assert_eq!(alone.len(), got.len());
        for (x, y) in alone.iter().zip(got) {
            assert_eq!(x.records, y.records);
            assert_eq!(x.edc_m, y.edc_m);
        }
    }
    // The two runs differ (the second has another expert), so the test can tell them apart.
    assert_ne!(together[0][0].records, together[1][0].records);
}
