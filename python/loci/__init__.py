"""LOCI-rs from Python: localize against OpenStreetMap without GPS.

The package wraps the Rust library of LOCI-rs (the native module ``loci._loci``):

- :class:`Map` — a landmark map, opened from an ``.lmap`` or built from an ``.osm.pbf``;
- :class:`Localizer` — the live localizer of ``loci serve`` (same configuration schema,
  same estimate keys, same checkpoints), with experts written in Python fused like the
  built-in ones;
- :func:`run` — a whole evaluation run, as ``loci run`` does, returning ``summary.json``;
- :func:`paths` — evaluation paths (random walks with noisy odometry), as ``loci paths``.

Units and frames: map metres are x east and y north of the map's local origin (the
``x_m``/``y_m`` of every file LOCI-rs writes); latitudes and longitudes are WGS84 degrees.
Grids are row-major with row 0 the southernmost.

A Python expert is a callable ``fn(panorama_id: str, annotations: list[dict]) ->
numpy.ndarray`` of shape ``[P]`` — one log-likelihood per overhead patch, in the order of
:meth:`Localizer.patch_centres_m`; values finite or ``-inf``, defined up to a constant — or
``None`` when it has nothing to say about this panorama. Each annotation is a dict as the
annotation JSONL stores it: ``{"tags": {"key": "value", ...}}`` and, when the extractor gave
one, ``"confidence"``. Register it with ``experts={"name": fn}`` and choose it by name in the
configuration: ``{"experts": [{"type": "name", "weight": 1.0}]}``.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Union

import numpy as np

from . import _loci
from ._loci import LociError, Map

__all__ = ["Map", "Localizer", "LociError", "run", "paths", "ExpertFn", "__version__"]
__version__: str = _loci.__version__

#: A Python expert: ``fn(panorama_id, annotations) -> ndarray [P] | None``.
ExpertFn = Callable[[str, List[Dict[str, Any]]], Optional[np.ndarray]]

PathLike = Union[str, "os.PathLike[str]"]


def _wrap_expert(name: str, fn: ExpertFn) -> Callable[[str, str], Optional[bytes]]:
    """The callable the native side calls: JSON annotations in, float32 bytes out."""
    if not callable(fn):
        raise TypeError(f"expert {name!r}: {fn!r} is not callable")

    def call(panorama_id: str, annotations_json: str) -> Optional[bytes]:
        out = fn(panorama_id, json.loads(annotations_json))
        if out is None:
            return None
        a = np.asarray(out)
        if a.ndim != 1:
            raise ValueError(
                f"expert {name!r} returned an array of shape {a.shape}; "
                "give one log-likelihood per patch, shape [P]"
            )
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"expert {name!r} returned dtype {a.dtype}; give numbers")
        return np.ascontiguousarray(a, dtype="<f4").tobytes()

    return call


def _experts(experts: Optional[Mapping[str, ExpertFn]]) -> List[tuple]:
    if experts is None:
        return []
    if not isinstance(experts, Mapping):
        raise TypeError("experts: give a dict {name: function}")
    return [(str(name), _wrap_expert(str(name), fn)) for name, fn in experts.items()]


def _config_json(config: Optional[Mapping[str, Any]]) -> str:
    if config is None:
        return "{}"
    if not isinstance(config, Mapping):
        raise TypeError("config: give a dict (the schema `loci print-config` prints)")
    try:
        return json.dumps(config, allow_nan=False, default=os.fspath)
    except (TypeError, ValueError) as e:
        raise LociError(f"config: not representable as JSON: {e}") from None


class Localizer:
    """The live localizer: a ``loci serve`` session driven by method calls.

    ``config`` is the experiment schema that ``loci print-config`` prints, every key
    optional (``{"experts": [{"type": "msm"}]}``; the default is odometry only with the
    histogram filter and a uniform prior, as ``loci run``); ``map``, ``paths`` and
    ``output`` are not needed. ``experts`` registers Python experts by name.

    Every method that takes a message answers as ``loci serve`` does; a bad argument raises
    :class:`LociError` naming it, and leaves the belief as it was.
    """

    def __init__(
        self,
        map: Map,
        config: Optional[Mapping[str, Any]] = None,
        experts: Optional[Mapping[str, ExpertFn]] = None,
    ) -> None:
        if not isinstance(map, Map):
            raise TypeError("map: give a loci.Map (loci.Map.open(path) or loci.Map.build(pbf))")
        self._experts = _experts(experts)
        self._native = _loci.Localizer(map, _config_json(config), self._experts)
        self.map = map
        rows, cols, cell, ox, oy = self._native.grid()
        #: The filter's grid: ``rows``, ``cols``, ``cell_size_m``, ``origin_x_m``,
        #: ``origin_y_m`` (the south-west corner of cell (0, 0), map metres).
        self.grid: Dict[str, Any] = {
            "rows": rows,
            "cols": cols,
            "cell_size_m": cell,
            "origin_x_m": ox,
            "origin_y_m": oy,
        }

    def _send(self, message: Dict[str, Any]) -> List[Dict[str, Any]]:
        try:
            line = json.dumps(message, allow_nan=False, default=os.fspath)
        except (TypeError, ValueError) as e:
            raise LociError(f"`{message.get('type')}`: not representable as JSON: {e}") from None
        replies = json.loads(self._native.handle(line))
        for r in replies:
            if r.get("type") == "error":
                raise LociError(r.get("message", "error"))
        return replies

    def observe(
        self,
        id: str,
        annotations: Optional[Sequence[Mapping[str, Any]]] = None,
        *,
        panorama: Optional[PathLike] = None,
    ) -> Dict[str, Any]:
        """Observes one panorama and returns the estimate after the update.

        Give its ``annotations`` (dicts as the annotation JSONL stores them, ``{"tags":
        {...}}`` or flat ``{"key": "value"}``), or ``panorama=path`` to run the configured
        extractor (``vlm``, ``ocr``, a plugin) on the picture.
        """
        if (annotations is None) == (panorama is None):
            raise LociError("observe: give `annotations` or `panorama=path`, not both or neither")
        if panorama is not None:
            msg = {"type": "panorama", "id": id, "path": os.fspath(panorama)}
        else:
            msg = {"type": "annotations", "id": id, "annotations": list(annotations)}
        return self._send(msg)[0]

    def predict(self, dx_m: float, dy_m: float) -> None:
        """The motion update with odometry: the displacement since the last call, metres east
        (``dx_m``) and north (``dy_m``) in the map frame."""
        dx, dy = float(dx_m), float(dy_m)
        if not (math.isfinite(dx) and math.isfinite(dy)):
            raise LociError(f"`dx_m`/`dy_m` = ({dx}, {dy}): a displacement must be finite")
        self._send({"type": "odometry", "dx_m": dx, "dy_m": dy})

    def estimate(self) -> Dict[str, Any]:
        """The estimate now: ``mean_x_m``/``mean_y_m`` and ``mean_lat_deg``/``mean_lon_deg``,
        the mode, ``cov_m2`` (2 × 2, m²), ``mass_within_{25,50,100}_m``, ``entropy_nats``,
        ``converged``, ``lost`` and ``agreement_nats`` (docs/serve.md states the rules)."""
        return self._send({"type": "estimate"})[0]

    def belief(self) -> np.ndarray:
        """The belief over the grid, ``[rows, cols]`` float64 summing to 1 (row 0 the
        southernmost)."""
        got = self._native.belief()
        if got is None:
            raise LociError("belief: this filter does not give its belief over the grid")
        data, rows, cols = got
        p = np.frombuffer(data, dtype="<f4").astype(np.float64).reshape(rows, cols)
        return p / p.sum()

    def last_log_likelihood(self) -> np.ndarray:
        """The last informative observation's fused log-likelihood per cell, ``[rows, cols]``
        float32 (up to a constant; empty before the first)."""
        a = np.frombuffer(self._native.last_log_likelihood(), dtype="<f4")
        if a.size == 0:
            return a.reshape(0, 0)
        return a.reshape(self.grid["rows"], self.grid["cols"])

    def patch_centres_m(self) -> np.ndarray:
        """The overhead patches' centres, ``[P, 2]`` map metres, in the order every expert
        scores them (a Python expert returns its ``[P]`` array in this order)."""
        return np.frombuffer(self._native.patch_centres_m(), dtype="<f8").reshape(-1, 2)

    def cell_centres_m(self) -> np.ndarray:
        """The cell centres, ``[rows, cols, 2]`` map metres (the belief's layout)."""
        g = self.grid
        xs = g["origin_x_m"] + (np.arange(g["cols"]) + 0.5) * g["cell_size_m"]
        ys = g["origin_y_m"] + (np.arange(g["rows"]) + 0.5) * g["cell_size_m"]
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx, gy], axis=-1)

    def top_cells(self, k: int) -> List[Dict[str, Any]]:
        """The ``k`` most probable cells, most probable first: ``row``, ``col``, ``x_m``,
        ``y_m``, ``lat_deg``, ``lon_deg``, ``probability``."""
        return self._send({"type": "belief", "top_k": int(k)})[0]["top_cells"]

    def reset(self, prior: Union[str, Mapping[str, Any], np.ndarray] = "uniform") -> None:
        """Replaces the belief: ``"uniform"``; ``{"circle": {"lat_deg", "lon_deg",
        "radius_m"}}``; ``{"polygon": {"latlon_deg": [[lat, lon], ...]}}``; or an array of
        non-negative weights of the grid's shape (another robot's belief; normalised
        here)."""
        if isinstance(prior, np.ndarray):
            g = self.grid
            if prior.shape != (g["rows"], g["cols"]):
                raise LociError(
                    f"reset: the prior has shape {prior.shape}, the grid {(g['rows'], g['cols'])}"
                )
            self._native.reset_weights(np.ascontiguousarray(prior, dtype="<f4").tobytes())
            return
        self._send({"type": "reset", "prior": prior})

    def checkpoint(self, path: PathLike) -> None:
        """Writes the whole state (belief, lost window, counts) to ``path``, atomically; a
        versioned, checksummed file that :meth:`restore` and ``loci serve --restore`` read."""
        self._send({"type": "checkpoint", "path": os.fspath(path)})

    def restore(self, path: PathLike) -> None:
        """Continues from a checkpoint of the same configuration."""
        self._native.restore(os.fspath(path))

    def config(self) -> Dict[str, Any]:
        """The resolved configuration (every default filled in)."""
        return json.loads(self._native.config())

    def __repr__(self) -> str:
        g = self.grid
        return f"loci.Localizer({self._native.describe()}, {g['rows']} × {g['cols']} cells)"


