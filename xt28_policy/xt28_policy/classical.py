"""A controller built without learning, from the same 634 observations as the policy.

* Steering: pure pursuit along the line through the target with its heading
  (so that the vehicle arrives aligned): the front articulation joint towards
  the angle that, with the rear joint at the same angle, gives the pursuit
  curvature; the rear joint follows it at the rate that keeps the three axles
  rolling without sliding sideways (:func:`rear_follow_rate`; swinging both at
  once drags the middle axle sideways).  Obstacle avoidance from the
  local height map: the map is detrended (least-squares plane), cells that stand
  out (higher than :attr:`ClassicalConfig.obstacle_height_m` above the plane)
  *and* are steep (a step to a neighbour steeper than ``obstacle_slope``) are
  obstacles; when the corridor along the pursuit arc holds one, the clear arc of
  curvature closest to it is taken instead.  A smooth 1 m bump is not an obstacle.
* Speed: a P controller on the forward speed with a feed-forward against the
  ground's slope along the heading (fitted to the height map; it brakes
  downhill), a cap on the torque, a slower speed when no arc is clear; torque
  split by the turn radius (an electronic differential), drive torque cut on
  wheels that spin (traction control), braking torque cut on wheels that lock
  (anti-lock, down to ``abs_floor``).  A missed target (behind us) is driven
  past at creep speed: the vehicle cannot reverse.
* Suspension: levelling of roll, as an integrator on the piston positions the
  vehicle observes, pulled towards a raised ride height.  Tried and dropped:
  levelling pitch as well (on an 18 deg slope it unloads wheels and cost a
  third of the return) and load equalisation.  The drive torque is shared in
  proportion to the wheel loads (the loads are means over the physics sub-steps).

It implements the actor interface (``__call__(obs) -> action``), so the same
code runs in the Gymnasium env, the evaluation, the experiments and the ROS policy node.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from xt28_msgs_py import observation
from xt28_msgs_py.layout import TARGET_DISTANCE_DEFAULT_M
from xt28_sim import constants, sensors

_LEFT = np.array(constants.WHEEL_LEFT_SIGN)
_FRONT = np.array(constants.WHEEL_FRONT_SIGN)
#: distance between the articulation joints' pivot and the axles [m]: the pursuit's wheelbase
_HALF_BASE_M = constants.AXLE_X_M["front"] - constants.ARTICULATION_X_M["articulation_front"]
#: the tightest curvature two equal articulation angles at their limit give [1/m]
_KAPPA_MAX = math.tan(0.5 * constants.ARTICULATION_LIMIT_RAD) / _HALF_BASE_M
#: the vehicle's nose (the front frame's end) ahead of its reference point [m]
_NOSE_M = round(constants.FRAME_BOX_M["front"][1] - constants.REFERENCE_X_M, 6)
_HM_X, _HM_Y = np.meshgrid(sensors.HEIGHTMAP_X_M, sensors.HEIGHTMAP_Y_M, indexing="ij")  # (30, 20) [m]
_PLANE_PINV = np.linalg.pinv(np.column_stack([_HM_X.ravel(), _HM_Y.ravel(), np.ones(_HM_X.size)]))


@dataclass(frozen=True)
class ClassicalConfig:
    """Gains and limits of the classical controller (the measurements behind the defaults:
    ``docs/design_notes.md``, "Classical controller").

    Attributes:
        cruise_speed_mps: speed far from the target (below the 0.8 m/s reward limit).
        approach_gain_per_s: desired speed = gain * distance near the target [1/s].
        min_speed_mps: creep speed on the last metres.
        blocked_speed_mps: speed when no arc ahead is clear of obstacles (default: the cruise speed, slowing
            nothing; why: ``docs/design_notes.md``, "Classical controller").
        speed_gain: wheel torque per speed error, as a fraction of full torque per m/s.
        torque_limit: cap of |wheel torque| (fraction of full) besides the slope feed-forward.
        lookahead_min_m, lookahead_fraction: pure-pursuit look-ahead = max(min, fraction * distance).
        approach_lookahead_m, approach_distance_m: within ``approach_distance_m`` of the target the minimum is
            ``approach_lookahead_m`` instead (0: off): the vehicle settles on the target line sooner on its last
            metres.
        level_gain: piston change per control step per radian of roll (normalised stroke).
        pitch_level_gain: the same per radian of pitch.
        ride_height: the mean piston position levelling is pulled towards (normalised, 0 = mid stroke).
        ride_gain: how strongly, per control step.
        slip_limit: wheel spin (negative slip) beyond which a wheel's drive torque is cut.
        traction_min_speed_mps: no torque cut below this forward speed (slip is ill-conditioned there).
        abs_floor: the least fraction of its braking torque a locking wheel keeps (1: no anti-lock).
        obstacle_height_m: height above the height map's plane that makes a steep cell an obstacle [m].
        obstacle_slope: height step to a neighbouring cell per metre that makes a high cell an obstacle [-].
        corridor_half_width_m: half width of the swept corridor checked for obstacles [m].
        avoid_range_m: (near, far) arc length checked ahead [m]: from the vehicle's nose (the front frame's
            end, 2.1 m ahead of the reference point) to the height map's edge.
            avoid_min_distance_m: no avoidance closer to the target than this [m].
        n_arcs: candidate curvatures between the articulation limits.
        load_split: 0 shares the drive torque equally, 1 in proportion to the wheel loads (why:
            ``docs/design_notes.md``, "Classical controller").
        steer_rate_radps: the fastest the articulation is swung [rad/s]; the default, the joint's top speed,
            sets no limit (why: ``docs/design_notes.md``).
        rear_follow: the rear joint follows the front one kinematically (:func:`rear_follow_rate`); False: both
            joints driven to the same angle at once (which slides the middle axle sideways while they swing).
    """

    cruise_speed_mps: float = 0.76
    approach_gain_per_s: float = 0.5
    min_speed_mps: float = 0.2
    blocked_speed_mps: float = cruise_speed_mps
    speed_gain: float = 2.0
    torque_limit: float = 0.3
    lookahead_min_m: float = 3.0
    lookahead_fraction: float = 0.2
    approach_lookahead_m: float = 2.0
    approach_distance_m: float = 4.0
    level_gain: float = 0.6
    pitch_level_gain: float = 0.0
    ride_height: float = 0.3
    ride_gain: float = 0.1
    slip_limit: float = 0.15
    traction_min_speed_mps: float = 0.3
    abs_floor: float = 0.4
    obstacle_height_m: float = 0.5
    obstacle_slope: float = 0.7
    corridor_half_width_m: float = 1.9
    avoid_range_m: tuple[float, float] = (_NOSE_M, float(sensors.HEIGHTMAP_X_M.max()))
    avoid_min_distance_m: float = 4.0
    n_arcs: int = 21
    steer_rate_radps: float = constants.ARTICULATION_MAX_SPEED_RADPS
    load_split: float = 1.0
    rear_follow: bool = True


#: the most candidate arcs a configuration may ask for (``n_arcs``)
MAX_ARCS = 201


def config_dict(config: ClassicalConfig) -> dict:
    """``config`` as a JSON-ready dict (what an exported residual actor records of the controller under it)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()}


