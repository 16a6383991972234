"""The simulator node's core, without ROS: an :class:`~xt28_sim.env.Xt28Env` stepped by commands.

It owns one environment (terrain, vehicle, physics client) and exposes:

* :meth:`SimCore.submit`: validate a 14-action command (length, finiteness,
  range: out-of-range values are clamped and counted; anything else is
  rejected, counted and never applied) and hold it;
* :meth:`SimCore.advance`: one control period (5 physics steps at 60 Hz)
  under the held command through the environment's own two halves of
  ``Xt28Env.step`` (``Xt28Env.drive`` + ``Xt28Env.measure``), with the
  command watchdog: no valid command for ``watchdog_timeout_s`` of sim time ->
  wheels braked, articulation and suspensions held where they are;
* :attr:`SimCore.state`: a :class:`SimState`, everything the node publishes.

Sim time is integer nanoseconds: it starts at one control period and grows by
``CONTROL_PERIOD_NS`` per control step, across resets too (ROS time never
runs backwards).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from xt28_msgs_py.layout import (  # noqa: F401 - the command outcomes are re-exported
    ACCEPTED,
    CLAMPED,
    CONTROL_PERIOD_NS,
    PHYSICS_PERIOD_NS,
    REJECT_LENGTH,
    REJECT_NAMES,
    REJECT_NONFINITE,
    REJECT_STALE,
    TARGET_DISTANCE_DEFAULT_M,
    Pose2D,
    param,
)
from xt28_sim import constants
from xt28_sim.env import Xt28Env
from xt28_sim.errors import ConfigError, Xt28SimError, require
from xt28_sim.lessons import LESSONS
from xt28_sim.terrain_spec import load_terrain_spec  # noqa: F401 - re-exported (the one parser)

MODES = ("lockstep", "realtime")


class SimCoreError(Xt28SimError):
    """The simulator core cannot be built from its configuration (terrain, pose)."""



@dataclass(frozen=True)
class SimConfig:
    """Simulator configuration; the sim node declares one ROS parameter per field."""

    mode: str = param("lockstep", "lockstep: one control period per command; realtime: 60 Hz paced to the wall clock")
    lesson: int = param(1, "curriculum lesson 1-4 (terrain generator and lesson boulders)")
    terrain: str = param("", "'' = the lesson's procedural terrain; a shipped terrain name (forest_route), a DEM path "
                             "or a laser scan (.laz/.las)")
    terrain_seed: int = param(0, "seed of the procedural terrain")
    friction: float = param(constants.DEFAULT_FRICTION, "tyre-ground friction coefficient mu [-]")
    load_kg: float = param(0.0, "load on the bunk [kg], 0-10000")
    start_x: float = param(0.0, "start x of base_link in map [m]")
    start_y: float = param(0.0, "start y of base_link in map [m]")
    start_heading: float = param(0.0, "start heading [rad]")
    target_x: float = param(TARGET_DISTANCE_DEFAULT_M,
                             "episode target x [m]: only places lesson 2-3 boulders between start and it")
    target_y: float = param(0.0, "episode target y [m]")
    target_heading: float = param(0.0, "episode target heading [rad]")
    seed: int = param(0, "episode seed (suspension warm-up offsets, lesson boulders)")
    watchdog_timeout_s: float = param(0.25, "no valid command for this long (sim time) -> wheels braked [s]")
    real_time_factor: float = param(1.0, "realtime mode: sim seconds per wall second")
    heartbeat_s: float = param(0.25, "lockstep: re-publish the latest state after this wall time without command [s]")
    policy_lost_s: float = param(2.0, "lockstep: after this wall time without a command answering the state (once "
                                      "one has), the policy is taken for gone: the simulation runs on without "
                                      "commands until its watchdog has braked the vehicle [s]; 0: never")
    max_sim_s: float = param(0.0, "stop advancing after this much simulated time since the reset [s]; 0: never")

    def __post_init__(self) -> None:
        require(self.mode in MODES, ConfigError, f"mode must be one of {MODES}, got {self.mode!r}")
        require(self.lesson in LESSONS, ConfigError, f"lesson must be one of {sorted(LESSONS)}, got {self.lesson!r}")
        for name in ("start_x", "start_y", "start_heading", "target_x", "target_y", "target_heading"):
            require(math.isfinite(getattr(self, name)), ConfigError, f"{name} must be finite")
        require(self.watchdog_timeout_s > 0, ConfigError,
                f"watchdog_timeout_s must be > 0 s, got {self.watchdog_timeout_s}")
        require(0 < self.real_time_factor <= 100, ConfigError,
                f"real_time_factor must be in (0, 100], got {self.real_time_factor}")
        require(self.heartbeat_s > 0, ConfigError, f"heartbeat_s must be > 0 s, got {self.heartbeat_s}")
        require(math.isfinite(self.policy_lost_s) and self.policy_lost_s >= 0, ConfigError,
                f"policy_lost_s must be a time >= 0 s (0: never), got {self.policy_lost_s}")
        require(math.isfinite(self.max_sim_s) and self.max_sim_s >= 0, ConfigError,
                f"max_sim_s must be a time >= 0 s (0: no limit), got {self.max_sim_s}")

    @property
    def start(self) -> Pose2D:
        return Pose2D(self.start_x, self.start_y, self.start_heading)

    @property
    def periods_to_brake(self) -> int:
        """Control periods without a command in which the watchdog brakes the vehicle, and three more recorded
        braked: how far a lockstep simulator whose policy is gone runs on (the simulator node)."""
        return int(self.watchdog_timeout_s / constants.RATES.control_dt_s) + 3

    @property
    def run_on_wall_s(self) -> float:
        """Wall time from a lockstep policy's last answer until its simulator has run on to the brake: it waits
        ``policy_lost_s``, then runs on a control period per heartbeat (and one heartbeat's slack each side)."""
        return self.policy_lost_s + (self.periods_to_brake + 2) * self.heartbeat_s

    @property
    def target(self) -> Pose2D:
        return Pose2D(self.target_x, self.target_y, self.target_heading)


@dataclass(frozen=True)
class SimState:
    """Everything the simulator publishes about one instant (world = map = odom frame).

    Attributes:
        stamp_ns: sim time [ns].
        q, qd, tau: (14,) joint positions [rad], speeds [rad/s], motor torques [N m], ACTUATED_JOINTS order.
        position: (3,) base_link origin in the world [m].
        quaternion: (4,) x, y, z, w, world from base_link.
        linear_velocity: (3,) base_link velocity in base_link [m/s].
        angular_velocity: (3,) in base_link [rad/s].
        linear_acceleration: (3,) specific force (gravity included) in base_link [m/s^2].
        slip, slip_angle, wheel_load: (6,) [-], [rad], [fraction of weight], WHEEL_POSITIONS order.
        heightmap_m: (30, 20) relative heights [m] (sensors.HEIGHTMAP_* geometry).
        roll, pitch, yaw, speed: [rad], [m/s].
        braked: the wheel brakes are on.
        watchdog: the watchdog holds the vehicle.
        chassis_contact, fell_through: episode-end flags of the environment.
    """

    stamp_ns: int
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray
    slip: np.ndarray
    slip_angle: np.ndarray
    wheel_load: np.ndarray
    heightmap_m: np.ndarray = field(repr=False)
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    speed: float = 0.0
    braked: bool = False
    watchdog: bool = False
    chassis_contact: bool = False
    fell_through: bool = False


@dataclass
class CommandCounters:
    """How many commands the core saw, by outcome, and how often the watchdog tripped."""

    accepted: int = 0
    clamped: int = 0
    rejected_length: int = 0
    rejected_non_finite: int = 0
    rejected_names: int = 0
    stale: int = 0
    watchdog_trips: int = 0
    #: control periods integrated under a command that answers an older state than the period's own (realtime:
    #: the command came after the period had begun; lockstep: never, a command must answer the latest state)
    late: int = 0

    @property
    def rejected(self) -> int:
        return self.rejected_length + self.rejected_non_finite + self.rejected_names


class SimCore:
    """An Xt28Env stepped by validated commands, with a watchdog; see the module docstring."""

    def __init__(self, config: SimConfig = SimConfig(), env: Xt28Env | None = None):
        self.config = config
        self.env = env if env is not None else Xt28Env(
            lesson=config.lesson, terrain=load_terrain_spec(config.terrain), friction=config.friction,
            load_kg=config.load_kg, terrain_seed=config.terrain_seed,
        )
        self.counters = CommandCounters()
        self.time_ns = 0  # the first reset moves it to one control period
        self.steps = 0  # control steps since the last reset
        self._timeout_ns = int(config.watchdog_timeout_s * 1e9) - PHYSICS_PERIOD_NS // 2  # (ns rounding)
        self._held = np.zeros(constants.N_ACTIONS)
        self._held_stamp_ns: int | None = None  # the stamp of the state the held command answers
        self._brake_request = False
        self._last_valid_ns = 0
        self.watchdog_active = False
        #: sim time [ns] of the physics step at which the watchdog last tripped
        self.watchdog_tripped_ns: int | None = None
        self._v_prev: np.ndarray | None = None
        self.state: SimState = self.reset()

    # ------------------------------------------------------------ episode
    def reset(self, seed: int | None = None) -> SimState:
        """Restart the episode at the configured start (seed: the config's unless given).

        Time goes on by one control period, so that the new state has a stamp of its own.
        """
        cfg = self.config
        self.time_ns += CONTROL_PERIOD_NS
        self.env.reset(seed=cfg.seed if seed is None else int(seed), options={"start": cfg.start, "target": cfg.target})
        v = self.env.vehicle
        # hold what the warm-up left (as Xt28Env.reset does): articulation, pistons, zero torque
        self._held = self._hold_action()
        self._held_stamp_ns = None
        self._brake_request = False
        self._last_valid_ns = self.time_ns
        self.watchdog_active = False
        self.steps = 0
        self._v_prev = None
        if v.braked:
            v.set_brake(False)
        self.state = self._make_state()
        return self.state

    def _hold_action(self) -> np.ndarray:
        """The action that holds articulation and pistons where they are, with zero wheel torque."""
        return self.env.hold_action()

    @property
    def time_up(self) -> bool:
        """``max_sim_s`` of simulated time have passed since the reset (the simulation stops advancing)."""
        limit = round(self.config.max_sim_s * constants.RATES.control_hz)
        return limit > 0 and self.steps >= limit

    @property
    def last_command_ns(self) -> int:
        """Sim time [ns] of the latest valid command (or of the latest reset)."""
        return self._last_valid_ns

    @property
    def held_command(self) -> tuple[np.ndarray, int | None]:
        """(a copy of the action the next period integrates, the stamp of the state it answers or None)."""
        return self._held.copy(), self._held_stamp_ns

    # ------------------------------------------------------------ commands
    def submit(self, action: np.ndarray, brake: bool = False, received_ns: int | None = None,
               stamp_ns: int | None = None) -> str:
        """Validate and hold a command; returns ACCEPTED, CLAMPED or a REJECT_* code (then nothing changes).

        Args:
            action: (14,) in [-1, 1], ACTUATED_JOINTS order (values outside are clamped and counted).
            brake: brake the wheels while this command is held (the policy's safe stop).
            received_ns: sim time the command counts as received for the watchdog (default: now).
            stamp_ns: the stamp of the state the command answers: a period integrated under a command
                answering an older state counts as ``late`` (None: not counted).
        """
        a = np.asarray(action, dtype=np.float64).ravel()
        if a.size != constants.N_ACTIONS:
            self.counters.rejected_length += 1
            return REJECT_LENGTH
        if not np.isfinite(a).all():
            self.counters.rejected_non_finite += 1
            return REJECT_NONFINITE
        outcome = ACCEPTED
        if np.any(np.abs(a) > 1.0):
            a = np.clip(a, -1.0, 1.0)
            self.counters.clamped += 1
            outcome = CLAMPED
        self.counters.accepted += 1
        self._held = a
        self._held_stamp_ns = None if stamp_ns is None else int(stamp_ns)
        self._brake_request = bool(brake)
        self._last_valid_ns = self.time_ns if received_ns is None else int(received_ns)
        return outcome

    def count_rejected(self, reason: str) -> None:
        """Count a command rejected before it reached :meth:`submit`: REJECT_LENGTH, REJECT_NONFINITE,
        REJECT_NAMES or REJECT_STALE (a lockstep command that does not answer the latest state)."""
        attr = {REJECT_LENGTH: "rejected_length", REJECT_NONFINITE: "rejected_non_finite",
                REJECT_NAMES: "rejected_names", REJECT_STALE: "stale"}[reason]
        setattr(self.counters, attr, getattr(self.counters, attr) + 1)

    # ------------------------------------------------------------ stepping
    def advance(self) -> tuple[SimState, str | None]:
        """One control period under the held command (or the watchdog); returns (state, event or None).

        The event is ``"watchdog_tripped"`` or ``"watchdog_released"`` when that happened at this step.
        The watchdog trips at the first physics step at which ``watchdog_timeout_s`` has passed since the
        last valid command: the period is then integrated in two parts (command, then braked and held).
        """
        v = self.env.vehicle
        event = None
        substeps = constants.RATES.substeps
        before = substeps  # physics steps of this period before the watchdog trips
        if not self.watchdog_active:
            due = self._last_valid_ns + self._timeout_ns - self.time_ns
            before = max(0, math.ceil(due / PHYSICS_PERIOD_NS)) if due > 0 else 0
        elif self.time_ns - self._last_valid_ns < self._timeout_ns:  # a valid command came
            self.watchdog_active = False
            event = "watchdog_released"
            before = substeps
        else:
            before = 0
        if before > 0 and not self.watchdog_active:
            if self._held_stamp_ns is not None and self._held_stamp_ns < self.time_ns:
                self.counters.late += 1
            if v.braked != self._brake_request:
                v.set_brake(self._brake_request, park=True)
            self.env.drive(self._held, min(before, substeps))
        if before < substeps:
            if not self.watchdog_active:
                self.watchdog_active = True
                self.counters.watchdog_trips += 1
                self.watchdog_tripped_ns = self.time_ns + before * PHYSICS_PERIOD_NS
                self._held = self._hold_action()
                event = "watchdog_tripped"
            if not v.parked:
                v.set_brake(True, park=True)
            self.env.drive(self._held, substeps - before)
        self.env.measure()
        self.time_ns += CONTROL_PERIOD_NS
        self.steps += 1
        self.state = self._make_state()
        return self.state, event

    # ------------------------------------------------------------ state
    def _make_state(self) -> SimState:
        env, v = self.env, self.env.vehicle
        snap = env.snapshot
        _, orn = p.getBasePositionAndOrientation(v.body, physicsClientId=env.cid)
        _, _, vel_world, w_world = v.base_frame()
        R = snap.R
        if self._v_prev is None:
            acc_world = np.zeros(3)
        else:
            acc_world = (vel_world - self._v_prev) / constants.RATES.control_dt_s
        self._v_prev = vel_world
        specific_force = R.T @ (acc_world + np.array([0.0, 0.0, constants.GRAVITY_MPS2]))
        return SimState(
            stamp_ns=self.time_ns, q=v.q.copy(), qd=v.qd.copy(), tau=v.tau.copy(), position=snap.ref_xyz.copy(),
            quaternion=np.asarray(orn, dtype=float), linear_velocity=snap.body_velocity.copy(),
            angular_velocity=R.T @ w_world, linear_acceleration=specific_force, slip=snap.slip.copy(),
            slip_angle=snap.slip_angle.copy(), wheel_load=snap.wheel_load.copy(),
            heightmap_m=snap.heightmap_m.copy(), roll=snap.roll, pitch=snap.pitch, yaw=snap.yaw,
            speed=snap.speed, braked=v.braked, watchdog=self.watchdog_active,
            chassis_contact=snap.chassis_contact, fell_through=snap.fell_through,
        )

    def close(self) -> None:
        self.env.close()
