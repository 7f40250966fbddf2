"""Type stubs of the native module ``loci._loci`` (python/src). Use the ``loci`` package:
its wrappers turn the JSON text and bytes these functions exchange into dicts and numpy
arrays."""

from os import PathLike
from typing import Callable, List, Optional, Sequence, Tuple, Union

__version__: str

class LociError(Exception):
    """Bad input (named, with where it is) or a failed component."""

class Map:
    """A landmark map (the ``.lmap`` of ``loci map build``)."""

    @staticmethod
    def open(path: Union[str, PathLike[str]]) -> Map:
        """Opens an ``.lmap`` (checksum and format checked)."""
    @staticmethod
    def build(
        pbf: Union[str, PathLike[str]],
        output: Optional[Union[str, PathLike[str]]] = None,
        margin_fraction: float = 0.1,
    ) -> Map:
        """Builds the map of an ``.osm.pbf`` as ``loci map build`` does; writes it to
        ``output`` (atomically) when given."""
    @property
    def path(self) -> Optional[str]:
        """The map's file (``None`` for a map built in memory)."""
    @property
    def landmarks(self) -> int:
        """Number of landmarks."""
    @property
    def unique_tag_bundles(self) -> int:
        """Number of distinct pruned tag bundles."""
    @property
    def extent_m(self) -> Tuple[float, float, float, float]:
        """``(x_min_m, y_min_m, x_max_m, y_max_m)`` in the map frame."""
    @property
    def source(self) -> str:
        """The source it was built from."""
    def to_map_m(self, lat_deg: float, lon_deg: float) -> Tuple[float, float]:
        """Map metres ``(x_m, y_m)`` of a WGS84 point."""
    def to_latlon(self, x_m: float, y_m: float) -> Tuple[float, float]:
        """WGS84 ``(lat_deg, lon_deg)`` of a point in map metres."""

_NativeExpert = Callable[[str, str], Optional[bytes]]

class Localizer:
    """One ``loci serve`` session (see ``loci.Localizer``)."""

    def __init__(
        self, map: Map, config_json: str, experts: Sequence[Tuple[str, _NativeExpert]]
    ) -> None: ...
    def handle(self, line: str) -> str:
        """One protocol line in, the replies out (a JSON array)."""
    def belief(self) -> Optional[Tuple[bytes, int, int]]:
        """``(float32 bytes, rows, cols)``; ``None`` for a filter without a grid belief."""
    def last_log_likelihood(self) -> bytes:
        """float32 bytes per cell of the last informative observation."""
    def patch_centres_m(self) -> bytes:
        """float64 bytes of ``[P, 2]``."""
    def grid(self) -> Tuple[int, int, float, float, float]:
        """``(rows, cols, cell_size_m, origin_x_m, origin_y_m)``."""
    def reset_weights(self, weights: bytes) -> None:
        """A new belief from float32 weights per cell."""
    def restore(self, path: Union[str, PathLike[str]]) -> None:
        """Restores a checkpoint of the same configuration."""
    def config(self) -> str:
        """The resolved configuration as JSON."""
    def describe(self) -> str:
        """The observation side in one line."""

def run(config_json: str, experts: List[Tuple[str, _NativeExpert]]) -> str:
    """Runs an experiment; returns ``summary.json`` as JSON text."""

def paths(
    map: Map,
    output: Union[str, PathLike[str]],
    count: int = 100,
    length_m: float = ...,
    step_m: float = ...,
    seed: int = 0,
) -> int:
    """Random walks written to ``output``; returns the number of poses."""
