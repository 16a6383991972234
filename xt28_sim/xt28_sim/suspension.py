"""Suspension actuator kinematics: piston length <-> arm angle, and the lever arm.

Each wheel hangs on a pendulum arm hinged to the chassis.  A linear cylinder
joins a chassis pin ``C`` to a pin on the arm at distance ``a`` from the hinge.
With the arm at angle ``theta`` below the horizontal (pointing backwards), the
arm pin is ``A(theta) = a (-cos theta, -sin theta)`` in the arm's x-z plane and
the piston length is ``s(theta) = |C - A(theta)|``.  By virtual work, a
cylinder force ``F`` gives the hinge torque ``F * ds/dtheta``, so the 270 kN
force limit becomes a torque limit through the lever arm ``ds/dtheta``.
All functions are vectorised over numpy arrays.
"""

from __future__ import annotations

import numpy as np

from xt28_sim import constants

_CX, _CZ = constants.ACTUATOR_CHASSIS_PIN_M
_A = constants.ACTUATOR_ARM_PIN_M


def piston_length(theta: np.ndarray | float) -> np.ndarray:
    """Piston length [m] at arm angle ``theta`` [rad]."""
    theta = np.asarray(theta, dtype=float)
    dx = _CX + _A * np.cos(theta)
    dz = _CZ + _A * np.sin(theta)
    return np.hypot(dx, dz)


def lever_arm(theta: np.ndarray | float) -> np.ndarray:
    """ds/dtheta [m/rad]: hinge torque per unit cylinder force at ``theta``."""
    theta = np.asarray(theta, dtype=float)
    dx = _CX + _A * np.cos(theta)
    dz = _CZ + _A * np.sin(theta)
    return (-dx * _A * np.sin(theta) + dz * _A * np.cos(theta)) / np.hypot(dx, dz)


# A dense table inverts s(theta) (monotone over the range, checked below).
_THETA_TABLE = np.linspace(constants.ARM_ANGLE_MIN_RAD, constants.ARM_ANGLE_MAX_RAD, 2001)
_S_TABLE = piston_length(_THETA_TABLE)
if not np.all(np.diff(_S_TABLE) > 0):
    raise AssertionError("suspension geometry: piston length must grow with arm angle over the range")

PISTON_MIN_M = float(_S_TABLE[0])  # fully retracted: wheel at its highest
PISTON_MAX_M = float(_S_TABLE[-1])  # fully extended: wheel at its lowest
PISTON_STROKE_M = PISTON_MAX_M - PISTON_MIN_M
PISTON_MID_M = 0.5 * (PISTON_MIN_M + PISTON_MAX_M)  # mid stroke: action 0, observation 0


def arm_angle(s: np.ndarray | float) -> np.ndarray:
    """Arm angle [rad] for piston length ``s`` [m], clipped to the stroke."""
    return np.interp(np.asarray(s, dtype=float), _S_TABLE, _THETA_TABLE)


def piston_action(length_m: np.ndarray | float) -> np.ndarray:
    """The normalised action [-1, 1] that commands piston length ``length_m`` [m] (-1 retracted, 1 extended).

    The observation's piston field (:func:`piston_displacement`) is the same value, computed from mid stroke: the
    two differ by at most one rounding (2.2e-16), and each keeps its arithmetic so that recorded trajectories stay
    bit for bit what they were."""
    return 2.0 * (np.asarray(length_m, dtype=float) - PISTON_MIN_M) / PISTON_STROKE_M - 1.0


def piston_displacement(length_m: np.ndarray | float) -> np.ndarray:
    """The observation's piston field: displacement from mid stroke over half the stroke (-1 retracted, +1
    extended; the value of :func:`piston_action`, up to one rounding)."""
    return (np.asarray(length_m, dtype=float) - PISTON_MID_M) / (0.5 * PISTON_STROKE_M)


def piston_length_of_action(action: np.ndarray | float) -> np.ndarray:
    """The piston length [m] a normalised action [-1, 1] commands (the inverse of :func:`piston_action`)."""
    return PISTON_MIN_M + 0.5 * (np.asarray(action, dtype=float) + 1.0) * PISTON_STROKE_M


def torque_limit(theta: np.ndarray | float) -> np.ndarray:
    """Hinge torque limit [N m] from the cylinder force limit at ``theta``."""
    return constants.ACTUATOR_FORCE_LIMIT_N * np.abs(lever_arm(theta))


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
