-- Far reports that never keep a name (default: 30 % do): only the class and the bearing.
return merge(include "base.lua", {
  output = "out/far-field/unnamed",
  extractor = { type = "simulated", seed = 0, far = true, far_p_name = 0 },
})
