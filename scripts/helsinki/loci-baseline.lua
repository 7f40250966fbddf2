-- The MSM expert with the hand-written tag-similarity matcher (names, house numbers).
return merge(include "../base/helsinki.lua", {
  output = "out/helsinki/loci-baseline",
  experts = { { type = "msm", matcher = { type = "tag-similarity" } } },
})
