"""The DEM file: a documented, self-describing height grid the simulator loads as a terrain.

Format (numpy ``.npz``, written atomically):

=====================  ==========================================================
key                    meaning
=====================  ==========================================================
``format``             the string ``"xt28-dem"``
``version``            int, 1
``heights_mm``         (rows, cols) int32: heights in millimetres above ``z0_m``;
                       rows along +y (north), columns along +x (east)
``z0_m``               float64: the datum the heights are relative to [m]
``resolution_m``       float64: grid spacing [m]
``origin_xy``          (2,) float64: x, y of sample [0, 0] in the CRS [m]
``crs``                str: the coordinate reference system (e.g. ``EPSG:3005``)
``source``             str: attribution of the data the DEM was made from
``stats_json``         str: JSON of the patch statistics (slope, roughness, ...)
``far_mask``           (rows, cols) bool, optional: cells interpolated far from
                       any measured point
=====================  ==========================================================

Millimetre integers keep the files small (they compress well) and lose nothing
the 0.1 m grid could show.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from xt28_sim.errors import TerrainError, require
from xt28_sim.files import write_atomically
from xt28_sim.terrain import Terrain

DEM_FORMAT = "xt28-dem"
DEM_VERSION = 1


@dataclass
class Dem:
    """A DEM: heights with their georeference and provenance."""

    heights: np.ndarray  # (rows, cols) float64 [m]
    resolution_m: float
    origin_xy: tuple[float, float]
    crs: str = ""
    source: str = ""
    stats: dict = field(default_factory=dict)
    far_mask: np.ndarray | None = None

    def to_terrain(self, name: str = "dem", centred: bool = True) -> Terrain:
        """The simulator terrain; ``centred`` moves the grid's centre to world (0, 0)."""
        origin = None if centred else self.origin_xy
        return Terrain(self.heights, self.resolution_m, origin, name=name, source=self.source)


#: the fields of a DEM file that hold a grid (the heights in mm above ``z0_m``, and the optional mask of cells far
#: from any ground return): the only ones allowed past :data:`MAX_DEM_FIELD_BYTES`
HEIGHTS_FIELD, MASK_FIELD = "heights_mm", "far_mask"


def save_dem(path: str | Path, dem: Dem) -> Path:
    """Write ``dem`` to ``path`` (.npz); nothing is left behind if writing fails."""
    path = Path(path)
    heights = np.asarray(dem.heights, dtype=float)
    Terrain(heights, dem.resolution_m, dem.origin_xy)  # validates shape, NaNs, resolution
    z0 = float(np.floor(heights.min()))
    payload = {
        "format": np.array(DEM_FORMAT),
        "version": np.array(DEM_VERSION),
        HEIGHTS_FIELD: np.round((heights - z0) * 1000.0).astype(np.int32),
        "z0_m": np.array(z0),
        "resolution_m": np.array(float(dem.resolution_m)),
        "origin_xy": np.asarray(dem.origin_xy, dtype=float),
        "crs": np.array(dem.crs),
        "source": np.array(dem.source),
        "stats_json": np.array(json.dumps(dem.stats, sort_keys=True)),
    }
    if dem.far_mask is not None:
        payload[MASK_FIELD] = np.asarray(dem.far_mask, dtype=bool)
    return write_atomically(path, lambda f: np.savez_compressed(f, **payload))


#: a DEM file larger than this is refused before it is read [bytes] (a 1 km x 1 km DEM at 0.1 m is ~100 MB)
MAX_DEM_BYTES = 1 << 30
#: ... and one whose members unpack to more than this [bytes] (that DEM: 400 MB of heights, 100 MB of mask; a
#: compressed archive of zeros is small on disk and can unpack to anything)
MAX_DEM_UNPACKED_BYTES = 1 << 30
#: ... or one whose member other than the heights and the mask unpacks to more than this [bytes]
MAX_DEM_FIELD_BYTES = 1 << 20
_GRID_MEMBERS = (f"{HEIGHTS_FIELD}.npy", f"{MASK_FIELD}.npy")  # (as numpy names them in the archive)


