"""Training envs in Ray actors on an embedded Ray (in a private network, see test_cluster_ray.py): the Ray
VecEnv steps alike compiled or not and ends on a dead actor; a training through it takes the subprocess run's
steps and resumes."""

from __future__ import annotations

import pytest
from cluster_helpers import needs_private_network, ray_check

pytestmark = needs_private_network


@pytest.fixture(scope="module")
def embedded(tmp_path_factory) -> dict:
    """The training checks on one embedded Ray (one start)."""
    return ray_check("training", str(tmp_path_factory.mktemp("ray_training")))


def test_training_through_ray_actors_takes_the_same_steps_and_resumes(embedded):
    found = embedded["train"]
    assert found["metrics_equal"] and found["weights_equal"] and found["rows"] >= 1, found
    assert found["steps"][0] == found["steps"][1] == 256, found


def test_the_ray_vec_env_steps_alike_compiled_or_not_and_ends_on_a_dead_actor(embedded):
    found = dict(embedded["vec-env"])
    idle = {k: found.pop(k) for k in ("idle_cores_True", "idle_cores_False")}
    assert found == {"default_compiled": False, "compiled_True": True, "compiled_False": False, "equal": True,
                     "envs_per_actor": 2, "dead_actor": "a training env's Ray actor died", "closed_True": True,
                     "closed_False": True}
    # the default, ordinary calls: idle actors wait without a core (a compiled graph's poll holds one per actor)
    assert idle["idle_cores_False"] < 0.2, idle
