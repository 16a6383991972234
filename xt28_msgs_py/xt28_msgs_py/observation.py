"""The 634-value observation: its one layout (order, units, scaling), shared by the simulator's env and the
policy's ROS side (the ground floor of the package graph: no simulator, no ROS here).

Layout version 1.  Each field is given in physical units to :func:`assemble`,
which scales it as listed and writes it at its place:

=====  =====================  =====  ==============================  =========================
index  field                  size   physical input                  stored as
=====  =====================  =====  ==============================  =========================
0      target_xy              2      target x, y in the reference    metres / 20 (r_0)
                                     frame (heading-aligned) [m]
2      target_heading         1      heading error Psi [rad]         Psi / pi, in [-1, 1)
3      linear_velocity        3      reference-frame velocity in     m/s
                                     the body frame [m/s]
6      roll_pitch             2      roll, pitch in the world [rad]  rad
8      articulation           2      articulation angles [rad]       angle / 30 deg
10     piston                 6      piston displacement from mid    displacement / half stroke
                                     stroke [m]                      (-1 retracted, 1 extended)
16     slip                   6      longitudinal slip [-]           as is, in [-1, 1]
22     slip_angle             6      slip angle [rad]                rad
28     wheel_load             6      normal load / vehicle weight    as is (1/6 each when even)
34     heightmap              600    (30, 20) heights relative to    clip +-2.5 m, map to [0, 1]
                                     the terrain under the ref. [m]  (row-major, front row
                                                                     first, left column first)
=====  =====================  =====  ==============================  =========================

3 + 3 + 2 + 2 + 6 + 6 + 6 + 6 + 600 = 634.  Wheel order: :data:`xt28_msgs_py.layout.WHEEL_POSITIONS`; the
piston field through :func:`xt28_msgs_py.pistons.piston_displacement`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from xt28_msgs_py import pistons
from xt28_msgs_py.errors import Xt28MsgsError
from xt28_msgs_py.layout import ARTICULATION_LIMIT_RAD, HEIGHTMAP_SHAPE, TARGET_DISTANCE_DEFAULT_M

LAYOUT_VERSION = 1

HEIGHTMAP_CELLS = HEIGHTMAP_SHAPE[0] * HEIGHTMAP_SHAPE[1]
HEIGHTMAP_RANGE_M = 2.5  # heights clipped to +-2.5 m (the 5 m terrain height range), then mapped to [0, 1]


@dataclass(frozen=True)
class Field:
    name: str
    size: int
    unit: str
    scaling: str


FIELDS: tuple[Field, ...] = (
    Field("target_xy", 2, "m", "/ 20 m"),
    Field("target_heading", 1, "rad", "/ pi"),
    Field("linear_velocity", 3, "m/s", "1"),
    Field("roll_pitch", 2, "rad", "1"),
    Field("articulation", 2, "rad", "/ articulation limit (30 deg)"),
    Field("piston", 6, "m", "/ half piston stroke, from mid stroke"),
    Field("slip", 6, "-", "1"),
    Field("slip_angle", 6, "rad", "1"),
    Field("wheel_load", 6, "weight", "1"),
    Field("heightmap", HEIGHTMAP_CELLS, "m", "clip +-2.5 m -> [0, 1]"),
)


def _slices() -> dict[str, slice]:
    out, i = {}, 0
    for f in FIELDS:
        out[f.name] = slice(i, i + f.size)
        i += f.size
    return out


SLICES: dict[str, slice] = _slices()
OBS_SIZE = sum(f.size for f in FIELDS)
N_PROPRIOCEPTIVE = SLICES["heightmap"].start  # 34 values before the height map
assert OBS_SIZE == 634, OBS_SIZE

#: (name, slice, size) of each field, in order
_PLACES = tuple((f.name, SLICES[f.name], f.size) for f in FIELDS)
# assemble() builds its parts in this order: keep it FIELDS' order
if tuple(f.name for f in FIELDS) != ("target_xy", "target_heading", "linear_velocity", "roll_pitch", "articulation",
                                     "piston", "slip", "slip_angle", "wheel_load", "heightmap"):
    raise AssertionError("observation FIELDS changed order: update assemble() (and LAYOUT_VERSION)")


class ObservationError(Xt28MsgsError, ValueError):
    """An observation part has the wrong shape or is not finite."""


def assemble(
    *,
    target_xy: np.ndarray,
    target_heading: float,
    linear_velocity: np.ndarray,
    roll_pitch: np.ndarray,
    articulation: np.ndarray,
    piston_length: np.ndarray,
    slip: np.ndarray,
    slip_angle: np.ndarray,
    wheel_load: np.ndarray,
    heightmap_m: np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """The (634,) float32 observation from its parts in physical units (see the module table).

    ``piston_length`` is the absolute piston length [m]; ``heightmap_m`` the
    (30, 20) relative heights [m].
    """
    parts = (  # in the order of FIELDS
        np.asarray(target_xy, dtype=float) / TARGET_DISTANCE_DEFAULT_M,  # (r_0)
        np.asarray([target_heading], dtype=float) / np.pi,
        np.asarray(linear_velocity, dtype=float),
        np.asarray(roll_pitch, dtype=float),
        np.asarray(articulation, dtype=float) / ARTICULATION_LIMIT_RAD,
        pistons.piston_displacement(piston_length),
        np.asarray(slip, dtype=float),
        np.asarray(slip_angle, dtype=float),
        np.asarray(wheel_load, dtype=float),
        scale_heightmap(np.asarray(heightmap_m, dtype=float)),
    )
    obs = np.empty(OBS_SIZE, dtype=np.float32) if out is None else out
    for (name, where, size), part in zip(_PLACES, parts, strict=True):
        v = part.ravel()
        if v.size != size:
            raise ObservationError(f"observation field '{name}' needs {size} values, got {v.size}")
        obs[where] = v
    if not np.isfinite(obs).all():
        bad = [f.name for f in FIELDS if not np.isfinite(obs[SLICES[f.name]]).all()]
        raise ObservationError(f"observation has non-finite values in {bad}")
    return obs


def scale_heightmap(relative_m: np.ndarray) -> np.ndarray:
    """Relative heights [m] -> [0, 1]: clip to +-2.5 m, map linearly (0.5 = level with the vehicle)."""
    clipped = np.minimum(np.maximum(relative_m, -HEIGHTMAP_RANGE_M), HEIGHTMAP_RANGE_M)  # (np.clip's values)
    return (clipped + HEIGHTMAP_RANGE_M) / (2 * HEIGHTMAP_RANGE_M)


def split(obs: np.ndarray) -> dict[str, np.ndarray]:
    """The stored (scaled) fields of an observation, by name (the height map as (30, 20))."""
    obs = np.asarray(obs)
    if obs.shape[-1:] != (OBS_SIZE,):
        raise ObservationError(f"observation must have {OBS_SIZE} values in its last axis, got shape {obs.shape}")
    out = {f.name: obs[..., SLICES[f.name]] for f in FIELDS}
    out["heightmap"] = out["heightmap"].reshape(*obs.shape[:-1], *HEIGHTMAP_SHAPE)
    return out
