-- A fusion rule in Lua: trust the road prior only while the MSM expert has nothing to say,
-- and down-weight MSM on panoramas with a single annotation. The rule sees per-expert
-- summaries (name, informative, max_ll, mean_ll), never the patches themselves.
return merge(include "loci-road-prior.lua", {
  output = "out/helsinki/loci-fusion-rule",
  fusion = {
    rule = function(step)
      local msm = step.experts[1]
      local w = { msm = 1.0, ["road-prior"] = 0.0 }
      if not msm.informative then w["road-prior"] = 0.5 end
      if step.annotations == 1 then w.msm = 0.7 end
      return w
    end,
  },
})
