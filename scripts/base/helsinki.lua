-- Base of every Helsinki experiment: the bundled extract, the demo's 50 paths × 3 km, the
-- paper's grid and filter, the simulated VLM. Make its inputs once, from the repository root:
--   cargo run --release -- map build data/helsinki.osm.pbf -o out/helsinki/map.lmap
--   cargo run --release -- paths --map out/helsinki/map.lmap -o out/helsinki/paths.json --count 50 --length-m 3000
-- On its own it is the odometry-only baseline (no experts).
return {
  name = "helsinki",
  map = "out/helsinki/map.lmap",
  paths = "out/helsinki/paths.json",
  output = "out/helsinki/odometry",
  grid = {
    patch_side_m = 73,   -- paper §Dataset: 640 px at zoom 20
    -- cells: by default a quarter of the patch side on the patch lattice (18.25 m, each
    -- patch exactly 4 × 4 cells, as the reference; the paper says ~20 m)
  },
  filter = {
    type = "histogram",
    sigma_n_m_per_sqrt_m = 0.141,  -- paper §Approach D
    prior = "uniform",
  },
  extractor = { type = "simulated", seed = 0 },
  experts = {},
}
