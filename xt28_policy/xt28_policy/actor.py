"""The actor interface every controller of the stack implements, and how to load one by name.

An actor maps a (634,) float32 observation (or a batch (n, 634)) to a (14,)
action in [-1, 1] (or (n, 14)).  The env, the evaluation, the experiments and
the ROS policy node all take an actor; none of them imports the trainer.

``load_actor(spec)`` accepts:
  * ``"classical"``: the classical controller (:mod:`xt28_policy.classical`);
  * ``"shipped"``: the policy shipped with the package (``xt28_policy/data/policy/policy.pt``);
  * a path to an exported actor file (:mod:`xt28_policy.export`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Actor(Protocol):
    name: str

    def __call__(self, obs: np.ndarray) -> np.ndarray: ...


CLASSICAL = "classical"
SHIPPED = "shipped"
SHIPPED_POLICY = Path(__file__).resolve().parent / "data" / "policy" / "policy.pt"


def load_actor(spec: str | Path) -> Actor:
    """An actor from ``"classical"``, ``"shipped"`` or the path of an exported actor file."""
    if str(spec) == SHIPPED:
        spec = SHIPPED_POLICY
    if str(spec) == CLASSICAL:
        from xt28_policy.classical import ClassicalController

        return ClassicalController()
    from xt28_policy.export import load_exported  # torch is only needed for learned actors

    return load_exported(Path(spec))
