-- Base of the Monaco experiments (a second real city; `monaco.osm.pbf` is in the PyPI sdist
-- of quackosm 0.19.0, see models/README.md):
--   loci map build monaco.osm.pbf -o out/monaco/map.lmap
--   loci paths --map out/monaco/map.lmap -o out/monaco/paths.json --count 50 --length-m 3000
-- The Helsinki base with the map swapped.
return merge(include "helsinki.lua", {
  name = "monaco",
  map = "out/monaco/map.lmap",
  paths = "out/monaco/paths.json",
  output = "out/monaco/odometry",
})
