//! Composing the pipeline by hand: the data flow of one evaluation path, step by step.
//!
//! Builds the landmark map from the bundled Helsinki extract, lays the 73 m patch grid and
//! the 20 m cell grid over it, makes one random walk, and runs the histogram filter with an
//! expert — here the oracle, a simulated position fix — showing where a new observation
//! model plugs in: an `Expert` fills one log-likelihood per patch, the patches are mapped to
//! cells by the maximum rule, the filter updates, then predicts with odometry.
//!
//! Run with `cargo run --release --example compose_an_expert`.

use loci_core::grid::DEFAULT_PATCH_SIDE_M;
use loci_core::{
    CellGrid, CellPatchMap, Evidence, Expert, Filter, Observation, Panorama, PatchGrid,
};
use loci_eval::{RoadGraph, WalkOptions, paths::random_walks};
use loci_expert_oracle::OracleExpert;
use loci_filter_histogram::{HistogramFilter, HistogramOptions, Prior};
use loci_osm::{BuildOptions, build_map};
use std::path::Path;

fn main() -> anyhow::Result<()> {
    let pbf = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/helsinki.osm.pbf");
    let (map, _) = build_map(&pbf, &BuildOptions::default())?;
    let patches = PatchGrid::lattice(
        map.extent_m(),
        DEFAULT_PATCH_SIDE_M,
        DEFAULT_PATCH_SIDE_M / 2.0,
    )?;
    // Cells of a quarter of the patch side on the patch lattice: each patch is 4 × 4 cells.
    let cells = CellGrid::on_patch_lattice(&patches)
        .ok_or_else(|| anyhow::anyhow!("the patch grid is a lattice"))?;
    let cell_of_patch = CellPatchMap::build(&cells, &patches);
    println!(
        "{} landmarks, {} patches, {} cells",
        map.landmarks().len(),
        patches.len(),
        cells.len()
    );

    let graph = RoadGraph::from_map(&map, &map.extent_m());
    let walk = WalkOptions {
        count: 1,
        length_m: 2000.0,
        ..Default::default()
    };
    let path = &random_walks(&graph, map.frame(), &walk)?.paths[0];

    // Any `Expert` goes here; the oracle stands for "a position fix with σ = 80 m".
    let expert = OracleExpert::new(&patches, 80.0)?;
    let mut filter = HistogramFilter::new(cells, HistogramOptions::default(), Prior::Uniform)?;
    let mut patch_ll = vec![0.0f32; expert.patches()];
    let mut cell_ll = vec![0.0f32; cells.len()];

    for k in 0..path.positions_m.len() {
        let truth = path.position(k);
        let pano = Panorama {
            id: format!("step{k}"),
            true_position_m: Some(truth),
            ..Default::default()
        };
        let obs = Observation {
            panorama: &pano,
            annotations: &[],
            history: &[],
        };
        if expert.log_likelihood(&obs, &mut patch_ll)? == Evidence::Informative {
            cell_of_patch.max_to_cells(&patch_ll, &mut cell_ll)?;
            filter.update(&cell_ll)?;
        }
        if k % 40 == 0 {
            let e = filter.estimate();
            println!(
                "step {k:3}: error of the mean {:6.1} m, mass within 50 m {:.3}",
                (e.mean_m - truth).norm(),
                filter.mass_within(truth, 50.0)
            );
        }
        if k + 1 < path.positions_m.len() {
            filter.predict(path.odometry(k))?;
        }
    }
    Ok(())
}