def config_from_dict(values: object, where: str) -> ClassicalConfig:
    """A :class:`ClassicalConfig` from ``values`` (a dict of some of its fields, as :func:`config_dict` writes;
    the rest keep their defaults).  Raises ValueError naming ``where``, the field and what was expected for an
    unknown field, a value of the wrong type or a non-finite number."""
    if not isinstance(values, dict):
        raise ValueError(f"{where} must be an object of ClassicalConfig fields, got {type(values).__name__}")
    defaults = {f.name: f.default for f in fields(ClassicalConfig)}
    out = {}
    for key, value in values.items():
        if key not in defaults:
            raise ValueError(f"{where}: unknown ClassicalConfig field {key!r:.60}; expected some of {sorted(defaults)}")
        default = defaults[key]
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, tuple):
            ok = (isinstance(value, (list, tuple)) and len(value) == len(default)
                  and all(_is_number(v) for v in value))
            value = tuple(float(v) for v in value) if ok else value
        elif isinstance(default, int):  # (n_arcs: each arc is a (30, 20) table)
            ok = isinstance(value, int) and not isinstance(value, bool) and 0 < value <= MAX_ARCS
        else:
            ok = _is_number(value)
            value = float(value) if ok else value
        if not ok:
            raise ValueError(f"{where}: field {key!r} must be like its default {default!r}, got {value!r:.60}")
        out[key] = value
    return ClassicalConfig(**out)


def _is_number(v: object) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # an int too large for a float
        return False


