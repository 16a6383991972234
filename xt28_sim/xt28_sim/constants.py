"""Every number that describes the Xt28 forwarder, in one place.

Sources are given per constant:
  [P]   the reference paper (Wiberg et al., "Control of rough terrain vehicles
        using deep reinforcement learning"), section in brackets;
  [S]   docs/specification.md, the project's own account of the paper;
  [E]   an engineering estimate for a dimension the paper does not give, with
        the reasoning next to it.

Coordinates: the *layout frame* has its origin at the centre of the middle
frame at the height of the suspension-arm hinges, x forward, y left, z up
(REP-103).  The simulator's base link is the front frame, whose link frame is
the *reference frame* of the paper: 30 cm behind the cabin [P III-A, Fig. 1].
The rates, the joint names and their order and the articulation's limit are
defined in :mod:`xt28_msgs_py.layout`, the suspension's geometry (arm and
cylinder) in :mod:`xt28_msgs_py.pistons`: the ground floor every package
agrees on; both are re-exported here with the rest of the vehicle's numbers.
"""

from __future__ import annotations

import math

from xt28_msgs_py.layout import (  # noqa: F401 - re-exported: the vehicle's names, orders and rates
    ACTION_ARTICULATION,
    ACTION_SUSPENSION,
    ACTION_WHEELS,
    ACTUATED_JOINTS,
    ARTICULATION_JOINTS,
    ARTICULATION_LIMIT_RAD,
    FRAMES,
    N_ACTIONS,
    N_WHEELS,
    RATES,
    SUSPENSION_JOINTS,
    WHEEL_JOINTS,
    WHEEL_POSITIONS,
    Rates,
)
from xt28_msgs_py.pistons import (  # noqa: F401 - re-exported: the suspension's geometry
    ACTUATOR_ARM_PIN_M,
    ACTUATOR_CHASSIS_PIN_M,
    ARM_ANGLE_MAX_RAD,
    ARM_ANGLE_MIN_RAD,
    ARM_LENGTH_M,
    LEVELLING_LIMIT_DEG,
    TRACK_WIDTH_M,
    WHEEL_TRAVEL_M,
)

GRAVITY_MPS2 = 9.81

# Rates [P IV, S 2] (physics 60 Hz, control 12 Hz) and the names and orders of the action vector, the
# joint-state message and the observation: from xt28_msgs_py.layout (imported above).

# --------------------------------------------------------------------------
# Masses [P III-A: 16 800 kg in all; the split is [E], from the Xt28's layout:
# the front frame carries cabin, engine and hydraulics, the middle frame the
# crane base and bunk front, the rear frame the rear bunk; each wheel station is
# a pendulum arm with a hub motor and a 710/45-26.5-size tyre].
# --------------------------------------------------------------------------
MASS_FRONT_FRAME_KG = 6500.0
MASS_MIDDLE_FRAME_KG = 4000.0
MASS_REAR_FRAME_KG = 3300.0
MASS_ARM_KG = 200.0
MASS_WHEEL_KG = 300.0
TOTAL_MASS_KG = (
    MASS_FRONT_FRAME_KG + MASS_MIDDLE_FRAME_KG + MASS_REAR_FRAME_KG + N_WHEELS * (MASS_ARM_KG + MASS_WHEEL_KG)
)
assert abs(TOTAL_MASS_KG - 16800.0) < 1e-6, TOTAL_MASS_KG
MAX_BUNK_LOAD_KG = 10000.0  # [P VI-D] domain test: 10 000 kg on the load bunk

# --------------------------------------------------------------------------
# Dimensions [E].
# --------------------------------------------------------------------------
WHEEL_RADIUS_M = 0.65  # [E] 710/45-26.5 forestry tyre: ~1.3 m outer diameter
# The track width, the levelling limit, the wheel travel and the arm's length and angles: from
# xt28_msgs_py.pistons (imported above), with the cylinder's pins.

