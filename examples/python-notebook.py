# %% [markdown]
# # LOCI-rs from Python, notebook style
#
# Run it whole (`python examples/python-notebook.py [OUTPUT_DIR]` from the repository root,
# after `pip install ./python`) or cell by cell in Jupyter/VS Code (the `# %%` markers).
# It builds the bundled Helsinki map, makes two evaluation paths, evaluates the paper's MSM
# expert with and without an expert written in Python, then drives the live localizer pose
# by pose, as a robot would.
#
# What is simulated, said once: the annotations `loci.run` feeds the MSM expert come from
# the VLM simulator (the default extractor, which reads the map at the true pose), and the
# Python expert's "coarse fix" is the true pose plus 150 m of Gaussian noise — a stand-in
# for a weak cue a robot may have (a cell-tower fix). Neither is a measurement.

# %%
import json
import math
import pathlib
import sys

import numpy as np

import loci

out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "out/python-notebook")
out.mkdir(parents=True, exist_ok=True)
hmap = loci.Map.build("data/helsinki.osm.pbf", output=out / "helsinki.lmap")
path_set = loci.paths(hmap, out / "paths.json", count=2, length_m=500, seed=3)
print(hmap, "|", sum(len(p["positions_m"]) for p in path_set["paths"]), "poses")

# %% [markdown]
# ## An expert in Python
# One log-likelihood per overhead patch, in the order of `patch_centres_m()`; `None` when it
# has nothing to say. Here: a Gaussian around a coarse fix (σ = 150 m), simulated from the
# path file's truth with a fixed seed.

# %%
centres = loci.Localizer(hmap).patch_centres_m()
rng = np.random.default_rng(0)
fixes = {
    f"path{p['id']}-step{k}": np.array(xy) + rng.normal(0.0, 150.0, 2)
    for p in path_set["paths"]
    for k, xy in enumerate(p["positions_m"])
}


def coarse_fix(panorama_id, annotations):
    fix = fixes.get(panorama_id)
    if fix is None:
        return None
    d2 = ((centres - fix) ** 2).sum(axis=1)
    return -d2 / (2 * 150.0**2)


# %% [markdown]
# ## Evaluate: MSM alone, then MSM × the Python expert (the paper's metrics)

# %%
base = {"map": str(hmap.path), "paths": str(out / "paths.json")}
results = {}
for name, experts in [
    ("msm", [{"type": "msm"}]),
    ("msm+coarse-fix", [{"type": "msm"}, {"type": "coarse-fix", "weight": 0.5}]),
]:
    s = loci.run(
        {**base, "output": str(out / name), "experts": experts},
        experts={"coarse-fix": coarse_fix},
    )
    results[name] = {
        "final_error_m": s["final_error_m"]["mean"],
        "edc_100_m": s["edc_100_m"]["mean"],
        "observations": s["evaluation"]["observations"],
    }
    print(name, results[name])

# %% [markdown]
# ## Live: pose by pose, as a robot
# The localizer starts uniform; each pose gives an observation (here the Python expert
# alone) and the odometry to the next pose.

# %%
loc = loci.Localizer(hmap, {"experts": [{"type": "coarse-fix"}]}, experts={"coarse-fix": coarse_fix})
p = path_set["paths"][0]
for k, truth in enumerate(p["positions_m"]):
    e = loc.observe(f"path0-step{k}", [])
    if k % 10 == 0:
        err = math.dist((e["mean_x_m"], e["mean_y_m"]), truth)
        sd = math.sqrt(e["cov_m2"][0][0] + e["cov_m2"][1][1])
        print(f"step {k:3d}: error {err:6.1f} m, spread {sd:6.1f} m, converged {e['converged']}")
    if k < len(p["odometry_m"]):
        loc.predict(*p["odometry_m"][k])
final = loc.estimate()
np.save(out / "belief.npy", loc.belief())
loc.checkpoint(out / "session.ckpt")
results["live"] = {
    "final_error_m": math.dist((final["mean_x_m"], final["mean_y_m"]), p["positions_m"][-1]),
    "converged": final["converged"],
    "lost": final["lost"],
}
print("live", results["live"])
(out / "results.json").write_text(json.dumps(results, indent=2))
print("wrote", out / "results.json", out / "belief.npy", out / "session.ckpt")
