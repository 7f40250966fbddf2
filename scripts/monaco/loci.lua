-- LOCI: the MSM expert with the learned correspondence classifier (shipped model).
return merge(include "../base/monaco.lua", {
  output = "out/monaco/loci",
  experts = { { type = "msm", matcher = { type = "learned" } } },
})
