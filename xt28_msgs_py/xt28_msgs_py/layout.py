"""The ROS-free facts every package of the stack agrees on: rates, joint names and order, the height
map's shape, the scales of the articulation and the target distance, the control period, command outcomes, a
horizontal pose and the documented config field (the observation's layout: :mod:`xt28_msgs_py.observation`; the
suspension's arm angle <-> piston <-> action conversion: :mod:`xt28_msgs_py.pistons`).

This is the ground floor of the package graph (``xt28_msgs_py`` depends on no other package of the
stack; ``xt28_sim``, ``xt28_waypoints`` and ``xt28_policy`` import these from here, ``xt28_sim.constants``
re-exports the vehicle's names with the rest of its numbers).  No ROS import here: the simulator's core
and the trainer use it without rclpy.
"""

from __future__ import annotations

import dataclasses
import math
import signal
from dataclasses import dataclass
from typing import Any

import numpy as np


# ------------------------------------------------------------------ rates [P IV]
@dataclass(frozen=True)
class Rates:
    """Physics and control rates; the env, the sim node and the policy node read these."""

    physics_hz: float = 60.0  # [P IV] simulation rate
    control_hz: float = 12.0  # [P IV] f_control

    @property
    def physics_dt_s(self) -> float:
        return 1.0 / self.physics_hz

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.control_hz

    @property
    def substeps(self) -> int:
        """Physics steps per control step (5)."""
        return int(round(self.physics_hz / self.control_hz))


RATES = Rates()
#: Control period in integer nanoseconds: sim time advances by exactly this per control step, and an
#: rclpy timer of period ``RATES.control_dt_s`` ticks at exactly these instants.
CONTROL_PERIOD_NS = int(RATES.control_dt_s * 1e9)
PHYSICS_PERIOD_NS = CONTROL_PERIOD_NS // RATES.substeps

# ------------------------------------------------------------------ names and order
#: The action vector, the joint-state message, the command and the observation all use these orders.
WHEEL_POSITIONS = ("front_left", "front_right", "middle_left", "middle_right", "rear_left", "rear_right")
FRAMES = ("front", "middle", "rear")
ARTICULATION_JOINTS = ("articulation_front", "articulation_rear")
SUSPENSION_JOINTS = tuple(f"suspension_{w}" for w in WHEEL_POSITIONS)
WHEEL_JOINTS = tuple(f"wheel_{w}" for w in WHEEL_POSITIONS)
ACTUATED_JOINTS = ARTICULATION_JOINTS + SUSPENSION_JOINTS + WHEEL_JOINTS  # 14, action order
N_WHEELS = len(WHEEL_POSITIONS)
N_ACTIONS = len(ACTUATED_JOINTS)
#: Slices of the 14-vector action (and of JointState order).
ACTION_ARTICULATION = slice(0, 2)
ACTION_SUSPENSION = slice(2, 8)
ACTION_WHEELS = slice(8, 14)

#: The local height map: 30 x 20 cells of 0.5 m (15 m along the heading, 10 m across) [P III-B, Fig. 1].
HEIGHTMAP_SHAPE = (30, 20)

# ------------------------------------------------------------------ scales of the actions and the observation
#: Each articulation joint turns +-30 deg [E] (~6.3 m turning radius): an articulation action of +-1 asks for
#: it, and the observation gives the angles over it.
ARTICULATION_LIMIT_RAD = math.radians(30.0)
#: r_0, the distance of an episode's target from its start [P V; docs/specification.md §8]; the observation gives the
#: target's x, y over it.
TARGET_DISTANCE_DEFAULT_M = 20.0

# ------------------------------------------------------------------ command outcomes
ACCEPTED = "accepted"
CLAMPED = "clamped"
REJECT_LENGTH = "wrong_length"
REJECT_NAMES = "wrong_names"
REJECT_NONFINITE = "non_finite"
REJECT_STALE = "stale"
#: The simulator's command counters, by the names under which ``sim/status`` reports them (in this order) and a
#: recording's reader finds them: the fields of ``xt28_sim.sim_core.CommandCounters``.
SIM_STATUS_COUNTERS = ("accepted", "clamped", "rejected_length", "rejected_non_finite", "rejected_names", "stale",
                       "watchdog_trips", "late")
#: A command's ``velocity`` entry on a wheel joint at or above this asks for the wheel brakes (safe stop).
BRAKE_REQUEST_THRESHOLD = 0.5


# ------------------------------------------------------------------ a pose
@dataclass(frozen=True)
class Pose2D:
    """A horizontal pose: x, y [m] and heading [rad] in the world (map) frame."""

    x: float
    y: float
    heading: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])


#: set by a supervisor of node processes (xt28-bringup --processes) to its pid: each node ends itself once that
#: process is gone (xt28_msgs_py.spin.watch_parent)
PARENT_PID_ENV = "XT28_PARENT_PID"
#: how long a node's clean-up may take, and a node whose supervisor is gone may live on [s] (xt28_msgs_py.spin);
#: a supervisor waits longer than this for a node it stopped, so that a hung one says where it hung first
CLEANUP_LIMIT_S = 20
#: a node that should be ending is sent SIGTERM again this often until it has (its supervisor's stop, the parent
#: watch): rclpy was seen to miss a signal, and a node already ending takes another as the first [s]
RESEND_S = 5.0
#: on this signal a node run by xt28_msgs_py.spin writes every thread's Python stack to stderr (its log) and goes
#: on: what a supervisor asks of a node that has not ended, before it kills it
STACKS_SIGNAL = signal.SIGUSR1


# ------------------------------------------------------------------ config fields
def param(default: Any, doc: str) -> Any:
    """A dataclass field with a default and a doc (``xt28_msgs_py.params.declare_config`` makes it a ROS
    parameter whose description is the doc): the field of every node configuration of the stack."""
    return dataclasses.field(default=default, metadata={"doc": doc})


def diagnostic_values(msg: Any) -> dict[str, str]:
    """The key/values of a ``diagnostic_msgs/DiagnosticArray`` (sim/status, policy/status, route/progress: one
    status each; of several, a later key wins), from a message or a recording's decoded copy of one."""
    return {kv.key: kv.value for status in msg.status for kv in status.values}
