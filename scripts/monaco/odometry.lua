-- Odometry only: no experts.
return merge(include "../base/monaco.lua", { output = "out/monaco/odometry", experts = {} })
