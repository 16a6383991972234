"""The suspension cylinders: arm angle <-> piston length <-> normalised action, the one conversion that the joint
states (arm angles), the actions and the observation (piston lengths, as fractions of the stroke) share.

Each wheel hangs on a pendulum arm hinged to the chassis.  A linear cylinder joins a chassis pin ``C`` to a pin
on the arm at distance ``a`` from the hinge.  With the arm at angle ``theta`` below the horizontal (pointing
backwards), the arm pin is ``A(theta) = a (-cos theta, -sin theta)`` in the arm's x-z plane (x forward, z up,
hinge at the origin) and the piston length is ``s(theta) = |C - A(theta)|``.  By virtual work, a cylinder force
``F`` gives the hinge torque ``F * ds/dtheta`` (:func:`lever_arm`).  All functions are vectorised over numpy arrays.

The geometry is defined here, on the ground floor of the package graph, because the policy's side needs it as
much as the simulator's (it turns the joint states' arm angles into the observation's piston field);
``xt28_sim.constants`` re-exports these numbers with the rest of the vehicle's.  Sources as there: [P] the paper,
[E] an engineering estimate.
"""

from __future__ import annotations

import math

import numpy as np

# ------------------------------------------------------------------ the wheel's travel and the arm
TRACK_WIDTH_M = 2.2  # [E] wheel-centre spacing; ~2.9 m over the tyres of the real machine
LEVELLING_LIMIT_DEG = 27.5  # [P VI-A] max side slope that allows complete levelling
#: Vertical wheel travel needed to level the chassis on the limit slope:
#: the wheel centres lie on a plane parallel to the slope, so the left/right
#: height difference is track * tan(slope).  "about 1 m" in [P III-A].
WHEEL_TRAVEL_M = TRACK_WIDTH_M * math.tan(math.radians(LEVELLING_LIMIT_DEG))  # 1.145 m

ARM_LENGTH_M = 1.0  # [E] hinge-to-wheel-centre length of the pendulum arm (arms trail)
ARM_ANGLE_MIN_RAD = math.radians(-25.0)  # [E] arm swung up (wheel above the hinge)
#: The lower stop follows from the travel: L (sin(max) - sin(min)) = travel.
ARM_ANGLE_MAX_RAD = math.asin(WHEEL_TRAVEL_M / ARM_LENGTH_M + math.sin(ARM_ANGLE_MIN_RAD))

# ------------------------------------------------------------------ the cylinder [E]
ACTUATOR_CHASSIS_PIN_M = (-0.2, 0.8)  # C = (x, z) relative to the arm hinge
ACTUATOR_ARM_PIN_M = 0.5  # a

_CX, _CZ = ACTUATOR_CHASSIS_PIN_M
_A = ACTUATOR_ARM_PIN_M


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


#: The arm's range in 2001 angles [rad]: a dense table that inverts s(theta) (monotone over the range, checked
#: below), and the angles over which the simulator takes the lever arm's extremes.
ARM_ANGLE_TABLE_RAD = np.linspace(ARM_ANGLE_MIN_RAD, ARM_ANGLE_MAX_RAD, 2001)
_S_TABLE = piston_length(ARM_ANGLE_TABLE_RAD)
if not np.all(np.diff(_S_TABLE) > 0):
    raise AssertionError("suspension geometry: piston length must grow with arm angle over the range")

PISTON_MIN_M = float(_S_TABLE[0])  # fully retracted: wheel at its highest
PISTON_MAX_M = float(_S_TABLE[-1])  # fully extended: wheel at its lowest
PISTON_STROKE_M = PISTON_MAX_M - PISTON_MIN_M
PISTON_MID_M = 0.5 * (PISTON_MIN_M + PISTON_MAX_M)  # mid stroke: action 0, observation 0


def arm_angle(s: np.ndarray | float) -> np.ndarray:
    """Arm angle [rad] for piston length ``s`` [m], clipped to the stroke."""
    return np.interp(np.asarray(s, dtype=float), _S_TABLE, ARM_ANGLE_TABLE_RAD)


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