#: The action groups a residual policy may correct (``corrected``), in action order.  The articulation and
#: piston targets of this controller are increments on the measured angles and lengths, so a correction of them
#: is integrated from step to step: a constant one of 0.01 held the frames in an S (front -0.05, rear +0.06
#: of the limit) and lowered the frame (docs/design_notes.md, "A residual on incremental targets").
RESIDUAL_CHANNELS: tuple[str, ...] = ("articulation", "pistons", "wheels")
_RESIDUAL_SLICES = {
    "articulation": constants.ACTION_ARTICULATION,
    "pistons": constants.ACTION_SUSPENSION,
    "wheels": constants.ACTION_WHEELS,
}


#: What a residual policy's correction is added to (``corrected``): the controller's actions (integrated for the
#: articulation and pistons, see above), or its setpoints (target angle, ride heights, torques: not integrated).
RESIDUAL_TARGETS: tuple[str, ...] = ("actions", "setpoints")


def require_target(on: str) -> None:
    """Raise ValueError unless ``on`` is one of :data:`RESIDUAL_TARGETS`."""
    if on not in RESIDUAL_TARGETS:
        raise ValueError(f"a residual corrects one of {list(RESIDUAL_TARGETS)}, got {on!r:.40}")


def is_channel_selection(channels) -> bool:
    """Whether ``channels`` (a tuple or list) names distinct groups of :data:`RESIDUAL_CHANNELS`, at least one."""
    return (isinstance(channels, (tuple, list)) and 0 < len(channels)
            and all(isinstance(c, str) and c in _RESIDUAL_SLICES for c in channels)
            and len(channels) == len(set(channels)))


@functools.lru_cache(maxsize=16)
def residual_mask(channels: tuple[str, ...]) -> np.ndarray:
    """(14,) read-only, 1.0 on the actions of the groups ``channels`` (:func:`is_channel_selection`), 0.0
    elsewhere (built once per selection: the env step and the actor call use it)."""
    if not is_channel_selection(channels):
        raise ValueError(f"residual channels must be a non-empty selection of {list(RESIDUAL_CHANNELS)}, "
                         f"got {list(channels)!r:.120}")
    mask = np.zeros(constants.N_ACTIONS)
    for c in channels:
        mask[_RESIDUAL_SLICES[c]] = 1.0
    mask.flags.writeable = False
    return mask


def rear_follow_rate(front_rad: float, front_rate_radps: float, rear_rad: float, speed_mps: float,
                     half_base_m: float = _HALF_BASE_M) -> float:
    """The rear articulation rate [rad/s] at which no axle slides sideways, given the front joint's angle and
    rate, the rear joint's angle and the forward speed (the middle axle's; the front's in a steady turn).

    The three frames: front and rear axles ``half_base_m`` from their joints, the middle axle midway between
    the joints.  With the middle frame's axle rolling at ``speed_mps`` and yawing at w, the front axle
    rolls without sliding when w = (v sin g_f - b g_f') / (b (1 + cos g_f)), and the rear one when
    g_r' = w (1 + cos g_r) - (v / b) sin g_r (joint angles signed so that a steady turn has g_f = g_r).
    In a steady turn (g_f = g_r, g_f' = 0) the rate is 0; driving forward, g_r settles on g_f within about
    b of travel; at a standstill it counter-swings (g_r' = -g_f'), the only way neither axle slides.
    """
    b = half_base_m
    w = (speed_mps * math.sin(front_rad) - b * front_rate_radps) / (b * (1.0 + math.cos(front_rad)))
    return w * (1.0 + math.cos(rear_rad)) - speed_mps / b * math.sin(rear_rad)


def _arc_reach(cfg: ClassicalConfig) -> tuple[np.ndarray, np.ndarray]:
    """Candidate curvatures (n,) [1/m] and, per candidate, the arc length (n, 30, 20) [m] at which its
    corridor first covers each height-map cell (inf: never within ``avoid_range_m``)."""
    kappas = np.linspace(-_KAPPA_MAX, _KAPPA_MAX, cfg.n_arcs)
    s = np.arange(cfg.avoid_range_m[0], cfg.avoid_range_m[1] + 1e-9, 0.25)
    reach = np.full((cfg.n_arcs, *_HM_X.shape), np.inf)
    for k, kap in enumerate(kappas):
        if abs(kap) < 1e-6:
            px, py = s, np.zeros_like(s)
        else:
            px, py = np.sin(kap * s) / kap, (1.0 - np.cos(kap * s)) / kap
        inside = (_HM_X[..., None] - px) ** 2 + (_HM_Y[..., None] - py) ** 2 < cfg.corridor_half_width_m**2
        first = np.argmax(inside, axis=-1)
        reach[k] = np.where(inside.any(axis=-1), s[first], np.inf)
    return kappas, reach


