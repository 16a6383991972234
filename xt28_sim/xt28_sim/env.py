"""``Xt28Env``: the Gymnasium environment of the Xt28 driving to a target pose.

## Description
A 16.8 t six-wheeled forwarder with two frame-articulation joints, six actively
articulated suspensions and six individually torqued wheels must reach a target
pose 20 m away over rough terrain, with little slip, roll and energy
(Wiberg et al., "Control of rough terrain vehicles using deep reinforcement learning").

## Action Space
``Box(-1, 1, (14,), float32)`` in the order of ``constants.ACTUATED_JOINTS``:
2 articulation target angles (x 30 deg), 6 piston target positions (-1
retracted ... 1 extended), 6 wheel torques (x 20 kN m).  Held for one control
step (1/12 s = 5 physics steps at 60 Hz).

## Observation Space
``Box(-inf, inf, (634,), float32)``; layout in :mod:`xt28_msgs_py.observation`.

## Rewards
The paper's formula, term by term in :mod:`xt28_sim.reward`; every term is in
``info["reward_terms"]`` each step.  At the episode's end ``info`` also has
``episode_return``, ``max_return`` and ``normalised_return``.

## Starting State
The vehicle is dropped at x0, y0 in [-1, 1] m about the terrain centre with a
random heading, settles with its wheels braked, then a simple suspension
controller (levelling about a random ride height and attitude) acts for 1 s of
simulated time, and the sprung chassis comes to rest for 1 s, still braked.
The target is 20 m away at an angle from a quadratic distribution on
[-phi_max, phi_max]; its heading is uniform within +-phi_max/2 of the
direction to it.  A sampled start that is already past a limit once
settled (chassis contact, roll beyond 25 deg) is sampled again, up to 20 times,
so that no episode ends at its first step; a start given in ``options`` is kept
and ``info["start_problem"]`` names what is wrong with it (else None).  Each
reset builds the vehicle body anew, so that a seed gives the same episode in a
fresh env and after any other episodes.

## Episode End
Terminated: ``target_reached`` (0.3 m, 9 deg, or a training curriculum's looser
criterion: :meth:`Xt28Env.set_target_tolerance`), ``passed_target``,
``roll_limit`` (> 25 deg), ``chassis_contact``, ``fell_through`` (through the
height field), ``off_terrain``.  Truncated: ``time_limit`` (400 steps, 500 in
lesson 4).  ``info["reason"]`` says which.

## Arguments
``gymnasium.make("Xt28-v0", lesson=1, terrain=None, friction=0.7, load_kg=0,
start=None, target=None, terrain_seed=0, max_steps=None, phi_max=None,
randomise=None, reward=xt28_sim.reward.PAPER)``; ``reset(seed=..., options={"start": Pose2D, "target": Pose2D})``
overrides per episode.  ``randomise=DomainRandomisation()`` draws friction
(0.4-1.1) and bunk load (0-10 t) anew for every episode instead (our deviation
for training, off by default; the episode's values are in the reset's ``info``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import gymnasium as gym
import numpy as np
import pybullet as p

from xt28_msgs_py import observation, pistons
from xt28_sim import constants, episode, sensors, suspension, world
from xt28_sim import reward as rewards
from xt28_sim.errors import ActionError, ConfigError, StateError, require
from xt28_sim.lessons import Lesson, get_lesson
from xt28_sim.terrain import Terrain, boulders_between
from xt28_sim.vehicle import POWER_BOUND_W, StepReadings, Vehicle, VehicleParams

SETTLE_S = 0.5  # braked drop before the suspension controller
SUSPENSION_WARMUP_S = 1.0  # [P V] the simple suspension controller acts for 1 s
#: still braked, the warm-up's pistons held: the sprung chassis (about 2 Hz, damping ratio 0.3) comes to rest
SETTLE_AFTER_WARMUP_S = 1.0
#: sampled starts tried per reset before giving up: a start that is already past a limit after settling
#: (chassis contact, roll beyond 25 deg, through the height field) is sampled again
START_ATTEMPTS = 20
EDGE_MARGIN_M = 8.0  # closer than this to the terrain's edge ends the episode (off_terrain)


@dataclass
class VehicleSnapshot:
    """Everything measured on the vehicle after a control step (world frame unless noted)."""

    ref_xyz: np.ndarray
    R: np.ndarray
    roll: float
    pitch: float
    yaw: float
    body_velocity: np.ndarray  # reference-frame velocity in the body frame [m/s]
    speed: float
    articulation: np.ndarray
    piston_length: np.ndarray
    slip: np.ndarray
    slip_angle: np.ndarray
    wheel_load: np.ndarray  # normalised by weight
    wheel_centres: np.ndarray
    n_sidewall: int
    chassis_contact: bool
    fell_through: bool
    heightmap_m: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class DomainRandomisation:
    """Per-episode ranges of the domain, each drawn uniformly at reset (the paper trains at mu 0.7, unloaded).

    Attributes:
        friction: range of the tyre-ground friction coefficient mu [-].
        load_kg: range of the bunk load [kg].
    """

    friction: tuple[float, float] = (0.4, 1.1)
    load_kg: tuple[float, float] = (0.0, constants.MAX_BUNK_LOAD_KG)

    def __post_init__(self):
        for name, (lo, hi), top in (("friction", self.friction, np.inf), ("load_kg", self.load_kg,
                                                                          constants.MAX_BUNK_LOAD_KG)):
            require(np.isfinite(lo) and 0.0 <= lo <= hi <= top, ConfigError,
                    f"DomainRandomisation.{name} must be a range (low, high) with 0 <= low <= high <= {top:g}, "
                    f"got {(lo, hi)!r}")

    def draw(self, rng: np.random.Generator) -> VehicleParams:
        return VehicleParams(friction=float(rng.uniform(*self.friction)), load_kg=float(rng.uniform(*self.load_kg)))


class Xt28Env(gym.Env):
    """The Xt28 driving to a target pose; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": constants.RATES.control_hz}

    def __init__(
        self,
        lesson: int = 1,
        terrain: Terrain | None = None,
        friction: float = constants.DEFAULT_FRICTION,
        load_kg: float = 0.0,
        start: episode.Pose2D | None = None,
        target: episode.Pose2D | None = None,
        terrain_seed: int = 0,
        max_steps: int | None = None,
        phi_max: float | None = None,
        render_mode: str | None = None,
        randomise: DomainRandomisation | None = None,
        reward: rewards.RewardConfig = rewards.PAPER,
    ):
        super().__init__()
        self.lesson: Lesson = get_lesson(lesson)
        self.params = VehicleParams(friction=float(friction), load_kg=float(load_kg))
        require(randomise is None or isinstance(randomise, DomainRandomisation), ConfigError,
                f"randomise must be an xt28_sim.env.DomainRandomisation or None, got {randomise!r}")
        self.randomise = randomise
        require(isinstance(reward, rewards.RewardConfig), ConfigError,
                f"reward must be an xt28_sim.reward.RewardConfig, got {reward!r}")
        self.reward_config = reward
        require(
            terrain is None or isinstance(terrain, Terrain),
            ConfigError,
            f"terrain must be an xt28_sim.terrain.Terrain or None, got {type(terrain).__name__}",
        )
        for name, pose in (("start", start), ("target", target)):
            require(
                pose is None or isinstance(pose, episode.Pose2D),
                ConfigError,
                f"{name} must be an xt28_sim.episode.Pose2D(x, y, heading) or None, got {pose!r}",
            )
        self.max_steps = int(max_steps) if max_steps is not None else self.lesson.max_steps
        require(self.max_steps > 0, ConfigError, f"max_steps must be a positive integer, got {max_steps!r}")
        self.phi_max = float(phi_max) if phi_max is not None else self.lesson.phi_max_rad
        require(
            0.0 <= self.phi_max <= math.pi, ConfigError, f"phi_max must be in [0, pi] rad, got {phi_max!r}"
        )
        require(
            render_mode is None or render_mode in self.metadata["render_modes"],
            ConfigError,
            f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}",
        )
        self.render_mode = render_mode
        self._fixed_start, self._fixed_target = start, target

        self.action_space = gym.spaces.Box(-1.0, 1.0, (constants.N_ACTIONS,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (observation.OBS_SIZE,), np.float32)

        self._lesson_terrain = terrain is None  # lesson boulders only on the lesson's own terrain
        self.base_terrain = terrain if terrain is not None else self.lesson.seeded_terrain(terrain_seed)
        self.terrain = self.base_terrain  # with this episode's boulders rasterised
        self._extent = self.base_terrain.extent  # (each episode's copy with boulders has the same grid)
        # the height field and the boulders that belong to the terrain itself (they stay for good; lesson
        # boulders come per episode): a closed env's world of the same terrain, where this process kept one
        self.world = world.open_world(self.base_terrain, visual=render_mode is not None)
        self.cid, self.ground = self.world.cid, self.world.ground
        self._terrain_boulder_bodies = self.world.boulder_bodies
        self._boulder_bodies: list[int] = []
        self.vehicle = Vehicle(self.cid, self.params, shapes=self.world.vehicle_shapes)
        self._weight_n = self.params.total_mass_kg * constants.GRAVITY_MPS2
        # one terrain query per step: the height map's cells, the wheels and the reference point
        n_query = observation.HEIGHTMAP_CELLS + constants.N_WHEELS + 1
        self._query_x, self._query_y = np.empty(n_query), np.empty(n_query)
        self._query_cells = tuple(q[: observation.HEIGHTMAP_CELLS].reshape(sensors.HEIGHTMAP_SHAPE)  # views
                                  for q in (self._query_x, self._query_y))
        self._work_max_j = POWER_BOUND_W * constants.RATES.control_dt_s
        self.start = self.target = None
        self.snapshot: VehicleSnapshot | None = None
        #: the target criterion, (distance [m], heading [rad]): the paper's unless set (set_target_tolerance)
        self.target_tolerance = rewards.PAPER_TARGET_TOLERANCE

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"start", "target"}
        require(not unknown, ConfigError, f"reset options: unknown keys {sorted(unknown)}; allowed: start, target")
        rng = self.np_random
        if self.randomise is not None:  # (drawn first: the rest of the episode's draws stay as they were)
            self._set_params(self.randomise.draw(rng))
        given_start = options.get("start", self._fixed_start)
        given_target = options.get("target", self._fixed_target)
        for attempt in range(1, START_ATTEMPTS + 1):  # noqa: B007 - attempt is reported afterwards
            start = given_start or episode.sample_start(rng, self.base_terrain.centre_xy)
            target = given_target or episode.sample_target(rng, start, self.phi_max)
            self._start_at(start, target, rng)
            problem = self._start_problem(self.snapshot)
            if problem is None or given_start is not None:
                break  # (a start the caller gave is kept as it is; info["start_problem"] says what is wrong)
        else:
            raise ConfigError(
                f"no start on terrain '{self.base_terrain.name}' settles within the episode limits: "
                f"{START_ATTEMPTS} sampled starts all ended in {problem}"
            )
        self.start, self.target = start, target
        obs = self.set_target(target)
        return obs, {"reason": episode.RUNNING, "max_return": self.max_return, "d0_m": self.d0,
                     "start_attempts": attempt, "start_problem": problem, "friction": self.params.friction,
                     "load_kg": self.params.load_kg}

    def _set_params(self, params: VehicleParams) -> None:
        """The domain of the next vehicle body (built at every start)."""
        self.params = replace(params)
        self._weight_n = self.params.total_mass_kg * constants.GRAVITY_MPS2

    def _start_at(self, start: episode.Pose2D, target: episode.Pose2D, rng: np.random.Generator) -> None:
        """Place this episode's boulders, drop the vehicle at ``start``, settle it and measure it."""
        # A new vehicle body every episode: PyBullet keeps the contact pairs, their caches and warm starts
        # of a body across resets (restoreState does not clear them), so that an episode's trajectory
        # depended on the episodes before it in the same env.  With the old bodies removed, a collision
        # pass to drop what they left in the pair cache, and the body built anew, it does not (tested).
        world.remove_bodies(self.cid, self._boulder_bodies)
        self.vehicle.remove()
        p.performCollisionDetection(physicsClientId=self.cid)
        self.vehicle = Vehicle(self.cid, self.params, shapes=self.world.vehicle_shapes)
        boulders = []
        for group in self.lesson.boulders if self._lesson_terrain else ():
            boulders += boulders_between(
                rng, self.base_terrain, (start.x, start.y), (target.x, target.y), group.count,
                group.size_range_m, group.height_range_m,
            )
        self._boulder_bodies = world.add_boulders(self.cid, boulders)
        self.terrain = self.base_terrain.with_boulders(boulders) if boulders else self.base_terrain
        self._drop_and_settle(start, rng)
        self.vehicle.sense_now()
        self.snapshot = self._measure()

    @staticmethod
    def _start_problem(snap: VehicleSnapshot) -> str | None:
        """Why a settled start cannot begin an episode (it would end at its first step), or None."""
        if snap.fell_through:
            return episode.FELL_THROUGH
        if snap.chassis_contact:
            return episode.CHASSIS_CONTACT
        if episode.rolled_over(snap.roll):
            return episode.ROLL_LIMIT
        return None


    def hold_action(self) -> np.ndarray:
        """The action that holds articulation and pistons where they are (the pistons' servo references),
        with zero wheel torque: what the simulator holds after a reset and at a safe stop."""
        v = self.vehicle
        a = np.zeros(constants.N_ACTIONS)
        a[constants.ACTION_ARTICULATION] = v.q[constants.ACTION_ARTICULATION] / constants.ARTICULATION_LIMIT_RAD
        a[constants.ACTION_SUSPENSION] = pistons.piston_action(v.servo_reference)
        return np.clip(a, -1.0, 1.0)

    def set_target_tolerance(self, distance_m: float, heading_rad: float) -> None:
        """Count the target as reached closer than ``distance_m`` [m] and within ``heading_rad`` [rad] of its
        heading, from the next step on, over resets (a training curriculum's looser criterion; each at least the
        paper's 0.3 m and 9 deg, which an env starts with and the evaluations keep).  An episode still ends as
        ``passed_target`` 0.3 m beyond the target's line, so a pose farther past it does not count.  (Looser
        only: an episode that would end under the paper's criterion ends under this one as well.)"""
        for name, v, least in zip(("distance_m", "heading_rad"), (distance_m, heading_rad),
                                  rewards.PAPER_TARGET_TOLERANCE, strict=True):
            require(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= least,
                    ConfigError, f"set_target_tolerance: {name} must be a finite number >= the paper's {least:.4g}, "
                                 f"got {v!r}")
        require(heading_rad <= math.pi, ConfigError,
                f"set_target_tolerance: heading_rad must be at most pi (any heading), got {heading_rad!r}")
        self.target_tolerance = (float(distance_m), float(heading_rad))

    def set_target(self, target: episode.Pose2D) -> np.ndarray:
        """Start a new episode towards ``target`` from where the vehicle is now (no drop, no settling).

        Sets the distance d_0, the target bonus, the maximum return and zeroes the
        step and return counters; returns the observation towards the new target.
        A route is driven as a sequence of such episodes.
        """
        if not isinstance(target, episode.Pose2D):
            raise ConfigError(f"target must be an xt28_sim.episode.Pose2D(x, y, heading), got {target!r}")
        self.target = target
        _, _, self._d = episode.target_in_frame(target, self.snapshot.ref_xyz[:2], self.snapshot.yaw)
        self.d0 = self._d
        # (a target closer than the tolerance would make the maximum return ~0: floor d0 there)
        d0 = max(self.d0, rewards.TARGET_DISTANCE_M)
        self.k_tar = rewards.target_bonus(d0, self.reward_config.target_bonus_fraction)
        self.max_return = rewards.max_return(d0, self.reward_config.target_bonus_fraction)
        self.steps = 0
        self.episode_return = 0.0
        return self._observe()

    def _drop_and_settle(self, start: episode.Pose2D, rng: np.random.Generator) -> None:
        v = self.vehicle
        # wheel centres at mid stroke relative to the reference frame, rotated by the start heading
        c, s = math.cos(start.heading), math.sin(start.heading)
        drop = float(suspension.wheel_drop(constants.ARM_ANGLE_MID_RAD))
        ground = []
        for w in constants.WHEEL_POSITIONS:
            hx, hy, _ = constants.ARM_HINGE_M[w]
            lx = hx - constants.ARM_LENGTH_M * math.cos(constants.ARM_ANGLE_MID_RAD) - constants.REFERENCE_X_M
            ground.append(float(self.terrain.height_at(start.x + c * lx - s * hy, start.y + s * lx + c * hy)))
        z = max(ground) + constants.WHEEL_RADIUS_M + drop + 0.05
        v.reset(np.array([start.x, start.y, z]), start.heading)
        v.set_brake(True)
        v.set_targets(np.zeros(2), np.full(constants.N_WHEELS, pistons.PISTON_MID_M), np.zeros(constants.N_WHEELS))
        for _ in range(int(SETTLE_S * constants.RATES.control_hz)):
            v.step()
        # the simple suspension controller: level roll about a random ride height and attitude
        offset = self._warmup_offsets(rng)
        left = np.array(constants.WHEEL_LEFT_SIGN)
        for _ in range(int(SUSPENSION_WARMUP_S * constants.RATES.control_hz)):
            _, R, _, _ = v.base_frame()
            roll, _, _ = sensors.roll_pitch_yaw(R)
            # roll > 0 lifts the left side: extend the right, retract the left
            level = -0.5 * constants.TRACK_WIDTH_M * math.sin(roll) * left
            v.set_targets(np.zeros(2), pistons.PISTON_MID_M + offset + 0.5 * level, np.zeros(constants.N_WHEELS))
            v.step()
        for _ in range(int(SETTLE_AFTER_WARMUP_S * constants.RATES.control_hz)):  # the sprung mass comes to rest
            v.step()
        v.set_brake(False)
        v.set_targets(np.zeros(2), v.servo_reference, np.zeros(constants.N_WHEELS))

    @staticmethod
    def _warmup_offsets(rng: np.random.Generator) -> np.ndarray:
        """(6,) piston offsets [m] of the start's suspension warm-up, which varies the initial configuration
        [P V]: a ride height raised by 0-20 % of the stroke, a pitch trim of up to +-5 % between the front
        and rear axles, a roll trim of up to +-3 % and +-2 % per wheel.  The trims are mostly an attitude
        (offsets linear in the wheel's position), which the chassis follows without unloading a wheel;
        independent offsets of +-10 % per wheel (up to 12 cm at the wheel) lifted wheels off level ground.
        Pitch is not levelled: on an 18 deg slope that pitched the chassis' nose into the ground."""
        front, left = np.array(constants.WHEEL_FRONT_SIGN), np.array(constants.WHEEL_LEFT_SIGN)
        ride, pitch, roll = rng.uniform(0.0, 0.2), rng.uniform(-0.05, 0.05), rng.uniform(-0.03, 0.03)
        each = rng.uniform(-0.02, 0.02, constants.N_WHEELS)
        return (ride + pitch * front + roll * left + each) * pistons.PISTON_STROKE_M

    # ------------------------------------------------------------------- step
    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (constants.N_ACTIONS,):
            raise ActionError(
                f"action must have shape ({constants.N_ACTIONS},) in the order {', '.join(constants.ACTUATED_JOINTS)}; "
                f"got shape {a.shape}"
            )
        if not np.isfinite(a).all():
            raise ActionError(
                f"action must be finite; got NaN/inf at indices {np.flatnonzero(~np.isfinite(a)).tolist()}"
            )
        readings = self.drive(a)
        snap = self.measure()
        d_prev = self._d
        local, psi, d = episode.target_in_frame(self.target, snap.ref_xyz[:2], snap.yaw)
        self._d = d
        reached = rewards.target_reached(d, psi, *self.target_tolerance)
        inputs = rewards.RewardInputs(
            d_prev_m=d_prev, d_m=d, heading_error_rad=psi, reached=reached, roll_rad=snap.roll,
            speed_mps=snap.speed, wheel_loads=snap.wheel_load, slip=snap.slip, slip_angle=snap.slip_angle,
            work_j=readings.work_j, work_max_j=self._work_max_j, n_sidewall=snap.n_sidewall, k_tar=self.k_tar,
        )
        reward, terms = rewards.compute(inputs, self.reward_config)
        self.steps += 1
        self.episode_return += reward

        reason = self._end_reason(reached, snap)
        terminated = reason not in (episode.RUNNING, episode.TIME_LIMIT)
        truncated = reason == episode.TIME_LIMIT
        info = {
            "reason": reason,
            "reward_terms": terms,
            "distance_m": d,
            "heading_error_rad": psi,
            "work_j": readings.work_j,
            "n_sidewall": snap.n_sidewall,
            "roll_rad": snap.roll,
            "speed_mps": snap.speed,
            "slip": snap.slip.copy(),
            "wheel_load": snap.wheel_load.copy(),
            "is_success": reason == episode.TARGET_REACHED,
        }
        if terminated or truncated:
            info.update(
                episode_return=self.episode_return,
                max_return=self.max_return,
                normalised_return=self.episode_return / self.max_return,
                episode_steps=self.steps,
            )
        return self._observe((local, psi)), float(reward), terminated, truncated, info

    def _end_reason(self, reached: bool, snap: VehicleSnapshot) -> str:
        if snap.fell_through:
            return episode.FELL_THROUGH
        if reached:
            return episode.TARGET_REACHED
        if snap.chassis_contact:
            return episode.CHASSIS_CONTACT
        if episode.rolled_over(snap.roll):
            return episode.ROLL_LIMIT
        x, y = snap.ref_xyz[:2].tolist()
        if episode.passed_target(self.target, (x, y)):
            return episode.PASSED_TARGET
        x0, x1, y0, y1 = self._extent
        if min(x - x0, x1 - x, y - y0, y1 - y) < EDGE_MARGIN_M:
            return episode.OFF_TERRAIN
        if self.steps >= self.max_steps:
            return episode.TIME_LIMIT
        return episode.RUNNING

    # ---------------------------------------------------------------- sensing
    def drive(self, action: np.ndarray, substeps: int = constants.RATES.substeps) -> StepReadings:
        """The first half of :meth:`step`: ``substeps`` physics steps under a validated ``action``.

        :meth:`step` is ``drive`` + :meth:`measure` + reward and end checks; a driver that integrates a
        control period in parts (the simulator node's core, whose watchdog may trip inside a period) calls
        ``drive`` for each part and :meth:`measure` once.
        """
        self.vehicle.set_action(action)
        return self.vehicle.step(substeps)

    def measure(self) -> VehicleSnapshot:
        """The second half of :meth:`step`: measure the vehicle as it is now into :attr:`snapshot` and
        return it (wheel readings: the means over the physics steps since the last measurement)."""
        self.snapshot = self._measure()
        return self.snapshot

    def _measure(self) -> VehicleSnapshot:
        v = self.vehicle
        pos, R, vel, _ = v.base_frame()
        roll, pitch, yaw = sensors.roll_pitch_yaw(R)
        wheels = v.take_wheel_readings()  # loads, slip, slip angle: means over the sub-steps
        centre_rows, axles = v.last_wheel_frames
        centres = np.array(centre_rows)
        # sidewall contacts: of the last sub-step's touching wheel contact points, per wheel with one
        side_pts, side_idx = v.wheel_contact_points()
        n_side = 0
        if side_pts:
            flags = sensors.is_sidewall(side_pts, [centre_rows[k] for k in side_idx], [axles[k] for k in side_idx])
            n_side = len({k for k, f in zip(side_idx, flags.tolist(), strict=True) if f})  # wheels with one
        chassis = wheels.chassis_contact
        slip, slip_angle, loads = wheels.slip, wheels.slip_angle, wheels.load_n
        qx, qy, n_hm = self._query_x, self._query_y, observation.HEIGHTMAP_CELLS
        sensors.heightmap_points(pos[:2], yaw, out=self._query_cells)
        qx[n_hm:-1], qy[n_hm:-1] = centres[:, 0], centres[:, 1]
        qx[-1], qy[-1] = pos[0], pos[1]
        z = self.terrain.height_at(qx, qy)
        ground = z[n_hm : n_hm + constants.N_WHEELS].tolist()
        fell = any(c[2] < g - 0.25 * constants.WHEEL_RADIUS_M for c, g in zip(centre_rows, ground, strict=True))
        heightmap = (z[:n_hm] - z[-1]).reshape(sensors.HEIGHTMAP_SHAPE)
        return VehicleSnapshot(
            ref_xyz=pos, R=R, roll=roll, pitch=pitch, yaw=yaw, body_velocity=R.T @ vel,
            speed=math.sqrt(float(vel @ vel)), articulation=v.q[0:2].copy(), piston_length=v.piston_lengths,
            slip=slip, slip_angle=slip_angle, wheel_load=loads / self._weight_n, wheel_centres=centres,
            n_sidewall=n_side, chassis_contact=chassis, fell_through=fell, heightmap_m=heightmap,
        )

    def _observe(self, target_local: tuple[np.ndarray, float] | None = None) -> np.ndarray:
        """The observation of the latest snapshot; ``target_local``: the target in its frame, if computed."""
        snap = self.snapshot
        local, psi = target_local or episode.target_in_frame(self.target, snap.ref_xyz[:2], snap.yaw)[:2]
        try:
            return observation.assemble(
                target_xy=local, target_heading=psi, linear_velocity=snap.body_velocity,
                roll_pitch=np.array([snap.roll, snap.pitch]), articulation=snap.articulation,
                piston_length=snap.piston_length, slip=snap.slip, slip_angle=snap.slip_angle,
                wheel_load=snap.wheel_load, heightmap_m=snap.heightmap_m,
            )
        except observation.ObservationError as e:  # (the ground floor's error, as this package's: Xt28SimError)
            raise StateError(f"the simulated state cannot be observed: {e}") from e

    # -------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from xt28_sim.render import render_vehicle

        return render_vehicle(self)

    def close(self):
        """Done with the env: its world goes back to this process's pool (:func:`xt28_sim.world.close_world`)."""
        if getattr(self, "cid", None) is not None:
            world.close_world(self.world)
            # the world may serve another env now, and PyBullet hands the freed body ids out again: this env's
            # vehicle must not drive that env's (its calls now fail as on a disconnected client)
            self.vehicle.cid = self.vehicle.body = -1
            self.cid = self.world = None
