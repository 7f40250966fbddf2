-- A whole experiment in one script, with a fusion rule.
local base = { map = "m.lmap", paths = "p.json", output = "out/x" }
return merge(base, {
  experts = { { type = "msm", weight = 1.0 } },
  fusion = { rule = function(step) return { msm = 1.0 } end },
})
