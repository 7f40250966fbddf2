-- Ablation: LOCI plus the road prior of Zhou et al. (removed in the paper), tempered to
-- half weight. Needs the plugin: cargo build --release -p loci-plugin-road-prior
return merge(include "loci.lua", {
  output = "out/helsinki/loci-road-prior",
  experts = {
    { type = "msm", matcher = { type = "learned" } },
    { type = "plugin", library = "target/release/libloci_plugin_road_prior.so",
      options = { sigma_m = 15 }, weight = 0.5 },
  },
})
