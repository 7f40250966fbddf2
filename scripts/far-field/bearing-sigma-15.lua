-- A VLM that reads bearings worse than the simulator's default (σ 15° instead of 8°), with the
-- expert still assuming κ = 52.5 (σ ≈ 7.9°): the cost of an over-confident κ.
return merge(include "base.lua", {
  output = "out/far-field/bearing-sigma-15",
  extractor = { type = "simulated", seed = 0, far = true, far_bearing_sigma_deg = 15 },
})
