-- Ablation (paper Table III): coarse classes only, what a rasterized OSM map keeps.
return merge(include "../base/monaco.lua", {
  output = "out/monaco/coarse",
  experts = { { type = "msm", matcher = { type = "coarse" } } },
})