def load_dem(path: str | Path) -> Dem:
    """Read a DEM file written by :func:`save_dem`; anything else is one :class:`TerrainError` naming the file
    and the field (a missing or mistyped field, a damaged archive, heights or a georeference out of range)."""
    path = Path(path)
    require(path.is_file(), TerrainError, f"DEM file '{path}' does not exist")
    size = path.stat().st_size
    require(size <= MAX_DEM_BYTES, TerrainError, f"DEM file '{path}' has {size} bytes, at most {MAX_DEM_BYTES}")
    # (numpy takes a file that is not a zip archive for a pickle, and would say so: the wrong hint)
    require(zipfile.is_zipfile(path), TerrainError,
            f"DEM file '{path}' is not a readable .npz DEM: not a zip archive (xt28-dem build writes DEMs)")
    _check_unpacked_sizes(path)
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # zipfile/ValueError/OSError for a damaged archive
        raise TerrainError(f"DEM file '{path}' is not a readable .npz DEM: {_one_line(exc)}") from None
    with data:
        def field(key: str, kind: str | None = None, shape: tuple | None = None, required: bool = True):
            if key not in data:
                require(not required, TerrainError, f"DEM file '{path}': field '{key}' is missing")
                return None
            try:
                value = data[key]
            except Exception as exc:  # a damaged member: bad CRC, truncated, not an array
                raise TerrainError(f"DEM file '{path}': field '{key}' cannot be read: {_one_line(exc)}") from None
            require(kind is None or value.dtype.kind in kind, TerrainError,
                    f"DEM file '{path}': field '{key}' has type {value.dtype}, expected kind {kind!r}")
            require(shape is None or value.shape == shape or (shape == (None, None) and value.ndim == 2),
                    TerrainError, f"DEM file '{path}': field '{key}' has shape {value.shape}, expected {shape}")
            return value

        require("format" in data and str(field("format", "U")) == DEM_FORMAT, TerrainError,
                f"DEM file '{path}' lacks format='{DEM_FORMAT}'; expected a file written by xt28-dem")
        version = int(field("version", "iu", ()))
        require(version == DEM_VERSION, TerrainError,
                f"DEM file '{path}' has version {version}; this reader understands version {DEM_VERSION}")
        z0 = float(field("z0_m", "fiu", ()))
        resolution = float(field("resolution_m", "fiu", ()))
        origin = tuple(float(v) for v in field("origin_xy", "fiu", (2,)))
        for key, v in (("z0_m", z0), ("resolution_m", resolution), ("origin_xy", origin[0]), ("origin_xy", origin[1])):
            require(np.isfinite(v), TerrainError, f"DEM file '{path}': field '{key}' is not finite ({v})")
        require(0.0 < resolution <= 100.0, TerrainError,
                f"DEM file '{path}': field 'resolution_m' = {resolution} m, expected a grid spacing in (0, 100] m")
        heights_mm = field(HEIGHTS_FIELD, "iu", (None, None))
        require(min(heights_mm.shape) >= 2, TerrainError,
                f"DEM file '{path}': field '{HEIGHTS_FIELD}' has shape {heights_mm.shape}, expected at least 2 x 2 "
                "nodes")
        far_mask = field(MASK_FIELD, "b", heights_mm.shape, required=False)
        try:
            stats = json.loads(str(field("stats_json", "U", ())))
        except (json.JSONDecodeError, RecursionError) as exc:
            raise TerrainError(f"DEM file '{path}': field 'stats_json' is not valid JSON: {_one_line(exc)}") from None
        require(isinstance(stats, dict), TerrainError, f"DEM file '{path}': field 'stats_json' must be a JSON object")
        return Dem(
            heights=heights_mm.astype(np.float64) / 1000.0 + z0,
            resolution_m=resolution,
            origin_xy=origin,
            crs=str(field("crs", "U", ())),
            source=str(field("source", "U", ())),
            stats=stats,
            far_mask=far_mask,
        )


def _check_unpacked_sizes(path: Path) -> None:
    """The sizes the archive's directory gives its members, against the limits, before anything is unpacked."""
    try:
        with zipfile.ZipFile(path) as archive:
            members = {info.filename: info.file_size for info in archive.infolist()}
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise TerrainError(f"DEM file '{path}' is not a readable .npz DEM: {_one_line(exc)}") from None
    unpacked = sum(members.values())
    require(unpacked <= MAX_DEM_UNPACKED_BYTES, TerrainError,
            f"DEM file '{path}' unpacks to {unpacked} bytes, at most {MAX_DEM_UNPACKED_BYTES}")
    for name, size in members.items():
        require(name in _GRID_MEMBERS or size <= MAX_DEM_FIELD_BYTES, TerrainError,
                f"DEM file '{path}': field '{name.removesuffix('.npy')}' unpacks to {size} bytes, at most "
                f"{MAX_DEM_FIELD_BYTES}")


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:300] or type(exc).__name__


def load_terrain(path: str | Path, name: str | None = None) -> Terrain:
    """Load a DEM file as a simulator terrain centred on the world origin."""
    return load_dem(path).to_terrain(name=name or Path(path).stem)