def run(
    config: Mapping[str, Any], experts: Optional[Mapping[str, ExpertFn]] = None
) -> Dict[str, Any]:
    """Runs an experiment as ``loci run`` does and returns its ``summary.json`` as a dict.

    ``config`` needs ``map`` (an ``.lmap``), ``paths`` (from ``loci paths``) and ``output``
    (the folder the run writes: ``steps.csv``, ``summary.json``, plots); every other key has
    its default. ``experts`` registers Python experts by name, as for :class:`Localizer`.
    """
    return json.loads(_loci.run(_config_json(config), _experts(experts)))


def paths(
    map: Map,
    output: PathLike,
    count: int = 100,
    length_m: Optional[float] = None,
    step_m: Optional[float] = None,
    seed: int = 0,
) -> Dict[str, Any]:
    """Random walks over the map's road graph with seeded noisy odometry (σ_n = 0.141 m/√m,
    paper §Path Experiment Setup), as ``loci paths`` makes them; writes the path file to
    ``output`` and returns it as a dict (``paths[i]["positions_m"]`` are the true poses,
    ``odometry_m`` the noisy displacements). ``length_m`` and ``step_m`` default to those of
    ``loci paths``."""
    kw: Dict[str, Any] = {"count": int(count), "seed": int(seed)}
    if length_m is not None:
        kw["length_m"] = float(length_m)
    if step_m is not None:
        kw["step_m"] = float(step_m)
    _loci.paths(map, os.fspath(output), **kw)
    with open(output, encoding="utf-8") as f:
        return json.load(f)
