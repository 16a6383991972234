"""Sensor models as pure functions of the vehicle's kinematic state (no PyBullet here).

Definitions (SPEC section 3), per wheel:

* longitudinal slip ``lambda = (v_fwd - omega R) / max(|v_fwd|, v_eps)``, where
  ``v_fwd`` is the wheel centre's speed along the wheel's rolling direction and
  ``omega R`` the tyre surface speed; the guard ``v_eps`` keeps it finite at
  standstill, and it is clipped to [-1, 1] (a locked or spinning wheel);
* slip angle ``alpha = atan2(v_lat, max(|v_fwd|, v_eps))``: the angle between
  the wheel's direction and its travel, 0 at standstill;
* normal load: the sum of the contact normal forces on the wheel, over the
  vehicle's weight;
* a sidewall contact: a contact point whose direction from the wheel centre is
  less than 60 deg from the rotation axis [P IV-B].
"""

from __future__ import annotations

import math

import numpy as np

from xt28_sim import constants as C

SLIP_SPEED_GUARD_MPS = 0.1  # v_eps
_COS2_SIDEWALL = float(np.cos(C.SIDEWALL_ANGLE_RAD) ** 2)
Z_UP = np.array([0.0, 0.0, 1.0])

# Local height map [P III-B]: 15 m along the heading x 10 m across, 30 x 20 cells.
HEIGHTMAP_SHAPE = (30, 20)
HEIGHTMAP_CELLS = HEIGHTMAP_SHAPE[0] * HEIGHTMAP_SHAPE[1]
HEIGHTMAP_CELL_M = 0.5
HEIGHTMAP_RANGE_M = 2.5  # heights clipped to +-2.5 m (the 5 m terrain height range), then mapped to [0, 1]
#: Cell-centre offsets in the vehicle's heading frame: row i is x = 7.25 - 0.5 i
#: (front row first), column j is y = 4.75 - 0.5 j (left column first).
HEIGHTMAP_X_M = (HEIGHTMAP_SHAPE[0] - 1) / 2 * HEIGHTMAP_CELL_M - HEIGHTMAP_CELL_M * np.arange(HEIGHTMAP_SHAPE[0])
HEIGHTMAP_Y_M = (HEIGHTMAP_SHAPE[1] - 1) / 2 * HEIGHTMAP_CELL_M - HEIGHTMAP_CELL_M * np.arange(HEIGHTMAP_SHAPE[1])
_HM_X, _HM_Y = np.meshgrid(HEIGHTMAP_X_M, HEIGHTMAP_Y_M, indexing="ij")  # (30, 20)


def clip(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``np.clip`` for the hot path: the same values (max then min), without its Python wrapper's cost."""
    return np.minimum(np.maximum(x, lo), hi)


def _rows(a) -> list:
    """The rows of an (n, 3) array (or a sequence of 3-sequences) as Python lists: on six wheels
    a loop over floats is several times faster than numpy's per-call cost, with the same values."""
    return a.tolist() if isinstance(a, np.ndarray) else a


def wheel_slip(
    velocities: np.ndarray, axles: np.ndarray, angular_velocities: np.ndarray, radius_m: float = C.WHEEL_RADIUS_M
) -> tuple[np.ndarray, np.ndarray]:
    """Longitudinal slip (6,) [-] and slip angle (6,) [rad] of each wheel.

    Args (each an (n, 3) array or a list of n (x, y, z) rows):
        velocities: wheel-centre velocities in the world [m/s].
        axles: unit rotation axes in the world (pointing left).
        angular_velocities: wheel angular velocities in the world [rad/s].

    The rolling direction is the horizontal axle x up, the lateral direction the
    horizontal axle; the surface speed is the spin about the axle times the radius.
    """
    slip, v_lat, guard = [], [], []
    for (vx, vy, _), (ax, ay, az), (wx, wy, wz) in zip(
        _rows(velocities), _rows(axles), _rows(angular_velocities), strict=True
    ):
        n = math.sqrt(ax * ax + ay * ay)
        v_fwd = vx * (ay / n) + vy * (-ax / n)
        g = max(abs(v_fwd), SLIP_SPEED_GUARD_MPS)
        surface = (wx * ax + wy * ay + wz * az) * radius_m
        slip.append(min(max((v_fwd - surface) / g, -1.0), 1.0))
        v_lat.append(vx * (ax / n) + vy * (ay / n))
        guard.append(g)
    return np.array(slip), np.arctan2(v_lat, guard)


def is_sidewall(contact_points: np.ndarray, centres: np.ndarray, axles: np.ndarray) -> np.ndarray:
    """Whether each contact point (n, 3) on a wheel (centre (n, 3), unit axle (n, 3)) is on the sidewall."""
    flags = []
    for (px, py, pz), (cx, cy, cz), (ax, ay, az) in zip(_rows(contact_points), _rows(centres), _rows(axles),
                                                        strict=True):
        rx, ry, rz = px - cx, py - cy, pz - cz
        along = rx * ax + ry * ay + rz * az
        # |cos(angle to the axis)| > cos 60 deg, without the square roots
        flags.append(along * along > _COS2_SIDEWALL * (rx * rx + ry * ry + rz * rz))
    return np.array(flags, dtype=bool)


def heightmap_points(
    ref_xy: np.ndarray, yaw: float, out: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """World x, y (30, 20) of the local height map's cell centres around ``ref_xy`` with heading ``yaw``
    (written into ``out``, two (30, 20) arrays, if given)."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = (np.empty(HEIGHTMAP_SHAPE), np.empty(HEIGHTMAP_SHAPE)) if out is None else out
    # x = ref_x + c X - s Y and y = ref_y + s X + c Y, evaluated in that order
    np.multiply(c, _HM_X, out=x)
    x += ref_xy[0]
    x -= s * _HM_Y
    np.multiply(s, _HM_X, out=y)
    y += ref_xy[1]
    y += c * _HM_Y
    return x, y


def scale_heightmap(relative_m: np.ndarray) -> np.ndarray:
    """Relative heights [m] -> [0, 1]: clip to +-2.5 m, map linearly (0.5 = level with the vehicle)."""
    return (clip(relative_m, -HEIGHTMAP_RANGE_M, HEIGHTMAP_RANGE_M) + HEIGHTMAP_RANGE_M) / (2 * HEIGHTMAP_RANGE_M)


def roll_pitch_yaw(R: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw [rad] (intrinsic z-y-x, i.e. world-frame roll and pitch) of a rotation matrix."""
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    pitch = math.asin(max(-1.0, min(1.0, -float(R[2, 0]))))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    return roll, pitch, yaw


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle wrapped to [-pi, pi) (a float for a Python or numpy scalar, else an array)."""
    if isinstance(a, float):  # (Python's float % rounds exactly as numpy's remainder)
        return (a + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
