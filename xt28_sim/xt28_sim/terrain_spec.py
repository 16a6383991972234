"""The one parser of a terrain given on a command line or as a parameter: a name or a file.

``load_terrain_spec(spec)`` takes

* ``""``: None, the lesson's own procedural terrain;
* a shipped terrain's name (``xt28_sim.scan.shipped``: ``forest_route``, ``rough_bcts_4``, the training and
  evaluation patches; ``route`` and ``rough`` are short for the first two);
* a DEM file written by ``xt28-dem`` (``.npz``);
* a laser scan (``.las``/``.laz``, or a point cloud open3d reads: ``.ply``, ``.pcd``, ``.xyz``): its ground
  becomes a DEM at 0.2 m over the scan's extent (``xt28_sim.scan.pipeline``), cached by the file's content
  in ``$XDG_CACHE_HOME/xt28/dems`` (default ``~/.cache/xt28/dems``), so that the next use is immediate.

The simulator (``sim_node``, ``xt28-bringup``), ``xt28-evaluate --terrain``, ``xt28-experiments --terrain``
and ``xt28-report`` all read terrains through it.  Work that runs elsewhere (worker processes, a Ray cluster's
machines) carries a terrain as :func:`pack_terrain` packs it: a file's DEM travels with it.
"""

from __future__ import annotations

import hashlib
import os
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from xt28_sim.errors import TerrainError, require
from xt28_sim.files import write_atomically
from xt28_sim.terrain import Terrain

#: what a terrain spec may be, for the --terrain help of every program that takes one
SPEC_HELP = ("a shipped name, a DEM file written by xt28-dem, or a laser scan (.laz/.las; its ground becomes a DEM "
             "once, cached)")
SCAN_SUFFIXES = (".las", ".laz", ".ply", ".pcd", ".xyz")
#: the grid spacing of a DEM built from a scan given as a terrain [m] (the shipped patches' spacing)
SCAN_RESOLUTION_M = 0.2


#: terrains loaded in this process, by spec and the file's state (the last few; a changed file loads anew)
_LOADED: OrderedDict[tuple, Terrain] = OrderedDict()
LOADED_KEPT = 4


def load_terrain_spec(spec: str, progress: Callable[[str], None] | None = None) -> Terrain | None:
    """The terrain ``spec`` names (module docstring); None for ``""``.

    Loaded once per process while its file is unchanged (a one-process bring-up checks the route against it, the
    simulator drives on it and the report draws it): the same :class:`Terrain`, its heights read-only.

    Raises:
        TerrainError: ``spec`` is neither a shipped name nor a readable DEM or scan file (the message lists the
            shipped names), or the file is malformed.
    """
    if not spec:
        return None
    path = Path(spec)
    stat = path.stat() if path.is_file() else None
    key = (spec, str(path.resolve()), stat.st_ino, stat.st_mtime_ns, stat.st_ctime_ns, stat.st_size) if stat \
        else (spec,)
    if key in _LOADED:
        _LOADED.move_to_end(key)
        return _LOADED[key]
    terrain = _load(spec, progress)
    terrain.heights.flags.writeable = False  # (shared by every user of it in the process)
    _LOADED[key] = terrain
    while len(_LOADED) > LOADED_KEPT:
        _LOADED.popitem(last=False)
    return terrain


def _load(spec: str, progress: Callable[[str], None] | None) -> Terrain:
    from xt28_sim.scan.shipped import is_shipped, load_shipped, shipped_names

    if is_shipped(spec):
        return load_shipped(spec)
    names = shipped_names()
    path = Path(spec)
    require(path.is_file(), TerrainError,
            f"terrain '{spec}' is neither a shipped terrain ({', '.join(names)}) nor a file (DEM .npz or a scan "
            f"{', '.join(SCAN_SUFFIXES)})")
    from xt28_sim.dem import load_dem, load_terrain

    if path.suffix.lower() in SCAN_SUFFIXES:
        return load_dem(scan_dem(path, progress)).to_terrain(name=path.stem)
    return load_terrain(path)


