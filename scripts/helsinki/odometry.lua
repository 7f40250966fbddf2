-- Odometry only: no experts.
return merge(include "../base/helsinki.lua", { output = "out/helsinki/odometry", experts = {} })
