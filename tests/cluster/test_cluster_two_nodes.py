"""A two-node Ray cluster on this machine (in a private network, see test_cluster_ray.py): episodes and
training envs on both nodes."""

from __future__ import annotations

from cluster_helpers import needs_private_network, ray_check

pytestmark = needs_private_network


def test_a_two_node_cluster_runs_episodes_and_training_envs_on_both_nodes():
    found = ray_check("two-nodes")
    assert found == {"nodes": 2, "used": 2, "equal": True, "env_nodes": 2, "transport": "socket", "trained_steps": 128}
