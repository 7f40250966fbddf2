-- Ablation (paper Table III): coarse classes only, what a rasterized OSM map keeps.
return merge(include "../base/helsinki.lua", {
  output = "out/helsinki/coarse",
  experts = { { type = "msm", matcher = { type = "coarse" } } },
})
