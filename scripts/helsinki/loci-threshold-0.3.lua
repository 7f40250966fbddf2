-- Ablation: the reference code's matching threshold (0.3) instead of the paper's 0.8.
return merge(include "loci.lua", {
  output = "out/helsinki/loci-threshold-0.3",
  experts = { { type = "msm", matcher = { type = "learned" }, threshold = 0.3 } },
})
