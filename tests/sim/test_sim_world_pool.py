"""Worlds kept for reuse: a closed env's physics client serves the next env on the same terrain, cleared of
what was added to it, and as many are kept as the process allows (xt28_sim.world.open_world/close_world)."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from xt28_sim import world
from xt28_sim.env import Xt28Env
from xt28_sim.errors import ConfigError
from xt28_sim.terrain import flat_terrain


@pytest.fixture(autouse=True)
def _empty_pool():
    world.clear_pool()
    yield
    world.clear_pool()


def _connected(cid: int) -> bool:
    return p.getConnectionInfo(physicsClientId=cid)["isConnected"] == 1


def test_a_closed_envs_world_serves_the_next_env_of_its_terrain_only():
    small = flat_terrain(size_m=20.0)
    env = Xt28Env(lesson=1, terrain=small)
    cid, bodies = env.cid, p.getNumBodies(physicsClientId=env.cid)
    env.reset(seed=0)
    box = p.createMultiBody(1.0, p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.5] * 3, physicsClientId=cid),
                            basePosition=[3.0, 0.0, 1.0], physicsClientId=cid)  # a body the user added
    p.createConstraint(box, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [3.0, 0.0, 1.0], physicsClientId=cid)
    env.close()
    assert _connected(cid)  # kept
    again = Xt28Env(lesson=1, terrain=flat_terrain(size_m=20.0))  # an equal terrain (another object)
    other = Xt28Env(lesson=1, terrain=flat_terrain(size_m=22.0))
    try:
        assert again.cid == cid and other.cid != cid and _connected(cid)
        # what the closed env and its user added is gone: the ground and a new vehicle, as in a new world
        assert p.getNumBodies(physicsClientId=cid) == bodies
        assert p.getNumConstraints(physicsClientId=cid) == 0
        assert np.isfinite(again.reset(seed=0)[0]).all()
    finally:
        again.close()
        other.close()


def test_as_many_worlds_are_kept_as_the_process_allows(monkeypatch):
    monkeypatch.setenv(world.POOL_EVICTION_ENV, "on-miss")  # (the default; the suite's conftest keeps the oldest)
    envs = [Xt28Env(lesson=1, terrain=flat_terrain(size_m=20.0 + k)) for k in range(3)]
    cids = [e.cid for e in envs]
    monkeypatch.setenv(world.POOL_WORLDS_ENV, "2")
    for e in envs:
        e.close()
    assert [_connected(c) for c in cids] == [False, True, True]  # the oldest disconnected
    monkeypatch.setenv(world.POOL_WORLDS_ENV, "0")
    env = Xt28Env(lesson=1, terrain=flat_terrain(size_m=40.0))
    # a world of another terrain: the kept ones disconnected before it was built (no more worlds than were open)
    assert not any(_connected(c) for c in cids if c != env.cid)  # (PyBullet hands freed client ids out again)
    cid = env.cid
    env.close()
    assert not _connected(cid)  # none kept: disconnected at once
    monkeypatch.setenv(world.POOL_WORLDS_ENV, "many")
    with pytest.raises(ConfigError, match="XT28_POOL_WORLDS must be a whole number of worlds >= 0, got 'many'"):
        world.pool_size()


def test_kept_worlds_of_other_terrains_stay_until_the_oldest_must_go_when_asked(monkeypatch):
    monkeypatch.setenv(world.POOL_EVICTION_ENV, "oldest")
    monkeypatch.setenv(world.POOL_WORLDS_ENV, "2")
    first = Xt28Env(lesson=1, terrain=flat_terrain(size_m=20.0))
    cid = first.cid
    first.close()
    for k in (1, 2):  # another terrain each: the first one's world is kept until a third is closed
        other = Xt28Env(lesson=1, terrain=flat_terrain(size_m=20.0 + k))
        assert other.cid != cid and _connected(cid)
        if k == 1:
            back = Xt28Env(lesson=1, terrain=flat_terrain(size_m=20.0))  # back to the first terrain: its world
            assert back.cid == cid and np.isfinite(back.reset(seed=0)[0]).all()
            back.close()
        other.close()
    assert not _connected(cid)  # kept: the two later terrains' worlds; the first one's was the oldest
    monkeypatch.setenv(world.POOL_EVICTION_ENV, "lru")
    with pytest.raises(ConfigError, match="XT28_POOL_EVICTION must be one of on-miss, oldest, got 'lru'"):
        Xt28Env(lesson=1, terrain=flat_terrain(size_m=20.0))


def test_a_closed_env_cannot_touch_the_env_that_took_its_world():
    terrain = flat_terrain(size_m=30.0)
    closed = Xt28Env(lesson=1, terrain=terrain)
    closed.reset(seed=0)
    closed.close()
    env = Xt28Env(lesson=1, terrain=terrain)
    try:
        env.reset(seed=0)
        before = p.getBasePositionAndOrientation(env.vehicle.body, physicsClientId=env.cid)[0]
        drive = np.zeros(14)
        drive[8:] = 1.0
        with pytest.raises(p.error):  # (as on a disconnected client, before worlds were kept)
            closed.drive(drive)
        with pytest.raises(p.error):
            closed.reset(seed=1)
        assert p.getBasePositionAndOrientation(env.vehicle.body, physicsClientId=env.cid)[0] == before
    finally:
        env.close()


def test_a_kept_world_disconnected_behind_the_pools_back_is_not_reused():
    env = Xt28Env(lesson=1, terrain=flat_terrain(size_m=20.0))
    cid = env.cid
    env.close()
    p.disconnect(cid)  # (its id goes to the next client that connects)
    stranger = p.connect(p.DIRECT)
    try:
        again = Xt28Env(lesson=1, terrain=flat_terrain(size_m=20.0))
        try:
            assert again.cid != stranger and np.isfinite(again.reset(seed=0)[0]).all()
            assert p.getNumBodies(physicsClientId=stranger) == 0  # nothing of the env's went into the stranger
        finally:
            again.close()
    finally:
        p.disconnect(stranger)


def test_bad_pool_size_and_terrain_seed_are_refused_when_the_env_is_made(monkeypatch):
    monkeypatch.setenv(world.POOL_WORLDS_ENV, "-1")
    with pytest.raises(ConfigError, match="XT28_POOL_WORLDS must be a whole number of worlds >= 0, got '-1'"):
        Xt28Env(lesson=1, terrain=flat_terrain(size_m=20.0))
    monkeypatch.delenv(world.POOL_WORLDS_ENV)
    with pytest.raises(ConfigError, match=r"terrain_seed must be a whole number >= 0 or None, got 1.5"):
        Xt28Env(lesson=1, terrain_seed=1.5)
