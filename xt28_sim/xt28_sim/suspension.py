"""The suspension's physics: the cylinders' torque limit, the wheel's drop, the static loads and the preload.

The kinematics (arm angle <-> piston length <-> normalised action, the lever arm) are in
:mod:`xt28_msgs_py.pistons`, shared with the policy's side.  All functions are vectorised over numpy arrays.
"""

from __future__ import annotations

import numpy as np

from xt28_msgs_py import pistons
from xt28_sim import constants


def torque_limit(theta: np.ndarray | float) -> np.ndarray:
    """Hinge torque limit [N m] from the cylinder force limit at ``theta``."""
    return constants.ACTUATOR_FORCE_LIMIT_N * np.abs(pistons.lever_arm(theta))


def wheel_drop(theta: np.ndarray | float) -> np.ndarray:
    """Wheel centre below the hinge [m] (negative: above)."""
    return constants.ARM_LENGTH_M * np.sin(np.asarray(theta, dtype=float))


# ---------------------------------------------------------------------------- static loads and preload
#: The mass that hangs on an arm outside the springs, as a point mass at the wheel centre:
#: the wheel and half the arm (its centre of mass is mid-arm) [kg].
HANGING_MASS_KG = constants.MASS_WHEEL_KG + 0.5 * constants.MASS_ARM_KG


def centre_of_mass_x(load_kg: float = 0.0) -> float:
    """x of the whole vehicle's centre of mass in the layout frame [m], straight, arms at mid stroke,
    with ``load_kg`` on the bunk."""
    arm_x = constants.ARM_LENGTH_M * np.cos(constants.ARM_ANGLE_MID_RAD)
    moment = sum(
        m * constants.FRAME_COM_M[f][0]
        for f, m in (
            ("front", constants.MASS_FRONT_FRAME_KG),
            ("middle", constants.MASS_MIDDLE_FRAME_KG),
            ("rear", constants.MASS_REAR_FRAME_KG),
        )
    )
    for w in constants.WHEEL_POSITIONS:
        axle = constants.AXLE_X_M[constants.WHEEL_FRAME[w]]
        moment += constants.MASS_WHEEL_KG * axle + constants.MASS_ARM_KG * (axle + 0.5 * arm_x)
    moment += load_kg * constants.BUNK_LOAD_POSITION_M[0]
    return float(moment / (constants.TOTAL_MASS_KG + load_kg))


def static_wheel_loads(load_kg: float = 0.0) -> np.ndarray:
    """(6,) normal loads [N] of the straight, level vehicle at rest, wheel order.

    Six wheels under one chassis that is rigid in roll and pitch are statically
    indeterminate; with equal suspension springs the loads are linear in the axle
    position, N_i = W / 6 + W x_cm x_i / sum_j x_j^2 (the axles are symmetric about
    the middle one, so sum_j x_j = 0), which the vertical force and pitch moment fix.
    """
    weight = (constants.TOTAL_MASS_KG + load_kg) * constants.GRAVITY_MPS2
    x = np.array([constants.AXLE_X_M[constants.WHEEL_FRAME[w]] for w in constants.WHEEL_POSITIONS])
    return weight / constants.N_WHEELS + weight * centre_of_mass_x(load_kg) * x / float(np.sum(x * x))


def hold_torque_scale(load_kg: float = 0.0) -> np.ndarray:
    """(6,) the suspension preload per wheel as hinge torque / cos(theta) [N m].

    The cylinder's static pressure carries the wheel's level static load minus
    the hanging mass at the wheel centre's horizontal distance from the hinge,
    L cos(theta): tau_hold(theta) = (N_i - m_hang g) L cos(theta).
    """
    return (static_wheel_loads(load_kg) - HANGING_MASS_KG * constants.GRAVITY_MPS2) * constants.ARM_LENGTH_M
