"""The `loci` Python package end to end on the bundled Helsinki map (data/helsinki.osm.pbf):
maps, the live localizer, Python experts (against the built-in oracle expert), whole runs,
resets, checkpoints and bad input. Nothing here uses the network."""

import csv
import json
import math
import pathlib

import numpy as np
import pytest

import loci

ROOT = pathlib.Path(__file__).resolve().parents[2]
PBF = ROOT / "data" / "helsinki.osm.pbf"
# The built-in oracle expert's default σ (experts/oracle: DEFAULT_SIGMA_M).
ORACLE_SIGMA_M = 50.0
ESTIMATE_KEYS = {
    "type", "id", "mean_x_m", "mean_y_m", "mean_lat_deg", "mean_lon_deg", "mode_x_m",
    "mode_y_m", "cov_m2", "mass_within_25_m", "mass_within_50_m", "mass_within_100_m",
    "entropy_nats", "converged", "lost", "agreement_nats", "observations", "messages",
}


@pytest.fixture(scope="session")
def hmap(tmp_path_factory):
    return loci.Map.build(PBF, output=tmp_path_factory.mktemp("map") / "h.lmap")


@pytest.fixture(scope="session")
def hpaths(hmap, tmp_path_factory):
    out = tmp_path_factory.mktemp("paths") / "paths.json"
    return out, loci.paths(hmap, out, count=2, length_m=300, seed=7)


def truth_of(path_set):
    """Panorama id → true position (what the runner names each pose)."""
    truth = {}
    for p in path_set["paths"]:
        for k, xy in enumerate(p["positions_m"]):
            truth[f"path{p['id']}-step{k}"] = np.array(xy)
    return truth


def python_oracle(centres, truth, seen=None):
    """The oracle expert written in Python: −d²/(2σ²) per patch, d the distance from the
    patch centre to the true pose (read from the path file: a test's ground truth)."""
    k = 1.0 / (2.0 * ORACLE_SIGMA_M * ORACLE_SIGMA_M)

    def fn(panorama_id, annotations):
        if seen is not None:
            seen.append((panorama_id, annotations))
        d = centres - truth[panorama_id]
        return (-(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])) * k

    return fn