def cache_dir() -> Path:
    """Where DEMs built from scans are kept."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "xt28" / "dems"


def scan_dem(path: Path, progress: Callable[[str], None] | None = None) -> Path:
    """The DEM file of a scan's ground at :data:`SCAN_RESOLUTION_M`, built once and cached by content."""
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
    cached = cache_dir() / f"{Path(path).stem}-{digest}-{SCAN_RESOLUTION_M:g}m.npz"
    if cached.is_file():
        return cached
    from xt28_sim.dem import save_dem
    from xt28_sim.scan.dem_build import DemConfig
    from xt28_sim.scan.io import read_cloud
    from xt28_sim.scan.pipeline import dem_from_cloud

    if progress is not None:
        progress(f"building a {SCAN_RESOLUTION_M:g} m DEM from the scan '{path}' (once; cached as {cached})")
    dem = dem_from_cloud(read_cloud(path), DemConfig(resolution_m=SCAN_RESOLUTION_M))
    return save_dem(cached, dem)


@dataclass(frozen=True)
class PackedTerrain:
    """A terrain spec packed so that any process, on any machine, loads the same terrain whatever files lie there
    (:func:`pack_terrain`, :func:`load_packed_terrain`): a shipped name as it is; a DEM file, or a scan's DEM, with
    the DEM file's contents (compared by their digest).

    Attributes:
        spec: the spec as given.
        key: its identity: ``shipped:<name>``, or ``dem:<file stem>-<the DEM's SHA-256, first 16 hex digits>``.
        dem: the DEM file's contents (empty for a shipped name).
    """

    spec: str
    key: str
    dem: bytes = field(default=b"", repr=False, compare=False)

    @property
    def name(self) -> str:
        """The terrain's name: the shipped name, or the file's stem."""
        kind, _, rest = self.key.partition(":")
        return rest if kind == "shipped" else rest.rpartition("-")[0]


def pack_terrain(spec: str, progress: Callable[[str], None] | None = None) -> PackedTerrain:
    """``spec`` (as :func:`load_terrain_spec` takes it, not empty) checked by loading it once (a scan's DEM is
    built now, cached) and packed with its DEM file's contents.

    Raises:
        TerrainError: as :func:`load_terrain_spec` does, naming the file.
    """
    from xt28_sim.scan.shipped import is_shipped

    require(bool(spec), TerrainError, "terrain spec is empty; expected a shipped name, a DEM file or a scan")
    if is_shipped(spec):
        return PackedTerrain(spec, f"shipped:{spec}")
    load_terrain_spec(spec, progress)
    path = Path(spec)
    dem = scan_dem(path, progress) if path.suffix.lower() in SCAN_SUFFIXES else path
    content = dem.read_bytes()
    return PackedTerrain(spec, f"dem:{path.stem}-{hashlib.sha256(content).hexdigest()[:16]}", content)


def load_packed_terrain(packed: PackedTerrain) -> Terrain:
    """The terrain of a :class:`PackedTerrain`; a DEM is written once per machine into :func:`packed_dir`, in a
    file named by its key (one already there is used when its content has the key's digest)."""
    if not packed.dem:
        from xt28_sim.scan.shipped import load_shipped

        return load_shipped(packed.name)
    from xt28_sim.dem import load_terrain

    folder = packed_dir()
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{packed.key.partition(':')[2]}.npz"
    digest = packed.key.rpartition("-")[2]
    if not (target.is_file() and hashlib.sha256(target.read_bytes()).hexdigest().startswith(digest)):
        write_atomically(target, lambda f: f.write(packed.dem))  # (whole or not at all: workers write it at once)
    return load_terrain(target, name=packed.name)


def packed_dir() -> Path:
    """Where a machine keeps the DEMs that came packed with work (:func:`load_packed_terrain`): the user's own
    cache, beside the scans' DEMs, each file named by its content's digest and checked against it."""
    return cache_dir().parent / "packed"
