"""The curriculum's four lessons [P V-A, docs/specification.md §6]: terrain, target arc and episode length.

The learning rate of each lesson belongs to training (xt28_policy); everything
the environment needs is here.  Perlin amplitudes and wavelengths are ours (the
paper says "level with Perlin noise" and "tougher (hilly) Perlin").
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from xt28_sim import terrain
from xt28_sim.constants import GROUND_CLEARANCE_M
from xt28_sim.errors import ConfigError


@dataclass(frozen=True)
class BoulderGroup:
    """``count`` boulders between start and target, sizes (across) and heights in the given ranges [m]."""

    count: int
    size_range_m: tuple[float, float]
    height_range_m: tuple[float, float]


@dataclass(frozen=True)
class Lesson:
    """One lesson of the curriculum.

    Attributes:
        number: 1-4.
        description: the paper's words.
        phi_max_rad: target heading parameter.
        max_steps: episode truncation [control steps].
        boulders: groups of boulders placed between start and target each episode.
    """

    number: int
    description: str
    phi_max_rad: float
    max_steps: int
    boulders: tuple[BoulderGroup, ...] = ()

    def base_terrain(self, rng: np.random.Generator) -> terrain.Terrain:
        """A new base terrain for this lesson (the boulders come per episode)."""
        return _BASE_TERRAINS[self.number](rng)

    def seeded_terrain(self, seed: int | None) -> terrain.Terrain:
        """The base terrain of ``seed`` (``base_terrain(np.random.default_rng(seed))``), made once per process and
        shared, read-only (lessons 1 and 2 share their terrains too: one generator); None: a new random one."""
        if seed is None:
            return self.base_terrain(np.random.default_rng())
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"terrain_seed must be a whole number >= 0 or None, got {seed!r}")
        return _seeded(_BASE_TERRAINS[self.number], int(seed))


def _level_perlin(rng: np.random.Generator) -> terrain.Terrain:
    # "level with Perlin noise": gentle unevenness of +-0.3 m over ~8 m
    return terrain.perlin_terrain(rng, amplitude_m=0.3, wavelength_m=8.0, octaves=3, name="lesson1_perlin")


def _hilly_perlin(rng: np.random.Generator) -> terrain.Terrain:
    # "tougher (hilly) Perlin": hills of +-2 m over ~35 m with rougher detail; range capped to 5 m
    hills = terrain.perlin_terrain(rng, amplitude_m=2.0, wavelength_m=35.0, octaves=2)
    detail = terrain.perlin_terrain(rng, amplitude_m=0.35, wavelength_m=6.0, octaves=3)
    return terrain.Terrain(terrain.cap_height_range(hills.heights + detail.heights), name="lesson3_hilly")


def _scanned(rng: np.random.Generator) -> terrain.Terrain:
    """One of the shipped training patches of the scans (the evaluation patches are kept apart)."""
    from xt28_sim.scan.shipped import load_shipped, manifest

    train = [Path(entry["file"]).stem for entry in manifest()["train"]]
    return load_shipped(train[int(rng.integers(len(train)))])


_BASE_TERRAINS: dict[int, Callable[[np.random.Generator], terrain.Terrain]] = {
    1: _level_perlin,
    2: _level_perlin,
    3: _hilly_perlin,
    4: _scanned,
}

#: Impassable: taller than the ground clearance and too wide to straddle.
IMPASSABLE = BoulderGroup(6, (2.5, 3.5), (max(1.0, GROUND_CLEARANCE_M + 0.3), 1.75))
SMALL = BoulderGroup(6, (0.5, 1.5), (0.25, 0.45))

LESSONS: dict[int, Lesson] = {
    1: Lesson(1, "level with Perlin noise", math.pi / 3, 400),
    2: Lesson(
        2,
        "same + 8 semi-ellipsoids between start and target",
        math.pi / 9,
        400,
        (BoulderGroup(8, terrain.BOULDER_SIZE_RANGE_M, terrain.BOULDER_HEIGHT_RANGE_M),),
    ),
    3: Lesson(3, "tougher (hilly) Perlin + 6 impassable and 6 smaller semi-ellipsoids", math.pi / 9, 400,
              (IMPASSABLE, SMALL)),
    4: Lesson(4, "scanned terrains", math.pi / 3, 500),
}


@functools.lru_cache(maxsize=8)
def _seeded(make: Callable[[np.random.Generator], terrain.Terrain], seed: int) -> terrain.Terrain:
    base = make(np.random.default_rng(seed))
    base.heights.flags.writeable = False  # (shared by every env of this seed in the process)
    return base


def get_lesson(number: int) -> Lesson:
    if isinstance(number, bool) or not isinstance(number, (int, np.integer)) or int(number) not in LESSONS:
        raise ConfigError(f"lesson must be one of {sorted(LESSONS)}, got {number!r}")
    return LESSONS[int(number)]