def steps(folder):
    with open(folder / "steps.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_map_build_open_and_frames(hmap, tmp_path):
    assert hmap.landmarks > 5000 and hmap.unique_tag_bundles > 1000
    again = loci.Map.open(hmap.path)
    assert (again.landmarks, again.extent_m) == (hmap.landmarks, hmap.extent_m)
    lat, lon = hmap.to_latlon(120.0, -45.0)
    assert 60.0 < lat < 60.3 and 24.8 < lon < 25.1
    x, y = hmap.to_map_m(lat, lon)
    assert abs(x - 120.0) < 1e-6 and abs(y + 45.0) < 1e-6
    with pytest.raises(loci.LociError, match="not a latitude"):
        hmap.to_map_m(91.0, 0.0)
    bad = tmp_path / "bad.lmap"
    bad.write_bytes(b"not a map")
    with pytest.raises(loci.LociError, match="bad.lmap"):
        loci.Map.open(bad)
    with pytest.raises(loci.LociError, match="nothing.osm.pbf"):
        loci.Map.build(tmp_path / "nothing.osm.pbf")
    in_memory = loci.Map.build(PBF)
    assert in_memory.path is None and in_memory.landmarks == hmap.landmarks


def test_a_new_localizer_is_uniform_and_answers_every_estimate_key(hmap):
    loc = loci.Localizer(hmap)
    e = loc.estimate()
    assert ESTIMATE_KEYS <= set(e), ESTIMATE_KEYS - set(e)
    b = loc.belief()
    g = loc.grid
    assert b.shape == (g["rows"], g["cols"]) and b.dtype == np.float64
    assert abs(b.sum() - 1.0) < 1e-12 and np.ptp(b) < 1e-9
    assert abs(e["entropy_nats"] - math.log(b.size)) < 1e-5  # float32 log-belief
    assert not e["converged"] and not e["lost"]
    # The mean of a uniform belief is the grid's centre (to the float32 belief's rounding).
    centres = loc.cell_centres_m()
    assert centres.shape == (g["rows"], g["cols"], 2)
    assert abs(e["mean_x_m"] - centres[..., 0].mean()) < 1e-3
    # Odometry only: observations change nothing.
    assert loc.observe("x", [])["mean_x_m"] == e["mean_x_m"]


def test_a_python_expert_runs_like_the_builtin_oracle(hmap, hpaths, tmp_path):
    """loci.run with the oracle rewritten in Python gives the built-in oracle's steps.csv
    byte for byte; the Python expert saw every pose once, with its annotations."""
    paths_file, path_set = hpaths
    base = {"map": hmap.path, "paths": str(paths_file)}
    builtin = loci.run({**base, "output": str(tmp_path / "builtin"),
                        "experts": [{"type": "oracle"}]})
    probe = loci.Localizer(hmap)
    centres = probe.patch_centres_m()
    assert centres.shape[1] == 2 and centres.shape[0] > 100
    seen = []
    mine = loci.run(
        {**base, "output": str(tmp_path / "python"), "experts": [{"type": "py-oracle"}]},
        experts={"py-oracle": python_oracle(centres, truth_of(path_set), seen)},
    )
    a = (tmp_path / "builtin" / "steps.csv").read_text()
    b = (tmp_path / "python" / "steps.csv").read_text()
    assert a == b
    assert builtin["final_error_m"] == mine["final_error_m"]
    poses = sum(len(p["positions_m"]) for p in path_set["paths"])
    assert len(seen) == poses
    assert all(isinstance(anns, list) for _, anns in seen)
    # The default extractor (the VLM simulator) fed it annotations, and the summary says
    # where its observations came from.
    assert any(anns and "tags" in anns[0] for _, anns in seen)
    src = mine["evaluation"]["sources"][0]
    assert "py-oracle" in src and "python function" in src and "simulated" in src, src
    assert builtin["evaluation"]["truth_seen_by"] == ["experts[1]:oracle"]


def test_the_localizer_replays_a_run_bit_for_bit(hmap, hpaths, tmp_path):
    """Feeding path 0's poses and odometry to a Localizer gives the means `loci.run`
    wrote to steps.csv (step ≥ 0), exactly."""
    paths_file, path_set = hpaths
    centres = loci.Localizer(hmap).patch_centres_m()
    truth = truth_of(path_set)
    config = {"experts": [{"type": "py-oracle"}]}
    experts = {"py-oracle": python_oracle(centres, truth)}
    loci.run({"map": hmap.path, "paths": str(paths_file), "output": str(tmp_path / "run"),
              **config}, experts=experts)
    rows = [r for r in steps(tmp_path / "run") if r["path_id"] == "0" and int(r["step"]) >= 0]
    loc = loci.Localizer(hmap, config, experts=experts)
    p = path_set["paths"][0]
    assert len(rows) == len(p["positions_m"]) >= 20
    for k, row in enumerate(rows):
        e = loc.observe(f"path0-step{k}", [])
        assert (e["mean_x_m"], e["mean_y_m"]) == (float(row["mean_x_m"]), float(row["mean_y_m"]))
        if k < len(p["odometry_m"]):
            loc.predict(*p["odometry_m"][k])
    e = loc.estimate()
    assert e["converged"] and not e["lost"]
    err = math.dist((e["mean_x_m"], e["mean_y_m"]), p["positions_m"][-1])
    assert err < 30.0, err
    # Arrays: the belief and the last likelihood peak at the truth.
    b = loc.belief()
    ll = loc.last_log_likelihood()
    assert ll.shape == b.shape
    cells = loc.cell_centres_m()
    for arr in (b, ll):
        r, c = np.unravel_index(np.argmax(arr), arr.shape)
        assert math.dist(cells[r, c], p["positions_m"][-1]) < 60.0
    top = loc.top_cells(3)
    assert len(top) == 3 and top[0]["probability"] >= top[1]["probability"]
    assert abs(top[0]["probability"] - b.max()) < 1e-6


def test_a_constant_python_expert_changes_no_estimate(hmap):
    """A Python expert fused with the built-in MSM expert: a constant log-likelihood leaves
    the MSM estimate as it is; a peaked one moves it."""
    anns = [{"tags": {"amenity": "cafe"}}, {"tags": {"shop": "books"}}]
    alone = loci.Localizer(hmap, {"experts": [{"type": "msm"}]})
    p = len(alone.patch_centres_m())
    fused = loci.Localizer(hmap, {"experts": [{"type": "msm"}, {"type": "flat"}]},
                           experts={"flat": lambda i, a: np.full(p, -3.0)})
    a, f = alone.observe("a", anns), fused.observe("a", anns)
    # Equal up to the float32 rounding of the fused log-likelihood (a millimetre).
    assert abs(a["mean_x_m"] - f["mean_x_m"]) < 1e-3 and abs(a["mean_y_m"] - f["mean_y_m"]) < 1e-3
    assert a["mass_within_100_m"] == pytest.approx(f["mass_within_100_m"], abs=1e-6)
    assert "flat (python)" in repr(fused) and "msm" in repr(fused)
    target = alone.patch_centres_m()[p // 3]
    d = alone.patch_centres_m() - target
    peaked = loci.Localizer(
        hmap, {"experts": [{"type": "msm"}, {"type": "peak", "weight": 5.0}]},
        experts={"peak": lambda i, a: -(d ** 2).sum(axis=1) / (2 * 40.0 ** 2)})
    e = peaked.observe("a", anns)
    assert math.dist((e["mean_x_m"], e["mean_y_m"]), target) < 40.0
    # An expert that says nothing (None) is uninformative: the belief stays uniform.
    quiet = loci.Localizer(hmap, {"experts": [{"type": "quiet"}]},
                           experts={"quiet": lambda i, a: None})
    assert np.ptp(quiet.belief()) < 1e-9
    quiet.observe("q", [])
    assert np.ptp(quiet.belief()) < 1e-9


def test_resets_replace_the_belief(hmap):
    loc = loci.Localizer(hmap)
    g = loc.grid
    lat, lon = hmap.to_latlon(0.0, 0.0)
    loc.reset({"circle": {"lat_deg": lat, "lon_deg": lon, "radius_m": 150.0}})
    b = loc.belief()
    cells = loc.cell_centres_m()
    inside = np.hypot(cells[..., 0], cells[..., 1]) <= 150.0
    assert b[~inside].max() == 0.0 and abs(b[inside].sum() - 1.0) < 1e-9
    e = loc.estimate()
    assert math.hypot(e["mean_x_m"], e["mean_y_m"]) < 20.0
    # Another robot's belief, as an array: all mass in one cell.
    w = np.zeros((g["rows"], g["cols"]))
    w[10, 20] = 1.0
    loc.reset(w)
    e = loc.estimate()
    assert (e["mode_x_m"], e["mode_y_m"]) == tuple(cells[10, 20])
    before = loc.belief()
    for bad, what in [(np.zeros((3, 3)), "shape"), (-w, "non-negative"), (w * 0, "zero"),
                      ({"circle": {"lat_deg": 95.0, "lon_deg": 0.0, "radius_m": 9}}, "latitude"),
                      ("everywhere", "unknown prior")]:
        with pytest.raises(loci.LociError, match=what):
            loc.reset(bad)
        assert np.array_equal(loc.belief(), before)
    loc.reset("uniform")
    assert np.ptp(loc.belief()) < 1e-9


def test_checkpoint_and_restore_continue_exactly(hmap, hpaths, tmp_path):
    _, path_set = hpaths
    centres = loci.Localizer(hmap).patch_centres_m()
    truth = truth_of(path_set)
    config = {"experts": [{"type": "py-oracle"}], "filter": {"type": "histogram"}}
    experts = {"py-oracle": python_oracle(centres, truth)}
    a = loci.Localizer(hmap, config, experts=experts)
    p = path_set["paths"][1]
    for k in range(5):
        a.observe(f"path1-step{k}", [])
        a.predict(*p["odometry_m"][k])
    ckpt = tmp_path / "s.ckpt"
    a.checkpoint(ckpt)
    b = loci.Localizer(hmap, config, experts=experts)
    b.restore(ckpt)
    assert a.estimate() == b.estimate()
    assert np.array_equal(a.belief(), b.belief())
    for k in range(5, 9):
        assert a.observe(f"path1-step{k}", []) == b.observe(f"path1-step{k}", [])
    # Another configuration does not restore it.
    other = loci.Localizer(hmap, {"grid": {"cell_size_m": 30.0}})
    with pytest.raises(loci.LociError, match="s.ckpt"):
        other.restore(ckpt)


def test_bad_input_is_named_and_changes_nothing(hmap):
    p = len(loci.Localizer(hmap).patch_centres_m())

    def raises(i, a):
        raise RuntimeError("model weights missing")

    experts = {
        "boom": raises,
        "short": lambda i, a: np.zeros(p - 1),
        "nan": lambda i, a: np.full(p, np.nan),
        "matrix": lambda i, a: np.zeros((p, 2)),
        "ok": lambda i, a: np.zeros(p),
    }
    for name, what in [("boom", "model weights missing"), ("short", f"for {p} patches"),
                       ("nan", "finite values or -inf"), ("matrix", r"shape \[P\]")]:
        loc = loci.Localizer(hmap, {"experts": [{"type": name}]}, experts=experts)
        before = loc.belief()
        with pytest.raises(loci.LociError, match=what):
            loc.observe("x", [])
        assert np.array_equal(loc.belief(), before)
        assert loc.estimate()["observations"] == 0
    loc = loci.Localizer(hmap, {"experts": [{"type": "ok"}]}, experts=experts)
    before = loc.belief()
    for call, what in [
        (lambda: loc.predict(float("nan"), 0.0), "finite"),
        (lambda: loc.predict(1e9, 0.0), "at most"),
        (lambda: loc.observe("x", None), "not both or neither"),
        (lambda: loc.observe("x", [{"tags": {"a": "b"}}] * 1001), "more than the 1000"),
    ]:
        with pytest.raises(loci.LociError, match=what):
            call()
        assert np.array_equal(loc.belief(), before)
    with pytest.raises(loci.LociError, match="no extractor"):
        loc.observe("x", panorama="p.png")
    # Configurations are parsed strictly; names are checked.
    for config, exp, what in [
        ({"experts": [{"type": "nope"}]}, {}, "nope"),
        ({"experts": [{"type": "ok", "alpha": 1}]}, experts, "takes no options"),
        ({"grid": {"cell_size": 10}}, {}, "cell_size"),
        ({"experts": [{"type": "oracle"}]}, {}, "simulated expert"),
        ({"map": "/elsewhere.lmap"}, {}, "leave `map` out"),
        ({}, {"msm": lambda i, a: None}, "already registered"),
        ({}, {"Bad Name": lambda i, a: None}, "a-z"),
    ]:
        with pytest.raises(loci.LociError, match=what):
            loci.Localizer(hmap, config, experts=exp)
    with pytest.raises(TypeError):
        loci.Localizer(hmap, experts={"x": 3})


def test_the_resolved_configuration_has_every_default(hmap):
    loc = loci.Localizer(hmap, {"experts": [{"type": "msm"}]})
    c = loc.config()
    assert c["filter"]["type"] == "histogram"
    assert c["experts"][0]["type"] == "msm" and c["experts"][0]["weight"] == 1.0
    assert c["grid"]["patch_side_m"] == 73.0
    assert json.dumps(c)


def test_the_notebook_example_runs(tmp_path):
    """examples/python-notebook.py, run whole as its header says."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "python-notebook.py"), str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"msm", "msm+coarse-fix", "live"}
    assert results["msm"]["observations"] == "simulated"
    assert results["live"]["converged"] and not results["live"]["lost"]
    b = np.load(tmp_path / "belief.npy")
    assert b.ndim == 2 and abs(b.sum() - 1.0) < 1e-9
    assert (tmp_path / "session.ckpt").stat().st_size > 0