def _heights_m(heightmap01: np.ndarray) -> np.ndarray:
    return (np.asarray(heightmap01, dtype=float).reshape(_HM_X.shape) * 2.0 - 1.0) * observation.HEIGHTMAP_RANGE_M


def ground_plane(heightmap01: np.ndarray) -> np.ndarray:
    """Least-squares plane of the (scaled, [0, 1]) height map: (dh/dx forward, dh/dy left, offset [m])."""
    return _PLANE_PINV @ _heights_m(heightmap01).ravel()


def forward_grade(heightmap01: np.ndarray) -> np.ndarray:
    """dh/dx (forward) of the least-squares planes of (scaled, [0, 1]) height maps (..., 30, 20) or (..., 600): the
    ground's slope along the heading, batched (:func:`ground_plane`'s first coefficient)."""
    h = np.asarray(heightmap01, dtype=float)
    h = h.reshape(*h.shape[:-2], -1) if h.shape[-2:] == _HM_X.shape else h
    return ((h * 2.0 - 1.0) * observation.HEIGHTMAP_RANGE_M) @ _PLANE_PINV[0]


def slope_torque_action(grade):
    """The wheel torque action holding the vehicle on ground of slope ``grade`` (dh/dx along the heading), its
    weight shared by the six wheels: the feed-forward of the controller's speed law (float or array)."""
    return grade / np.sqrt(1.0 + grade * grade) * (
        constants.TOTAL_MASS_KG * constants.GRAVITY_MPS2 * constants.WHEEL_RADIUS_M / constants.N_WHEELS
    ) / constants.WHEEL_TORQUE_LIMIT_NM


def obstacle_cells(heightmap01: np.ndarray, cfg: ClassicalConfig) -> np.ndarray:
    """(30, 20) bool: cells of the (scaled, [0, 1]) height map that are obstacles (high above its plane, steep)."""
    h = _heights_m(heightmap01)
    return _obstacles(h, _PLANE_PINV @ h.ravel(), cfg)


def _obstacles(h: np.ndarray, plane: np.ndarray, cfg: ClassicalConfig) -> np.ndarray:
    """:func:`obstacle_cells` of the heights ``h`` (30, 20) [m] and their ``plane`` (:func:`ground_plane`)."""
    a, b, c = plane
    high = h - (a * _HM_X + b * _HM_Y + c) > cfg.obstacle_height_m
    step = np.zeros_like(h)
    dx, dy = np.abs(np.diff(h, axis=0)), np.abs(np.diff(h, axis=1))
    step[1:] = np.maximum(step[1:], dx)
    step[:-1] = np.maximum(step[:-1], dx)
    step[:, 1:] = np.maximum(step[:, 1:], dy)
    step[:, :-1] = np.maximum(step[:, :-1], dy)
    return high & (step > cfg.obstacle_slope * sensors.HEIGHTMAP_CELL_M)


