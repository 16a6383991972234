"""The terrains shipped with xt28_sim (``xt28_sim/data/terrains``), found without ``../shared``.

``manifest.json`` there lists ``{"route": ..., "train": [...], "eval": [...], "rough": ...}``
with each file's statistics.  The DEMs are stored at 0.2 m (the scans hold ~1 ground
point/m², so nothing finer is measured); :func:`load_shipped` resamples them
bilinearly to the simulator's 0.1 m unless told otherwise.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from xt28_sim.dem import Dem, load_dem
from xt28_sim.errors import TerrainError, require
from xt28_sim.terrain import TERRAIN_RESOLUTION_M, Terrain

MANIFEST = "manifest.json"


def terrains_dir() -> Path:
    """The folder of the shipped DEM files (``xt28_sim/data/terrains``, package data).

    Found from this file rather than ``importlib.resources.files("xt28_sim")``: run from
    the repository root, the top-level ``xt28_sim/`` folder shadows the package as a
    namespace package and resources would look there.
    """
    return Path(__file__).resolve().parent.parent / "data" / "terrains"


def manifest() -> dict:
    """The parsed ``manifest.json`` of the shipped terrains."""
    path = terrains_dir() / MANIFEST
    require(path.is_file(), TerrainError, f"shipped terrain manifest '{path}' is missing; run `xt28-dem ship`")
    return json.loads(path.read_text())


#: short names of the shipped terrains of a role: the manifest names their files
ROLES = ("route", "rough")


def role_name(role: str) -> str:
    """The name (file stem) of the shipped terrain of ``role`` (:data:`ROLES`), as the manifest has it:
    ``"forest_route"`` for ``"route"``.

    Raises:
        TerrainError: ``role`` is none of :data:`ROLES`.
    """
    require(role in ROLES, TerrainError, f"role must be one of {', '.join(ROLES)}, got {role!r}")
    return Path(manifest()[role]["file"]).stem


def shipped_names() -> list[str]:
    """Names (file stems) of every shipped terrain: route, rough, train and eval patches."""
    m = manifest()
    entries = [m["route"], m["rough"], *m["train"], *m["eval"]]
    return [Path(e["file"]).stem for e in entries]


def is_shipped(name: str) -> bool:
    """``name`` is a shipped terrain's name or a role's (:data:`ROLES`)."""
    return name in ROLES or name in shipped_names()


def shipped_terrain_path(name: str) -> Path:
    """Path of a shipped DEM by file stem (``"forest_route"``), file name, or role ``"route"`` / ``"rough"``.

    Raises:
        TerrainError: no such terrain (the message lists the names there are).
    """
    m = manifest() if name in ROLES else None
    stem = Path(m[name]["file"]).stem if m else Path(name).stem
    path = terrains_dir() / f"{stem}.npz"
    require(
        path.is_file(),
        TerrainError,
        f"no shipped terrain '{name}'; expected {', '.join(ROLES)} or one of {', '.join(shipped_names())}",
    )
    return path


def load_shipped_dem(name: str) -> Dem:
    """The shipped DEM ``name`` (see :func:`shipped_terrain_path`) at its stored resolution, georeferenced."""
    return load_dem(shipped_terrain_path(name))


def resample(dem: Dem, resolution_m: float) -> Dem:
    """``dem`` bilinearly resampled to ``resolution_m`` over the same extent (far mask: nearest node)."""
    require(resolution_m > 0, TerrainError, f"resolution_m must be > 0 m, got {resolution_m}")
    rows, cols = dem.heights.shape
    new_cols = int(round((cols - 1) * dem.resolution_m / resolution_m)) + 1
    new_rows = int(round((rows - 1) * dem.resolution_m / resolution_m)) + 1
    terrain = Terrain(dem.heights, dem.resolution_m, (0.0, 0.0))
    xs = resolution_m * np.arange(new_cols)
    ys = resolution_m * np.arange(new_rows)
    X, Y = np.meshgrid(xs, ys)
    heights = terrain.height_at(X, Y)
    far = None
    if dem.far_mask is not None:
        ri = np.clip(np.rint(ys / dem.resolution_m).astype(int), 0, rows - 1)
        ci = np.clip(np.rint(xs / dem.resolution_m).astype(int), 0, cols - 1)
        far = np.asarray(dem.far_mask)[np.ix_(ri, ci)]
    return Dem(heights, resolution_m, dem.origin_xy, dem.crs, dem.source, dict(dem.stats), far)


def load_shipped(name: str, resolution_m: float | None = TERRAIN_RESOLUTION_M, centred: bool = True) -> Terrain:
    """A shipped terrain for the simulator, resampled to ``resolution_m`` (None: as stored), centred on (0, 0)."""
    dem = load_shipped_dem(name)
    if resolution_m is not None and not np.isclose(resolution_m, dem.resolution_m):
        dem = resample(dem, resolution_m)
    return dem.to_terrain(name=shipped_terrain_path(name).stem, centred=centred)
