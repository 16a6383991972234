"""A controller built without learning, from the same 634 observations as the policy.

* Steering: pure pursuit along the line through the target with its heading
  (so that the vehicle arrives aligned), both articulation joints at the same
  angle, the angle from the pursuit curvature.
* Speed: a P controller on the forward speed with a slope feed-forward, equal
  torque per side, split between inner and outer wheels by the turn radius
  (an electronic differential).
* Suspension: levelling from roll and pitch, as an integrator on the piston
  positions the vehicle observes.

It implements the actor interface (``__call__(obs) -> action``), so the same
code runs in the Gymnasium env, the evaluation and the ROS policy node.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from xt28_sim import constants as C
from xt28_sim import observation as O

_LEFT = np.array([1.0 if w.endswith("left") else -1.0 for w in C.WHEEL_POSITIONS])
_FRONT = np.array([{"front": 1.0, "middle": 0.0, "rear": -1.0}[C.WHEEL_FRAME[w]] for w in C.WHEEL_POSITIONS])
#: distance between the articulation joints' pivot and the axles [m]: the pursuit's wheelbase
_HALF_BASE_M = C.AXLE_X_M["front"] - C.ARTICULATION_X_M["articulation_front"]


@dataclass(frozen=True)
class ClassicalConfig:
    """Gains and limits of the classical controller.

    Attributes:
        cruise_speed_mps: speed far from the target (below the 0.8 m/s reward limit).
        approach_gain_per_s: desired speed = gain * distance near the target [1/s].
        min_speed_mps: creep speed on the last metres.
        speed_gain: wheel torque per speed error, as a fraction of full torque per m/s.
        lookahead_min_m, lookahead_fraction: pure-pursuit look-ahead = max(min, fraction * distance).
        level_gain: piston change per control step per radian of roll or pitch (normalised stroke).
        ride_height: the mean piston position levelling is pulled towards (normalised, 0 = mid stroke).
        ride_gain: how strongly, per control step.
    """

    cruise_speed_mps: float = 0.78
    approach_gain_per_s: float = 0.5
    min_speed_mps: float = 0.2
    speed_gain: float = 1.2
    lookahead_min_m: float = 6.0
    lookahead_fraction: float = 0.2
    level_gain: float = 0.6
    ride_height: float = 0.3
    ride_gain: float = 0.1


class ClassicalController:
    """Pure pursuit + speed control + levelling; ``controller(obs) -> (14,) action in [-1, 1]``."""

    name = "classical (pure pursuit + speed P + levelling)"

    def __init__(self, config: ClassicalConfig = ClassicalConfig()):
        self.config = config

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim == 2:
            return np.stack([self(o) for o in obs])
        cfg = self.config
        f = O.split(obs)
        tx, ty = f["target_xy"] * O.TARGET_DISTANCE_SCALE_M
        psi = float(f["target_heading"][0]) * math.pi  # target heading relative to ours
        v_fwd = float(f["linear_velocity"][0])
        roll, pitch = (float(a) for a in f["roll_pitch"])
        d = math.hypot(tx, ty)

        # --- steering: pure pursuit along the line through the target with its heading;
        # the look-ahead point is ahead of our projection on that line, never past the target
        hx, hy = math.cos(psi), math.sin(psi)
        along = -(tx * hx + ty * hy)  # our position on the line, < 0 before the target
        ahead = min(along + max(cfg.lookahead_min_m, cfg.lookahead_fraction * d), 0.0)
        cx, cy = tx + ahead * hx, ty + ahead * hy
        look2 = max(cx * cx + cy * cy, 1e-6)
        curvature = 2.0 * cy / look2  # pure pursuit: kappa = 2 y / L^2
        # two equal articulation angles g give a radius R = b cot(g / 2) ... solve for g
        gamma = 2.0 * math.atan(_HALF_BASE_M * curvature)
        art = np.clip(gamma / C.ARTICULATION_LIMIT_RAD, -1.0, 1.0)

        # --- speed: P on forward speed + feed-forward against the slope, electronic differential
        v_des = max(cfg.min_speed_mps, min(cfg.cruise_speed_mps, cfg.approach_gain_per_s * d))
        if cx < 0:  # target behind: stop
            v_des = 0.0
        slope_ff = -math.sin(pitch) * (C.TOTAL_MASS_KG * C.GRAVITY_MPS2 * C.WHEEL_RADIUS_M / C.N_WHEELS)
        torque = cfg.speed_gain * (v_des - v_fwd) + slope_ff / C.WHEEL_TORQUE_LIMIT_NM
        split = np.clip(curvature * 0.5 * C.TRACK_WIDTH_M, -0.5, 0.5)
        wheels = np.clip(torque * (1.0 - split * _LEFT), -1.0, 1.0)

        # --- levelling: integrate roll and pitch into the piston targets, pulled gently
        # towards a raised ride height (ground clearance) so that levelling never sits the frame down
        piston = f["piston"] + cfg.level_gain * (-roll * _LEFT + pitch * _FRONT)
        piston += cfg.ride_gain * (cfg.ride_height - piston)
        piston = np.clip(piston, -1.0, 1.0)

        return np.concatenate(([art, art], piston, wheels)).astype(np.float32)
