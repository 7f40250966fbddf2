-- At most one far report per panorama (default two).
return merge(include "base.lua", {
  output = "out/far-field/one-report",
  extractor = { type = "simulated", seed = 0, far = true, far_max_per_panorama = 1 },
})
