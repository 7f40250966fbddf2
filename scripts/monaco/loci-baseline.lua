-- The MSM expert with the hand-written tag-similarity matcher (names, house numbers).
return merge(include "../base/monaco.lua", {
  output = "out/monaco/loci-baseline",
  experts = { { type = "msm", matcher = { type = "tag-similarity" } } },
})
