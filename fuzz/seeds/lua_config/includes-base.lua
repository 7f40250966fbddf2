-- LOCI: the MSM expert with the learned correspondence classifier (shipped model).
return merge(include "../base/helsinki.lua", {
  output = "out/helsinki/loci",
  experts = { { type = "msm", matcher = { type = "learned" } } },
})