class ClassicalController:
    """Pure pursuit with obstacle avoidance + speed control + levelling; ``controller(obs) -> (14,) action``."""

    name = "classical (pure pursuit + speed P + levelling)"

    def __init__(self, config: ClassicalConfig = ClassicalConfig()):
        self.config = config
        self._kappas, self._reach = _arc_reach(config)

    def steer(self, curvature: float, heightmap01: np.ndarray, distance_m: float) -> tuple[float, bool]:
        """The curvature to drive: ``curvature`` if its corridor is clear, else the closest clear one,
        else (blocked) the one closest to ``curvature`` of those that run longest before they meet an obstacle
        (beside a boulder every arc meets it at once: then ``curvature`` itself; why, with the measurements:
        ``docs/design_notes.md``, "Classical controller").

        Returns (curvature [1/m], blocked: no candidate is clear).
        """
        h = _heights_m(heightmap01)
        return self._steer(curvature, h, _PLANE_PINV @ h.ravel(), distance_m)

    def _steer(self, curvature: float, h: np.ndarray, plane: np.ndarray, distance_m: float) -> tuple[float, bool]:
        """:meth:`steer` on the heights ``h`` (30, 20) [m] and their plane (:func:`ground_plane`)."""
        if distance_m < self.config.avoid_min_distance_m:
            return curvature, False
        obstacles = _obstacles(h, plane, self.config)
        if not obstacles.any():
            return curvature, False
        first_hit = np.where(obstacles, self._reach, np.inf).min(axis=(1, 2))  # (n,) [m]
        nearest = int(np.argmin(np.abs(self._kappas - curvature)))
        if np.isinf(first_hit[nearest]):
            return curvature, False
        clear = np.flatnonzero(np.isinf(first_hit))
        if clear.size == 0:
            longest = np.flatnonzero(first_hit == first_hit.max())
            return float(self._kappas[longest[np.argmin(np.abs(self._kappas[longest] - curvature))]]), True
        return float(self._kappas[clear[np.argmin(np.abs(self._kappas[clear] - curvature))]]), False

    def corrected(self, obs: np.ndarray, correction: np.ndarray, channels: tuple[str, ...] = RESIDUAL_CHANNELS,
                  on: str = "actions") -> np.ndarray:
        """This controller's action for ``obs`` corrected by ``correction`` (a residual policy's) on the action
        groups ``channels`` (:data:`RESIDUAL_CHANNELS`; the rest of ``correction`` is ignored), clipped to
        [-1, 1]; float32, (14,) or (n, 14) as ``obs``.  ``on`` (:data:`RESIDUAL_TARGETS`): "actions" adds the
        correction to the action; "setpoints" to the controller's setpoints (``__call__``'s ``setpoints``)."""
        require_target(on)
        correction = np.where(residual_mask(tuple(channels)) > 0, np.asarray(correction, dtype=np.float64), 0.0)
        if on == "setpoints":
            return sensors.clip(self(obs, correction), -1.0, 1.0).astype(np.float32)
        return sensors.clip(self(obs) + correction, -1.0, 1.0).astype(np.float32)

    def __call__(self, obs: np.ndarray, setpoints: np.ndarray | None = None) -> np.ndarray:
        """The action for ``obs``; ``setpoints`` (14,) or (n, 14) in action order, offsets of what the
        controller aims at rather than of what it commands: [0] the front articulation's target angle (before
        the rate band; [1] unused: the rear follows the front), [2:8] each piston's ride height (the levelling
        pulls towards it, so an offset shifts the pose by as much and no more), [8:14] the wheel torques."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim == 2:
            rows = (
                [None] * len(obs) if setpoints is None else np.broadcast_to(setpoints, (len(obs), constants.N_ACTIONS))
            )
            return np.stack([self(o, s) for o, s in zip(obs, rows, strict=True)])
        off = np.zeros(constants.N_ACTIONS) if setpoints is None else np.asarray(setpoints, dtype=np.float64)
        f = observation.split(obs)
        tx, ty = f["target_xy"] * TARGET_DISTANCE_DEFAULT_M
        d = math.hypot(tx, ty)
        v_fwd = float(f["linear_velocity"][0])
        h = _heights_m(f["heightmap"])
        plane = _PLANE_PINV @ h.ravel()  # (fitted once: the obstacles' and the slope feed-forward's)
        curvature, blocked = self._pursuit(f, tx, ty, d, h, plane)
        art_front, art_rear = self._articulation(f, curvature, v_fwd, float(off[0]))
        wheels = self._wheel_torques(f, curvature, blocked, tx, d, v_fwd, float(plane[0]),
                                     off[constants.ACTION_WHEELS])
        piston = self._levelling(f, off[constants.ACTION_SUSPENSION])
        return np.concatenate(([art_front, art_rear], piston, wheels)).astype(np.float32)

    def _pursuit(self, f: dict, tx: float, ty: float, d: float, h: np.ndarray, plane: np.ndarray
                 ) -> tuple[float, bool]:
        """Pure pursuit along the line through the target with its heading, round the obstacles of the heights
        ``h`` (:meth:`steer`): (curvature [1/m], blocked).  The look-ahead point is ahead of our projection on
        that line and may lie beyond the target, so that the vehicle settles on the line and arrives aligned
        with the target heading."""
        cfg = self.config
        psi = float(f["target_heading"][0]) * math.pi  # target heading relative to ours
        hx, hy = math.cos(psi), math.sin(psi)
        along = -(tx * hx + ty * hy)  # our position on the line, < 0 before the target
        near = cfg.approach_lookahead_m > 0.0 and d <= cfg.approach_distance_m
        ahead = along + max(cfg.approach_lookahead_m if near else cfg.lookahead_min_m, cfg.lookahead_fraction * d)
        cx, cy = tx + ahead * hx, ty + ahead * hy
        look2 = max(cx * cx + cy * cy, 1e-6)
        return self._steer(2.0 * cy / look2, h, plane, d)  # pure pursuit: kappa = 2 y / L^2

    def _articulation(self, f: dict, curvature: float, v_fwd: float, offset: float) -> tuple[float, float]:
        """The two articulation actions for ``curvature`` (front target offset by ``offset``): the front joint
        steered no faster than ``steer_rate_radps``, the rear following it (:func:`rear_follow_rate`)."""
        cfg = self.config
        # two equal articulation angles g give a radius R = b cot(g / 2) ... solve for g
        gamma = 2.0 * math.atan(_HALF_BASE_M * curvature)
        art = min(max(gamma / constants.ARTICULATION_LIMIT_RAD + offset, -1.0), 1.0)
        # the articulation's P controller turns at gain x error, so the front target stays within rate / gain of
        # the present angle
        front_now, rear_now = (float(a) for a in f["articulation"])
        gain, limit = constants.ARTICULATION_GAIN_PER_S, constants.ARTICULATION_LIMIT_RAD
        band = cfg.steer_rate_radps / (gain * limit)
        if not cfg.rear_follow:
            now = 0.5 * (front_now + rear_now)
            art_front = art_rear = min(max(art, now - band), now + band)
            return art_front, art_rear
        art_front = min(max(art, front_now - band), front_now + band)
        # the front joint's rate under its P controller (capped at the joint's top speed), the rear's to match
        top = constants.ARTICULATION_MAX_SPEED_RADPS
        front_rate = min(max(gain * limit * (art_front - front_now), -top), top)
        rear_rate = rear_follow_rate(front_now * limit, front_rate, rear_now * limit, v_fwd)
        rear_rate = min(max(rear_rate, -top), top)
        return art_front, min(max(rear_now + rear_rate / (gain * limit), -1.0), 1.0)

    def _wheel_torques(self, f: dict, curvature: float, blocked: bool, tx: float, d: float, v_fwd: float,
                       grade: float, offsets: np.ndarray) -> np.ndarray:
        """(6,) wheel actions: a P controller on the forward speed plus a feed-forward against the ground's
        slope ``grade`` along our heading (dh/dx of the height map's plane; the chassis pitch also holds the
        suspension's pose), split by the turn (an electronic differential), cut on spinning or locking wheels
        and shared by the wheel loads; each offset by ``offsets``."""
        cfg = self.config
        v_des = max(cfg.min_speed_mps, min(cfg.cruise_speed_mps, cfg.approach_gain_per_s * d))
        if blocked:
            v_des = min(v_des, cfg.blocked_speed_mps)
        if tx < 0:  # target missed (behind us, we cannot reverse): creep on past it rather than stall
            v_des = cfg.min_speed_mps
        torque = min(max(cfg.speed_gain * (v_des - v_fwd), -cfg.torque_limit), cfg.torque_limit)
        torque += float(slope_torque_action(grade))
        split = min(max(curvature * 0.5 * constants.TRACK_WIDTH_M, -0.5), 0.5)
        # traction control cuts the drive torque of a spinning wheel (slip < 0), never the braking
        # (cutting it downhill lets the vehicle run away), nor near standstill (slip is ill-conditioned)
        grip = sensors.clip(1.0 - (-f["slip"] - cfg.slip_limit) / cfg.slip_limit, 0.2, 1.0)
        if torque < 0.0:  # braking: an anti-lock cut, milder
            grip = sensors.clip(1.0 - (f["slip"] - cfg.slip_limit) / cfg.slip_limit, cfg.abs_floor, 1.0)
        if abs(v_fwd) < cfg.traction_min_speed_mps:
            grip[:] = 1.0
        # torque shared in proportion to the wheels' loads (each wheel's share of the traction it has)
        loads = np.maximum(f["wheel_load"], 0.0)
        share = loads / loads.mean() if loads.sum() > 0.0 else np.ones(constants.N_WHEELS)
        share = 1.0 + cfg.load_split * (share - 1.0)
        return sensors.clip(torque * (1.0 - split * _LEFT) * grip * share + offsets, -1.0, 1.0)

    def _levelling(self, f: dict, ride_offsets: np.ndarray) -> np.ndarray:
        """(6,) piston actions: roll (and pitch) integrated into the piston targets, pulled gently towards a
        raised ride height (offset by ``ride_offsets``) so that levelling never sits the frame down."""
        cfg = self.config
        roll, pitch = (float(a) for a in f["roll_pitch"])
        piston = f["piston"] + (-cfg.level_gain * roll * _LEFT + cfg.pitch_level_gain * pitch * _FRONT)
        piston += cfg.ride_gain * (cfg.ride_height + ride_offsets - piston)
        return sensors.clip(piston, -1.0, 1.0)
