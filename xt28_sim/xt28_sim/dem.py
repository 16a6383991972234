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


def save_dem(path: str | Path, dem: Dem) -> Path:
    """Write ``dem`` to ``path`` (.npz); nothing is left behind if writing fails."""
    path = Path(path)
    heights = np.asarray(dem.heights, dtype=float)
    Terrain(heights, dem.resolution_m, dem.origin_xy)  # validates shape, NaNs, resolution
    z0 = float(np.floor(heights.min()))
    payload = {
        "format": np.array(DEM_FORMAT),
        "version": np.array(DEM_VERSION),
        "heights_mm": np.round((heights - z0) * 1000.0).astype(np.int32),
        "z0_m": np.array(z0),
        "resolution_m": np.array(float(dem.resolution_m)),
        "origin_xy": np.asarray(dem.origin_xy, dtype=float),
        "crs": np.array(dem.crs),
        "source": np.array(dem.source),
        "stats_json": np.array(json.dumps(dem.stats, sort_keys=True)),
    }
    if dem.far_mask is not None:
        payload["far_mask"] = np.asarray(dem.far_mask, dtype=bool)
    return write_atomically(path, lambda f: np.savez_compressed(f, **payload))


def load_dem(path: str | Path) -> Dem:
    """Read a DEM file written by :func:`save_dem`, with a clear error for anything else."""
    path = Path(path)
    require(path.is_file(), TerrainError, f"DEM file '{path}' does not exist")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # zipfile/ValueError/OSError for non-npz input
        raise TerrainError(f"DEM file '{path}' is not a readable .npz DEM: {exc}") from exc
    with data:
        require(
            "format" in data and str(data["format"]) == DEM_FORMAT,
            TerrainError,
            f"DEM file '{path}' lacks format='{DEM_FORMAT}'; expected a file written by xt28-dem",
        )
        version = int(data["version"])
        require(
            version == DEM_VERSION,
            TerrainError,
            f"DEM file '{path}' has version {version}; this reader understands version {DEM_VERSION}",
        )
        heights = data["heights_mm"].astype(np.float64) / 1000.0 + float(data["z0_m"])
        far_mask = data["far_mask"] if "far_mask" in data else None
        return Dem(
            heights=heights,
            resolution_m=float(data["resolution_m"]),
            origin_xy=tuple(float(v) for v in data["origin_xy"]),
            crs=str(data["crs"]),
            source=str(data["source"]),
            stats=json.loads(str(data["stats_json"])),
            far_mask=far_mask,
        )


def load_terrain(path: str | Path, name: str | None = None) -> Terrain:
    """Load a DEM file as a simulator terrain centred on the world origin."""
    return load_dem(path).to_terrain(name=name or Path(path).stem)
