"""Wheel actions as speed commands: our deviation (``xt28-train --wheel-actions speed``, ``RunConfig.wheel_actions``);
the paper's wheel actions are torques, and so are the simulator's and the ROS command's.

Why: the physics has no rolling resistance, so on even ground a wheel under any torque much above ~0.16 kN m
(a wheel action of ~0.008) runs up to its 1.5 rad/s limit.  Over most of the action range the vehicle's speed is
a step function of the torque action, flat where an exploring policy's actions lie (sigma 0.2-0.4): the learnt
policies drive at the limit, 0.93-1.30 m/s against the reward's 0.8 m/s, while the classical controller holds
0.71 m/s with a mean wheel action of 0.008 (``scripts/reward_terms.py``, docs/training_log.md).

With speed commands a wheel action ``a`` asks for the forward speed ``a * SPEED_LIMIT_MPS`` (the wheels' 1.5 rad/s
times their radius), and a law of the classical controller's form (a P law on the vehicle's forward speed plus the
feed-forward holding it on the height map's slope; its own gain, without the controller's cap, turn split and
traction control) turns it into that wheel's torque action::

    torque action = clip(GAIN_PER_MPS * (a * SPEED_LIMIT_MPS - v_forward) + slope_torque_action(grade), -1, 1)

It reads the observation only (its linear velocity), so the composition is part of the actor: the training env
applies it (``xt28_policy.envs.WheelSpeedCommands``) and an exported actor trained so (metadata
``"wheel_actions": "speed"``) does the same, wherever it runs; the simulator, its node and the command topic
still take torque actions.
"""

from __future__ import annotations

import numpy as np

from xt28_msgs_py.observation import SLICES
from xt28_policy.classical import forward_grade, slope_torque_action
from xt28_policy.errors import PolicyConfigError, require
from xt28_sim import constants

#: the wheel actions' meanings: "torque" (the paper's: x 20 kN m) or "speed" (a speed command, module docstring)
WHEEL_ACTIONS = ("torque", "speed")
#: the forward speed a wheel action of 1 asks for [m/s]: the wheels' speed limit at their rim
SPEED_LIMIT_MPS = constants.WHEEL_SPEED_LIMIT_RADPS * constants.WHEEL_RADIUS_M
#: torque action per m/s of speed error.  Full torque on all six wheels accelerates the 16.8 t vehicle by up to
#: ~11 m/s^2, so the loop's time constant is ~1 / (11 GAIN) s, and at 12 Hz a latency of a few control periods
#: (``--action-delay``, a real command path) counts.  Measured on a lesson-1 terrain, a command of 0.585 m/s
#: through ActionDelay (peak speed; the last 2 s): gain 1 settles with no delay, overshoots to 0.76 m/s with 1
#: and oscillates (0.10-1.00 m/s) with 2; gain 0.5 peaks at 0.62, 0.64, 0.79 and 0.95 m/s with 0-3 steps and
#: settles at 0.55-0.62 m/s in each.  On a rough scanned 18 deg slope it holds 0.43 m/s for that command (gain 1:
#: 0.49): the feed-forward reads the slope from the height map, the rest is left to the P law and to the policy
GAIN_PER_MPS = 0.5
_FORWARD = SLICES["linear_velocity"].start  # (the observation's forward speed [m/s], unscaled)
_HEIGHTMAP = SLICES["heightmap"]


def require_mode(mode: object) -> None:
    require(mode in WHEEL_ACTIONS, PolicyConfigError,
            f"wheel_actions must be one of {list(WHEEL_ACTIONS)}, got {mode!r:.40}")


def _speed_and_hold(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(forward speed [m/s], the slope's torque action) of observations (..., 634), each (..., 1)."""
    obs = np.asarray(obs, dtype=np.float64)
    return obs[..., _FORWARD][..., None], slope_torque_action(forward_grade(obs[..., _HEIGHTMAP]))[..., None]


def torque_actions(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """``action`` (14,) or (n, 14) with its wheel entries, speed commands for observations ``obs`` ((634,) or
    (n, 634)), replaced by the torque actions of the P law (module docstring); float32, the rest unchanged."""
    out = np.array(action, dtype=np.float32, copy=True)
    v, hold = _speed_and_hold(obs)
    wheels = np.clip(out[..., constants.ACTION_WHEELS].astype(np.float64), -1.0, 1.0)
    out[..., constants.ACTION_WHEELS] = np.clip(GAIN_PER_MPS * (wheels * SPEED_LIMIT_MPS - v) + hold, -1.0, 1.0)
    return out


def speed_commands(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """The inverse of :func:`torque_actions`: ``action`` with its wheel entries, torque actions, replaced by the
    speed commands the law turns into them (clipped to [-1, 1]; where unclipped, exactly those torques but for
    rounding), so that a clone of a torque controller (``xt28_policy.imitation`` under ``--wheel-actions speed``)
    learns commands that drive as it does; float32, the rest unchanged."""
    out = np.array(action, dtype=np.float32, copy=True)
    v, hold = _speed_and_hold(obs)
    torque = out[..., constants.ACTION_WHEELS].astype(np.float64)
    out[..., constants.ACTION_WHEELS] = np.clip((v + (torque - hold) / GAIN_PER_MPS) / SPEED_LIMIT_MPS, -1.0, 1.0)
    return out
