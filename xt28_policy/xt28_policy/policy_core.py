"""The policy node's core, without ROS: input freshness, the actor call and the safe stop.

:class:`PolicyCore` decides, at each 12 Hz control tick, what to command:

* inputs missing (none received yet) -> wait (no command: there is nothing to stop);
* inputs older than ``stale_periods`` control periods at the tick -> the safe
  stop, with the reason: articulation and pistons held at the last measured
  positions, zero wheel torque, wheel brakes requested;
* otherwise the actor's action on the observation, checked: shape (14,),
  finite (else the safe stop), clipped to [-1, 1].  It never returns a NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from xt28_msgs_py import pistons
from xt28_msgs_py.layout import CONTROL_PERIOD_NS, param
from xt28_msgs_py.observation import OBS_SIZE
from xt28_policy.actor import Actor, load_actor
from xt28_policy.errors import Xt28PolicyError, require
from xt28_sim import constants


class PolicyNodeError(Xt28PolicyError, ValueError):
    """The policy node's configuration is out of its domain."""



@dataclass(frozen=True)
class PolicyConfig:
    """Policy node configuration; the node declares one ROS parameter per field."""

    actor: str = param("classical", "'classical', 'classical:FILE.json' (the controller configured by that file), "
                                    "'shipped' (the package's trained policy) or the path of an exported actor file")
    stale_periods: float = param(3.0, "inputs older than this many control periods at a tick -> safe stop")
    sync_inputs: bool = param(True, "wait, within a tick, for the inputs stamped at the tick (lockstep determinism)")
    command_subscribers: int = param(1, "no command until this many subscribers are matched on cmd (the simulator; "
                                        "with a recorder 2, so that it records the run from its first command)")

    def __post_init__(self) -> None:
        require(isinstance(self.actor, str) and bool(self.actor), PolicyNodeError,
                "actor must be 'shipped', 'classical', 'classical:FILE.json' or the path of an exported actor file")
        require(self.stale_periods > 0, PolicyNodeError, f"stale_periods must be > 0, got {self.stale_periods}")
        require(self.command_subscribers >= 0, PolicyNodeError,
                f"command_subscribers must be >= 0, got {self.command_subscribers}")


@dataclass(frozen=True)
class Decision:
    """What to command: ``action`` (14,) in [-1, 1]; ``brake`` for the safe stop; ``reason`` why it stops."""

    action: np.ndarray
    brake: bool = False
    reason: str = ""

    @property
    def safe_stop(self) -> bool:
        return self.brake


def hold_action(q: np.ndarray | None) -> np.ndarray:
    """The (14,) action holding articulation and pistons at joint positions ``q`` (14,), zero wheel torque."""
    a = np.zeros(constants.N_ACTIONS)
    if q is not None:
        q = np.asarray(q, dtype=float)
        a[constants.ACTION_ARTICULATION] = q[constants.ACTION_ARTICULATION] / constants.ARTICULATION_LIMIT_RAD
        piston = pistons.piston_length(q[constants.ACTION_SUSPENSION])
        a[constants.ACTION_SUSPENSION] = pistons.piston_action(piston)
    a = np.where(np.isfinite(a), a, 0.0)
    return np.clip(a, -1.0, 1.0)


class PolicyCore:
    """Freshness check, actor call and safe stop; see the module docstring."""

    def __init__(self, config: PolicyConfig = PolicyConfig(), actor: Actor | None = None):
        self.config = config
        self.actor = actor if actor is not None else load_actor(config.actor)
        self._max_age_ns = int(config.stale_periods * CONTROL_PERIOD_NS)
        self.safe_stops = 0

    def input_problem(self, tick_ns: int, stamps: dict[str, int | None]) -> tuple[str, str]:
        """("wait" | "stale" | "", why) for the input stamps [ns] at the tick (None: never received)."""
        missing = [k for k, t in stamps.items() if t is None]
        if missing:
            return "wait", f"waiting for {', '.join(missing)}"
        old = {k: (tick_ns - t) * 1e-9 for k, t in stamps.items() if tick_ns - t > self._max_age_ns}
        if old:
            ages = ", ".join(f"{k} {age:.3f} s" for k, age in old.items())
            return "stale", f"inputs older than {self.config.stale_periods:g} control periods: {ages}"
        return "", ""

    def safe_stop(self, q: np.ndarray | None, reason: str) -> Decision:
        """The safe stop (hold, zero torque, brakes) with its reason."""
        self.safe_stops += 1
        return Decision(hold_action(q), brake=True, reason=reason)

    def act(self, obs: np.ndarray, q: np.ndarray | None) -> Decision:
        """The actor's checked action on a (634,) observation; the safe stop if it is unusable."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != (OBS_SIZE,) or not np.isfinite(obs).all():
            return self.safe_stop(q, f"observation unusable (shape {obs.shape} or non-finite)")
        try:
            a = np.asarray(self.actor(obs), dtype=np.float64).reshape(-1)
        except Exception as e:  # an actor bug must not take the node down: stop the vehicle instead
            return self.safe_stop(q, f"actor failed: {type(e).__name__}: {e}")
        if a.shape != (constants.N_ACTIONS,):
            return self.safe_stop(q, f"actor returned shape {a.shape}, expected ({constants.N_ACTIONS},)")
        if not np.isfinite(a).all():
            return self.safe_stop(q, f"actor returned non-finite values at {np.flatnonzero(~np.isfinite(a)).tolist()}")
        return Decision(np.clip(a, -1.0, 1.0))