# Axle (wheel-centre) x positions at mid travel, and the frames around them
# [E]: ~6.8 m front-to-rear axle spacing over three frames.
AXLE_X_M = {"front": 3.4, "middle": 0.0, "rear": -3.4}
ARTICULATION_X_M = {"articulation_front": 1.7, "articulation_rear": -1.7}
# ARTICULATION_LIMIT_RAD (each joint +-30 deg: ~6.3 m turning radius): from xt28_msgs_py.layout, the scale of
# the articulation's actions and observations.
ARTICULATION_MAX_SPEED_RADPS = 0.35  # [E] hydraulic steering, ~3 s lock to lock
ARTICULATION_GAIN_PER_S = 3.0  # P gain: target speed = gain * angle error
#: Mechanical end stops of the articulation and suspension joints: the most torque a joint limit
#: may apply [N m] (PyBullet's jointLimitForce).  [E] steel stops are rigid: well above anything
#: the vehicle can put on them (its weight at the lever of its length, 165 kN x 10 m ~ 1.7 MN m); PyBullet's
#: default is far weaker: a 100 kN m yaw torque on the rear frame swung the joint past 290 deg.
END_STOP_TORQUE_NM = 1.0e7

#: Chassis boxes in the layout frame: (x_min, x_max, half_width, z_min, z_max) [E].
#: The frames sit just below the arm hinges (the arms hang on the frame sides),
#: which gives ~0.78 m ground clearance at mid stroke and ~1.3 m fully extended.
FRAME_BOX_M = {
    "front": (1.8, 5.0, 0.7, -0.05, 0.95),
    "middle": (-1.6, 1.6, 0.7, -0.05, 0.75),
    "rear": (-4.9, -1.8, 0.7, -0.05, 0.75),
}
#: Centre of mass of each frame in the layout frame [E]: the front frame's is
#: raised by cabin and engine, the others sit near the frame's middle.
FRAME_COM_M = {"front": (3.3, 0.0, 0.55), "middle": (0.0, 0.0, 0.35), "rear": (-3.3, 0.0, 0.3)}
CABIN_X_M = (3.2, 4.9)  # [E] cabin on the front frame (visual)
#: The paper's reference frame: 30 cm behind the cabin [P Fig. 1], on the
#: front frame, at hinge height.
REFERENCE_X_M = CABIN_X_M[0] - 0.3
#: The load bunk: a load sits on the middle frame, 1.3 m above the hinges [E].
BUNK_LOAD_POSITION_M = (-0.8, 0.0, 1.3)

# --------------------------------------------------------------------------
# Suspension actuators [E]: a linear hydraulic cylinder from a chassis pin C to
# a pin on the arm at distance a from the arm hinge (their geometry, and the
# conversions arm angle <-> piston length <-> action: xt28_msgs_py.pistons).
# --------------------------------------------------------------------------
ACTUATOR_FORCE_LIMIT_N = 270e3  # [P III-A] linear suspension actuators
PISTON_MAX_SPEED_MPS = 0.25  # [E] cylinder speed
PISTON_GAIN_PER_S = 4.0  # P gain: target piston speed = gain * position error

