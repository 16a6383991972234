"""The paper's reward [P IV-B, docs/specification.md §7] as named terms, composed as in its formula:

    r = r_tar + r_prog * r_roll * r_speed * r_forces * (r_head + r_slip_par + r_slip_perp) / 3
        + r_energy + r_side

Every term is a small function of physical quantities and the weights of a
:class:`RewardConfig` (default :data:`PAPER`, the paper's); :func:`compute` returns
the total and the dict of terms (the env reports it in ``info["reward_terms"]``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from xt28_sim.constants import RATES

TARGET_DISTANCE_M = 0.3  # target reached: closer than 0.3 m ...
TARGET_HEADING_RAD = np.radians(9.0)  # ... and 9 deg
#: the paper's target criterion as (distance [m], heading [rad]): what an env starts with (Xt28Env.target_tolerance)
PAPER_TARGET_TOLERANCE = (TARGET_DISTANCE_M, float(TARGET_HEADING_RAD))
K_TAR_FRACTION = 0.05  # k_tar = 5 % of the maximum undiscounted return
K_D_M = 5.0
ROLL_FREE_RAD = np.radians(5.0)
K_ROLL_RAD = np.pi / 16
V_LIM_MPS = 0.8
K_SPEED = 2.0
K_FORCES = 0.1
K_SLIP = 0.3
K_ALPHA = 6.0
K_ENERGY = -1.0
K_SIDEWALL = -0.2


@dataclass(frozen=True)
class RewardConfig:
    """The reward's shaping constants [P IV-B]; the defaults are the paper's (:data:`PAPER`).

    A deviation (e.g. a softer slip factor for a training experiment) is a changed copy,
    ``PAPER.replace(k_slip=0.5)``, passed to ``Xt28Env(reward=...)``; the target criteria
    (0.3 m, 9 deg) define the task, not its shaping, and stay fixed.  The target bonus is
    shaping too: its share of the maximum return (the paper's 5 %) sets both k_tar and the
    maximum return the episode's return is normalised by, so a return stays within [.., 1].

    Attributes:
        k_d_m: heading term's distance scale [m] (r_head's width is d / k_d).
        roll_free_rad: roll below which r_roll is 1 [rad].
        k_roll_rad: r_roll's width [rad].
        v_lim_mps: speed above which r_speed falls [m/s]; k_speed: its rate [s/m].
        k_forces: r_forces' width (std of the normalised wheel loads) [-].
        k_slip: r_slip_par's width per wheel [-].
        k_alpha: r_slip_perp's frequency (slip angles clipped to +-pi / k_alpha) [-].
        k_energy: weight of the work term [-]; k_sidewall: reward per sidewall contact [-].
        target_bonus_fraction: k_tar's share of the maximum undiscounted return [-] (the paper's 0.05).
    """

    k_d_m: float = K_D_M
    roll_free_rad: float = float(ROLL_FREE_RAD)
    k_roll_rad: float = K_ROLL_RAD
    v_lim_mps: float = V_LIM_MPS
    k_speed: float = K_SPEED
    k_forces: float = K_FORCES
    k_slip: float = K_SLIP
    k_alpha: float = K_ALPHA
    k_energy: float = K_ENERGY
    k_sidewall: float = K_SIDEWALL
    target_bonus_fraction: float = K_TAR_FRACTION

    def __post_init__(self):
        for name in ("k_d_m", "k_roll_rad", "k_forces", "k_slip", "k_alpha"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"RewardConfig.{name} must be a finite number > 0, got {v!r}")
        for name in ("roll_free_rad", "v_lim_mps", "k_speed", "k_energy", "k_sidewall"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"RewardConfig.{name} must be a finite number, got {v!r}")
        f = self.target_bonus_fraction
        if not (isinstance(f, (int, float)) and not isinstance(f, bool) and 0.0 <= f < 1.0):
            raise ValueError(f"RewardConfig.target_bonus_fraction must be a share of the return in [0, 1), got {f!r}")

    def replace(self, **changes) -> RewardConfig:
        return dataclasses.replace(self, **changes)


#: the paper's reward
PAPER = RewardConfig()


@dataclass(frozen=True)
class RewardInputs:
    """What one control step's reward depends on.

    Attributes:
        d_prev_m, d_m: horizontal distance to the target before and after the step [m].
        heading_error_rad: Psi, target heading minus vehicle heading [rad].
        reached: the target was reached this step.
        roll_rad: chassis roll [rad].
        speed_mps: |v| of the reference frame [m/s].
        wheel_loads: (6,) normal loads over vehicle weight [-].
        slip: (6,) longitudinal slip [-]; slip_angle: (6,) [rad].
        work_j: work of all actuated joints over the step [J]; work_max_j: its upper bound [J].
        n_sidewall: sidewall contacts this step.
        k_tar: the target bonus of this episode.
    """

    d_prev_m: float
    d_m: float
    heading_error_rad: float
    reached: bool
    roll_rad: float
    speed_mps: float
    wheel_loads: np.ndarray
    slip: np.ndarray
    slip_angle: np.ndarray
    work_j: float
    work_max_j: float
    n_sidewall: int
    k_tar: float


def _gauss(x: float, k: float) -> float:
    """exp(-(x / k)^2 / 2)."""
    t = x / k
    return math.exp(-0.5 * (t * t))


# The terms take the step's physical quantities, six values per wheel at most: on Python floats, which is
# several times cheaper than numpy's per-call cost on arrays that small (and equal to it within 1e-15).


def r_tar(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    return i.k_tar if i.reached else 0.0


def r_prog(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    return (i.d_prev_m - i.d_m) * RATES.control_hz


def r_head(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    return _gauss(float(i.heading_error_rad), max(i.d_m, 1e-9) / c.k_d_m)


def r_roll(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    return _gauss(float(i.roll_rad), c.k_roll_rad) if abs(i.roll_rad) > c.roll_free_rad else 1.0


def r_speed(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    return min(1.0, math.exp(c.k_speed * (c.v_lim_mps - abs(float(i.speed_mps)))))


def r_forces(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    loads = _floats(i.wheel_loads)
    mean = sum(loads) / len(loads)
    spread = math.sqrt(sum((f - mean) * (f - mean) for f in loads) / len(loads))  # np.std's definition
    return _gauss(spread, c.k_forces)


def r_slip_par(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    return math.prod(_gauss(s, c.k_slip) for s in _floats(i.slip))


def r_slip_perp(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    bound = math.pi / c.k_alpha
    return math.prod(0.5 * math.cos(c.k_alpha * min(max(a, -bound), bound)) + 0.5 for a in _floats(i.slip_angle))


def _floats(values) -> list[float]:
    return np.asarray(values, dtype=float).ravel().tolist()


def r_energy(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    return c.k_energy * i.work_j / i.work_max_j


def r_side(i: RewardInputs, c: RewardConfig = PAPER) -> float:
    return c.k_sidewall * i.n_sidewall


TERMS = {
    "r_tar": r_tar,
    "r_prog": r_prog,
    "r_head": r_head,
    "r_roll": r_roll,
    "r_speed": r_speed,
    "r_forces": r_forces,
    "r_slip_par": r_slip_par,
    "r_slip_perp": r_slip_perp,
    "r_energy": r_energy,
    "r_side": r_side,
}


def compute(i: RewardInputs, config: RewardConfig = PAPER) -> tuple[float, dict[str, float]]:
    """The step reward and every term (each term's value, before composition), with ``config``'s weights."""
    t = {name: float(fn(i, config)) for name, fn in TERMS.items()}
    total = (
        t["r_tar"]
        + t["r_prog"]
        * t["r_roll"]
        * t["r_speed"]
        * t["r_forces"]
        * (t["r_head"] + t["r_slip_par"] + t["r_slip_perp"])
        / 3.0
        + t["r_energy"]
        + t["r_side"]
    )
    return total, t


def max_return(d0_m: float, fraction: float = K_TAR_FRACTION) -> float:
    """Maximum undiscounted return: d_0 f_control + k_tar, with k_tar ``fraction`` of it (the paper's 5 %)."""
    return d0_m * RATES.control_hz / (1.0 - fraction)


def target_bonus(d0_m: float, fraction: float = K_TAR_FRACTION) -> float:
    """k_tar = fraction / (1 - fraction) * d_0 * f_control (the paper's: 0.05 / 0.95)."""
    return fraction * max_return(d0_m, fraction)


def target_reached(d_m: float, heading_error_rad: float, distance_m: float = TARGET_DISTANCE_M,
                   heading_rad: float = TARGET_HEADING_RAD) -> bool:
    """The target pose is reached: closer than ``distance_m`` and within ``heading_rad`` of its heading (the
    paper's criterion, 0.3 m and 9 deg, unless a training curriculum loosens it: ``Xt28Env.set_target_tolerance``)."""
    return d_m < distance_m and abs(heading_error_rad) < heading_rad
