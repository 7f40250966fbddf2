-- Five times the far hallucinations (0.5 per panorama instead of 0.1), the expert's floor
-- unchanged.
return merge(include "base.lua", {
  output = "out/far-field/hallucinating",
  extractor = { type = "simulated", seed = 0, far = true, far_mean_hallucinations = 0.5 },
})
