-- Ablation: weighted log-odds of kept matches instead of the paper's sum.
return merge(include "loci.lua", {
  output = "out/helsinki/loci-aggregation-log-odds",
  experts = { { type = "msm", matcher = { type = "learned" }, aggregation = "log-odds" } },
})
