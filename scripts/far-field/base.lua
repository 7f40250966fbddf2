-- Base of the far-field sensitivity runs (docs/far-field.md "Measured"): the default demo's
-- Liechtenstein map and 30 paths (`loci demo` writes them to out/demo/), `loci+far`'s
-- components — simulated image expert, MSM with the learned matcher, the far-field expert —
-- and the VLM simulator with far reports on. Each run varies what the simulator is least sure
-- of; the expert keeps its defaults (κ and the floor fit on calibration positions).
return {
  name = "far-field",
  map = "out/demo/map.lmap",
  paths = "out/demo/paths.json",
  output = "out/far-field/default",
  extractor = { type = "simulated", seed = 0, far = true },
  experts = {
    { type = "wag-sim", seed = 0 },
    { type = "msm" },
    { type = "bearing" },
  },
}