# Suspension compliance [E].  The cylinders are hydro-pneumatic: each one's oil column is sprung by
# the gas of an accumulator, so the piston follows its servo reference through a spring and an
# orifice, not rigidly.  Without it six position-held wheels under one chassis that is rigid in roll
# and pitch are over-constrained: three or four of them carry the machine and the rest hang.
# The paper's wheels are rigid spheres [P III-A]; the tyres' own compliance (in series) is lumped in here.
#: Piston area: the 270 kN force limit at a 25 MPa system pressure (a 117 mm bore) [E].
SUSPENSION_PISTON_AREA_M2 = ACTUATOR_FORCE_LIMIT_N / 25e6
#: Gas spring: stiffness n p A^2 / V of the accumulator's gas (polytropic exponent n = 1.4 for
#: nitrogen in fast strokes) at the cylinders' typical static pressure (the level machine's static
#: cylinder forces are 30-75 kN, i.e. 3-7 MPa on this area) and 0.4 L of gas per cylinder [E].
SUSPENSION_GAS_EXPONENT = 1.4
SUSPENSION_STATIC_PRESSURE_PA = 5.5e6
SUSPENSION_GAS_VOLUME_M3 = 0.4e-3
SUSPENSION_STIFFNESS_N_PER_M = (
    SUSPENSION_GAS_EXPONENT * SUSPENSION_STATIC_PRESSURE_PA * SUSPENSION_PISTON_AREA_M2**2 / SUSPENSION_GAS_VOLUME_M3
)  # 2.2e6 N/m at the piston; ~4e5 N/m at the wheel (the lever ratio ds/dz is 0.42-0.55)
#: Orifice damping: a damping ratio of 0.3 for the sprung mass on one wheel (13.8 t / 6 above the
#: arms), taken at the piston through the mid-stroke lever ratio (0.456) [E]: 2 zeta sqrt(k m).
SUSPENSION_DAMPING_RATIO = 0.3
SUSPENSION_DAMPING_N_S_PER_M = (
    2.0 * SUSPENSION_DAMPING_RATIO
    * math.sqrt(SUSPENSION_STIFFNESS_N_PER_M * (MASS_FRONT_FRAME_KG + MASS_MIDDLE_FRAME_KG + MASS_REAR_FRAME_KG)
                / N_WHEELS / 0.456**2)
)

#: Arm hinge positions in the layout frame: the arm trails, so the hinge is
#: ahead of the axle by L cos(mid angle).
ARM_ANGLE_MID_RAD = 0.5 * (ARM_ANGLE_MIN_RAD + ARM_ANGLE_MAX_RAD)


def _hinge_x(axle: str) -> float:
    return AXLE_X_M[axle] + ARM_LENGTH_M * math.cos(ARM_ANGLE_MID_RAD)


ARM_HINGE_M = {
    w: (_hinge_x(w.split("_")[0]), (0.5 if w.endswith("left") else -0.5) * TRACK_WIDTH_M, 0.0)
    for w in WHEEL_POSITIONS
}
WHEEL_FRAME = {w: w.split("_")[0] for w in WHEEL_POSITIONS}  # which frame carries each arm
#: Per wheel (WHEEL_POSITIONS order): +1 on the left side, -1 on the right (what a roll lifts or lowers).
WHEEL_LEFT_SIGN = tuple(1.0 if w.endswith("left") else -1.0 for w in WHEEL_POSITIONS)
#: Per wheel: +1 on the front frame, 0 on the middle, -1 on the rear (what a pitch lifts or lowers).
WHEEL_FRONT_SIGN = tuple({"front": 1.0, "middle": 0.0, "rear": -1.0}[WHEEL_FRAME[w]] for w in WHEEL_POSITIONS)

# --------------------------------------------------------------------------
# Motors [P III-A, S 2].
# --------------------------------------------------------------------------
ARTICULATION_TORQUE_LIMIT_NM = 50e3
WHEEL_TORQUE_LIMIT_NM = 20e3
WHEEL_SPEED_LIMIT_RADPS = 1.5  # torque clamped above this speed [P III-B]

# --------------------------------------------------------------------------
# Ground contact.
# --------------------------------------------------------------------------
DEFAULT_FRICTION = 0.7  # [P VI-D] training friction
SIDEWALL_ANGLE_RAD = math.radians(60.0)  # [P IV-B] contact < 60 deg from the axle = sidewall
ROLL_LIMIT_RAD = math.radians(25.0)  # [P V] termination
#: Ground clearance at mid travel on flat ground: wheel centre height minus the
#: drop from the hinge to the frame bottom.
GROUND_CLEARANCE_M = WHEEL_RADIUS_M + ARM_LENGTH_M * math.sin(ARM_ANGLE_MID_RAD) + min(
    b[3] for b in FRAME_BOX_M.values()
)
