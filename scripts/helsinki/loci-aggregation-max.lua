-- Ablation: combine kept matches by their maximum instead of the paper's sum.
return merge(include "loci.lua", {
  output = "out/helsinki/loci-aggregation-max",
  experts = { { type = "msm", matcher = { type = "learned" }, aggregation = "max" } },
})
