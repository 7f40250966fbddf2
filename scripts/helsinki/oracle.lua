-- An upper bound, not a method: a simulated position fix of σ = 50 m at every step.
return merge(include "../base/helsinki.lua", {
  output = "out/helsinki/oracle",
  experts = { { type = "oracle", sigma_m = 50 } },
})
