"""Episode start, target sampling and episode-end rules [P V, docs/specification.md §8]."""

from __future__ import annotations

import math

import numpy as np

from xt28_msgs_py.layout import TARGET_DISTANCE_DEFAULT_M, Pose2D  # noqa: F401 - re-exported (r_0: the layout's)
from xt28_sim import constants
from xt28_sim.reward import TARGET_DISTANCE_M
from xt28_sim.sensors import wrap_angle

START_BOX_M = 1.0  # x0, y0 in [-1, 1] m around the terrain centre


# Episode-end reasons (info["reason"]); success is TARGET_REACHED.
RUNNING = "running"
TARGET_REACHED = "target_reached"
PASSED_TARGET = "passed_target"
ROLL_LIMIT = "roll_limit"
CHASSIS_CONTACT = "chassis_contact"
FELL_THROUGH = "fell_through"
OFF_TERRAIN = "off_terrain"
TIME_LIMIT = "time_limit"
END_REASONS = (TARGET_REACHED, PASSED_TARGET, ROLL_LIMIT, CHASSIS_CONTACT, FELL_THROUGH, OFF_TERRAIN, TIME_LIMIT)


def sample_start(rng: np.random.Generator, centre_xy: tuple[float, float] = (0.0, 0.0)) -> Pose2D:
    """Start pose: x0, y0 uniform in [-1, 1] m about ``centre_xy``, heading uniform in [0, 2 pi)."""
    x, y = rng.uniform(-START_BOX_M, START_BOX_M, size=2)
    return Pose2D(centre_xy[0] + float(x), centre_xy[1] + float(y), float(rng.uniform(0.0, 2.0 * math.pi)))


def sample_arc_angle(rng: np.random.Generator, phi_max: float) -> float:
    """phi in [-phi_max, phi_max] with density proportional to phi^2 (more likely near the edges)."""
    u = rng.uniform(-1.0, 1.0)
    return float(phi_max * math.copysign(abs(u) ** (1.0 / 3.0), u))


def sample_target(
    rng: np.random.Generator, start: Pose2D, phi_max: float, distance_m: float = TARGET_DISTANCE_DEFAULT_M
) -> Pose2D:
    """Target ``distance_m`` away at angle phi from the start heading; heading phi +- U(phi_max / 2)."""
    phi = sample_arc_angle(rng, phi_max)
    direction = start.heading + phi
    heading = direction + rng.uniform(-0.5 * phi_max, 0.5 * phi_max)
    return Pose2D(
        start.x + distance_m * math.cos(direction),
        start.y + distance_m * math.sin(direction),
        float(wrap_angle(heading)),
    )


def target_in_frame(target: Pose2D, ref_xy: np.ndarray, yaw: float) -> tuple[np.ndarray, float, float]:
    """Target x, y in the heading-aligned reference frame [m], heading error Psi [rad], distance d [m]."""
    dx, dy = target.x - float(ref_xy[0]), target.y - float(ref_xy[1])
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([c * dx + s * dy, -s * dx + c * dy])
    return local, float(wrap_angle(target.heading - yaw)), float(np.hypot(dx, dy))


def passed_target(target: Pose2D, ref_xy: np.ndarray, margin_m: float = TARGET_DISTANCE_M) -> bool:
    """The vehicle moved beyond the target: past the line through it, across its heading, by ``margin_m``."""
    along = (ref_xy[0] - target.x) * math.cos(target.heading) + (ref_xy[1] - target.y) * math.sin(target.heading)
    return along > margin_m


def rolled_over(roll_rad: float) -> bool:
    return abs(roll_rad) > constants.ROLL_LIMIT_RAD
