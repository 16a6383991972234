"""Sensor models as pure functions of the vehicle's kinematic state (no PyBullet here).

Definitions (docs/specification.md §4), per wheel:

* longitudinal slip ``lambda = (v_fwd - omega R) / max(|v_fwd|, v_eps)``, where
  ``v_fwd`` is the wheel centre's 3-D velocity relative to the (static) ground
  along the rolling direction ``e = axle x n`` (``n`` the contact normal: the
  rolling direction lies in the contact plane, so on a slope the speed along
  the slope counts, not its horizontal part) and ``omega R`` the tyre surface
  speed at the contact point relative to the wheel centre, ``R omega . (n x e)``
  (the spin about the axle times the radius where the contact is under the
  tread's middle; a sphere touching off its equator rolls on a smaller circle);
  the guard ``v_eps`` keeps
  it finite at standstill, and it is clipped to [-1, 1] (a locked or spinning wheel);
* slip angle ``alpha = atan2(v_lat, max(|v_fwd|, v_eps))``, ``v_lat`` along
  ``n x e`` (the axle's direction in the contact plane): the angle between the
  wheel's direction and its travel, 0 at standstill;
* a wheel without ground contact has slip and slip angle 0 (its load of 0 says
  that it is in the air): a free wheel's spin is not slip against the ground;
* normal load: the sum of the contact normal forces on the wheel, over the
  vehicle's weight;
* the vehicle reports loads, slip and slip angle as the mean over a control
  period's physics sub-steps (:meth:`xt28_sim.vehicle.Vehicle.take_wheel_readings`);
* a sidewall contact: a contact point whose direction from the wheel centre is
  less than 60 deg from the rotation axis [P IV-B].
"""

from __future__ import annotations

import math

import numpy as np

from xt28_msgs_py.layout import HEIGHTMAP_SHAPE  # noqa: F401 - re-exported (the elevation message's shape)
from xt28_sim import constants

SLIP_SPEED_GUARD_MPS = 0.1  # v_eps
_COS2_SIDEWALL = float(np.cos(constants.SIDEWALL_ANGLE_RAD) ** 2)
Z_UP = np.array([0.0, 0.0, 1.0])

# Local height map [P III-B]: 15 m along the heading x 10 m across, 30 x 20 cells (its scaling into the
# observation: xt28_msgs_py.observation.scale_heightmap).
HEIGHTMAP_CELL_M = 0.5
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
    velocities, axles, angular_velocities, normals, radius_m: float = constants.WHEEL_RADIUS_M
) -> tuple[list[float], list[float]]:
    """Longitudinal slip [-] and slip angle [rad] of each wheel, as two lists (module docstring).

    Args (each a sequence of n (x, y, z) rows, or an (n, 3) array, world frame):
        velocities: wheel-centre velocities [m/s].
        axles: unit rotation axes (pointing left).
        angular_velocities: wheel angular velocities [rad/s].
        normals: per wheel the unit contact normal (pointing out of the ground), or None for a
            wheel without contact (its slip and slip angle are 0).
    """
    slip, angle = [], []
    for v, a, w, n in zip(_rows(velocities), _rows(axles), _rows(angular_velocities), _rows(normals), strict=True):
        s, alpha = wheel_slip_one(v, a, w, n, radius_m) if n is not None else (0.0, 0.0)
        slip.append(s)
        angle.append(alpha)
    return slip, angle


def wheel_slip_one(
    velocity, axle, angular_velocity, normal, radius_m: float = constants.WHEEL_RADIUS_M
) -> tuple[float, float]:
    """:func:`wheel_slip` of one wheel in contact (``normal`` its unit contact normal; each argument an
    (x, y, z) sequence of floats): (slip, slip angle)."""
    vx, vy, vz = velocity
    ax, ay, az = axle
    wx, wy, wz = angular_velocity
    nx, ny, nz = normal
    ex, ey, ez = ay * nz - az * ny, az * nx - ax * nz, ax * ny - ay * nx  # rolling direction axle x n
    norm = math.sqrt(ex * ex + ey * ey + ez * ez)
    if norm < 1e-6:  # the axle along the normal: the wheel lies on its side, nothing rolls
        return 0.0, 0.0
    ex, ey, ez = ex / norm, ey / norm, ez / norm
    lx, ly, lz = ny * ez - nz * ey, nz * ex - nx * ez, nx * ey - ny * ex  # n x e: lateral, in the plane
    v_fwd = vx * ex + vy * ey + vz * ez
    v_lat = vx * lx + vy * ly + vz * lz
    g = max(abs(v_fwd), SLIP_SPEED_GUARD_MPS)
    # the tyre's speed at the contact point -R n relative to the centre, along e: R omega . (n x e);
    # for a spin w about the axle that is w R cos(beta), beta the contact's angle off the tread's
    # middle plane (a sphere rolls on a smaller circle where it touches off its equator)
    surface = (wx * lx + wy * ly + wz * lz) * radius_m
    return min(max((v_fwd - surface) / g, -1.0), 1.0), math.atan2(v_lat, g)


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
