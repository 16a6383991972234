"""Xt28Env: the Gymnasium contract, determinism, episode ends, sensors and input checks."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import xt28_sim  # noqa: F401  (registers Xt28-v0)
from xt28_msgs_py import observation
from xt28_sim import constants, episode
from xt28_sim import reward as rewards
from xt28_sim.env import Xt28Env
from xt28_sim.errors import ActionError, ConfigError, StateError, TerrainError, Xt28SimError
from xt28_sim.terrain import Boulder, Terrain, flat_terrain, plane_terrain

FLAT = flat_terrain(size_m=50.0)
DRIVE = np.zeros(14, dtype=np.float32)
DRIVE[constants.ACTION_WHEELS] = 0.5


def _make_env(**overrides) -> Xt28Env:
    kwargs = dict(lesson=1, terrain=FLAT, start=episode.Pose2D(0.0, 0.0, 0.0), target=episode.Pose2D(20.0, 0.0, 0.0))
    kwargs.update(overrides)
    return Xt28Env(**kwargs)


@pytest.fixture(scope="module")
def flat_env():
    """One env of :func:`_make_env`'s defaults for the module's tests that take it as it is: each resets it first
    (the vehicle is rebuilt at every reset, so a seed gives the same episode whatever a test before did to it)."""
    env = _make_env()
    yield env
    env.close()


def _run_until_end(env: Xt28Env, action: np.ndarray, limit: int = 400) -> dict:
    for _ in range(limit):
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info
    raise AssertionError("episode did not end")


def test_gymnasium_make_and_check_env():
    env = gym.make("Xt28-v0", lesson=1)
    assert env.observation_space.shape == (634,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (14,) and env.action_space.dtype == np.float32
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_same_seed_same_trajectory():
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, size=(25, 14)).astype(np.float32)
    runs = []
    for _ in range(2):
        env = Xt28Env(lesson=2)
        obs, _ = env.reset(seed=11)
        trace = [obs]
        for a in actions:
            trace.append(env.step(a)[0])
        runs.append(np.stack(trace))
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_info_reports_every_reward_term_and_the_normalised_return():
    env = _make_env(max_steps=5)
    env.reset(seed=0)
    info = _run_until_end(env, DRIVE)
    assert set(info["reward_terms"]) == set(
        ["r_tar", "r_prog", "r_head", "r_roll", "r_speed", "r_forces", "r_slip_par", "r_slip_perp", "r_energy",
         "r_side"]
    )
    assert info["reason"] == episode.TIME_LIMIT and info["episode_steps"] == 5
    assert info["normalised_return"] == pytest.approx(info["episode_return"] / info["max_return"])
    assert info["max_return"] == pytest.approx(rewards.max_return(env.d0)) == pytest.approx(20.0 * 12 / 0.95, rel=0.02)
    assert info["reward_terms"]["r_prog"] > 0  # driving towards the target
    env.close()


def test_reset_settles_the_vehicle_on_its_wheels():
    env = Xt28Env(lesson=1)
    env.reset(seed=4)
    snap = env.snapshot
    assert snap.wheel_load.sum() == pytest.approx(1.0, abs=0.05)
    assert not snap.chassis_contact and abs(snap.roll) < math.radians(5)
    assert np.hypot(*(snap.ref_xyz[:2] - env.start.xy)) < 0.5
    assert env.d0 == pytest.approx(20.0, abs=0.6)
    env.close()


def test_boulder_taller_than_the_clearance_ends_with_a_chassis_contact():
    # a narrow boulder between the wheel tracks, 1.2 m tall (clearance ~0.58 m)
    boulder = Boulder(x=9.0, y=0.0, semi_a=1.2, semi_b=0.35, height=1.2, yaw=0.0, base_z=0.0)
    env = _make_env(terrain=FLAT.with_boulders([boulder]))
    env.reset(seed=0)
    info = _run_until_end(env, DRIVE)
    assert info["reason"] == episode.CHASSIS_CONTACT
    assert env.snapshot.ref_xyz[0] > 3.0  # it got there by driving
    env.close()


def test_wheel_pressed_against_a_vertical_face_counts_sidewall_contacts(flat_env):
    heights = np.zeros_like(FLAT.heights)
    ys = FLAT.origin_xy[1] + FLAT.resolution_m * np.arange(heights.shape[0])
    heights[ys < -1.72, :] = 1.5  # a wall just touching the right wheels' flanks
    env = _make_env(terrain=Terrain(heights, FLAT.resolution_m, FLAT.origin_xy))
    env.reset(seed=0)
    counts = [env.step(DRIVE)[4]["n_sidewall"] for _ in range(12)]
    assert max(counts) >= 1
    env.close()
    # and none on open ground
    flat_env.reset(seed=0)
    assert max(flat_env.step(DRIVE)[4]["n_sidewall"] for _ in range(12)) == 0


def test_falling_through_the_terrain_is_detected(flat_env):
    flat_env.reset(seed=0)
    flat_env.vehicle.reset(np.array([0.0, 0.0, -3.0]), 0.0)  # as if it had tunnelled through the height field
    _, _, terminated, _, info = flat_env.step(np.zeros(14, dtype=np.float32))
    assert terminated and info["reason"] == episode.FELL_THROUGH


def test_target_reached_and_passed_target_end_the_episode():
    env = _make_env(target=episode.Pose2D(0.0, 0.0, 0.0))
    env.reset(seed=0)
    ref = env.snapshot.ref_xyz
    # the target at the settled reference pose: reached at once
    env.reset(seed=0, options={"target": episode.Pose2D(float(ref[0]), float(ref[1]), env.snapshot.yaw)})
    _, reward, terminated, _, info = env.step(np.zeros(14, dtype=np.float32))
    assert terminated and info["reason"] == episode.TARGET_REACHED and info["is_success"]
    assert info["reward_terms"]["r_tar"] == pytest.approx(env.k_tar)
    # a target 2 m behind, same heading: the vehicle is already beyond it
    env.reset(seed=0, options={"target": episode.Pose2D(float(ref[0]) - 2.0, float(ref[1]), 0.0)})
    _, _, terminated, _, info = env.step(np.zeros(14, dtype=np.float32))
    assert terminated and info["reason"] == episode.PASSED_TARGET
    env.close()


def test_near_the_terrain_edge_ends_as_off_terrain():
    env = _make_env(start=episode.Pose2D(21.0, 0.0, 0.0), target=episode.Pose2D(41.0, 0.0, 0.0))
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.zeros(14, dtype=np.float32))
    assert terminated and info["reason"] == episode.OFF_TERRAIN
    env.close()


def test_roll_limit_rule():
    assert episode.rolled_over(math.radians(25.5)) and not episode.rolled_over(math.radians(-24.5))


def test_local_height_map_follows_heading():
    tan10 = math.tan(math.radians(10.0))
    slope = plane_terrain(10.0, uphill_heading_rad=0.0, size_m=50.0)  # rises towards +x
    env = _make_env(terrain=slope, friction=1.0)
    env.reset(seed=0)
    hm = env.snapshot.heightmap_m
    assert hm.shape == (30, 20)
    yaw = env.snapshot.yaw
    assert hm[0].mean() == pytest.approx(7.25 * tan10 * math.cos(yaw), abs=0.05)  # front row uphill
    assert np.ptp(hm[0]) < 0.05 + 9.5 * tan10 * abs(math.sin(yaw))
    # facing +y: rows level, the left column (towards -x) lower
    env.reset(
        seed=0,
        options={"start": episode.Pose2D(0.0, 0.0, math.pi / 2), "target": episode.Pose2D(0.0, 20.0, math.pi / 2)},
    )
    hm = env.snapshot.heightmap_m
    assert hm[:, 0].mean() == pytest.approx(-4.75 * tan10, abs=0.1)
    assert np.abs(hm[:, 10:].mean(axis=0) + tan10 * (4.75 - 0.5 * np.arange(10, 20))).max() < 0.1
    obs = env._observe()
    stored = observation.split(obs)["heightmap"]
    np.testing.assert_allclose(stored, (np.clip(hm, -2.5, 2.5) + 2.5) / 5.0, atol=1e-6)
    env.close()


def test_observation_layout_is_634_values_in_documented_order(flat_env):
    assert observation.OBS_SIZE == 634 and observation.N_PROPRIOCEPTIVE == 34
    assert [f.name for f in observation.FIELDS] == ["target_xy", "target_heading", "linear_velocity", "roll_pitch",
                                          "articulation", "piston", "slip", "slip_angle", "wheel_load",
                                          "heightmap"]
    obs, _ = flat_env.reset(seed=0)
    f = observation.split(obs)
    ref = flat_env.snapshot.ref_xyz
    assert f["target_xy"][0] == pytest.approx((20.0 - ref[0]) / 20.0, abs=0.01)
    assert f["wheel_load"].sum() == pytest.approx(1.0, abs=0.05)
    assert np.all(np.abs(f["piston"]) <= 1.0 + 1e-6)


def test_a_state_that_cannot_be_observed_is_this_packages_error_naming_the_field(flat_env, monkeypatch):
    """A non-finite value of the simulated state (diverged physics) ends a step with an Xt28SimError, as every
    error of xt28_sim (the layout's own error, raised on the ground floor, is its cause)."""
    from dataclasses import replace

    flat_env.reset(seed=0)
    bad = replace(flat_env.snapshot, slip=np.full(6, np.nan))
    monkeypatch.setattr(flat_env, "snapshot", bad)
    with pytest.raises(Xt28SimError, match=r"cannot be observed: observation has non-finite values in \['slip'\]") as e:
        flat_env._observe()
    assert isinstance(e.value, StateError) and isinstance(e.value.__cause__, observation.ObservationError)


def test_target_sampling_follows_the_paper():
    rng = np.random.default_rng(0)
    phi_max = math.pi / 3
    start = episode.Pose2D(0.0, 0.0, 1.0)
    angles = np.array([episode.sample_arc_angle(rng, phi_max) for _ in range(20000)])
    assert np.all(np.abs(angles) <= phi_max)
    assert np.mean(np.abs(angles)) / phi_max == pytest.approx(0.75, abs=0.01)  # density ~ phi^2
    for _ in range(200):
        t = episode.sample_target(rng, start, phi_max)
        direction = math.atan2(t.y, t.x)
        assert math.hypot(t.x, t.y) == pytest.approx(20.0)
        assert abs(episode.wrap_angle(direction - start.heading)) <= phi_max + 1e-9
        assert abs(episode.wrap_angle(t.heading - direction)) <= phi_max / 2 + 1e-9
    s = episode.sample_start(rng)
    assert abs(s.x) <= 1 and abs(s.y) <= 1 and 0 <= s.heading < 2 * math.pi


@pytest.mark.parametrize(
    "action, match",
    [(np.zeros(13), r"shape \(14,\)"), (np.full(14, np.nan), "finite"), (np.r_[np.zeros(13), np.inf], "finite")],
)
def test_bad_actions_are_refused(flat_env, action, match):
    flat_env.reset(seed=0)
    with pytest.raises(ActionError, match=match):
        flat_env.step(action)


def test_bad_configuration_is_refused_by_name():
    with pytest.raises(ConfigError, match="friction"):
        _make_env(friction=-0.5)
    with pytest.raises(ConfigError, match="lesson"):
        Xt28Env(lesson=7)
    with pytest.raises(ConfigError, match="load_kg"):
        _make_env(load_kg=12000.0)
    with pytest.raises(TerrainError, match="2-D array"):
        Terrain(np.zeros(10))
    bad = np.zeros((20, 20))
    bad[3, 4] = np.nan
    with pytest.raises(TerrainError, match="NaN"):
        Terrain(bad)
    with pytest.raises(TerrainError, match="resolution_m"):
        Terrain(np.zeros((5, 5)), resolution_m=0.0)


def test_domain_parameters_reach_the_physics():
    env = _make_env(friction=0.3, load_kg=10000.0)
    env.reset(seed=0)
    import pybullet as p

    mu = p.getDynamicsInfo(env.vehicle.body, env.vehicle.wheel_links[0], physicsClientId=env.cid)[1]
    assert mu == pytest.approx(0.3)
    assert env.snapshot.wheel_load.sum() == pytest.approx(1.0, abs=0.05)  # normalised by the loaded weight
    env.close()


def test_domain_randomisation_draws_each_episode_and_drives_that_vehicle():
    """Friction and load drawn per episode reach the body; the wheels carry the drawn weight while driving."""
    import pybullet as p

    from xt28_sim.env import DomainRandomisation

    env = Xt28Env(lesson=1, terrain=FLAT, randomise=DomainRandomisation())
    drawn = []
    for seed in range(3):
        _, info = env.reset(seed=seed)
        mu, load = info["friction"], info["load_kg"]
        assert 0.4 <= mu <= 1.1 and 0.0 <= load <= constants.MAX_BUNK_LOAD_KG
        body, cid = env.vehicle.body, env.cid
        links = range(-1, p.getNumJoints(body, physicsClientId=cid))
        masses = [p.getDynamicsInfo(body, k, physicsClientId=cid)[0] for k in links]
        assert sum(masses) == pytest.approx(constants.TOTAL_MASS_KG + load, rel=1e-6)
        assert p.getDynamicsInfo(body, env.vehicle.wheel_links[0], physicsClientId=cid)[1] == pytest.approx(mu)
        sums = []
        for _ in range(36):  # 3 s driving straight
            _, _, terminated, truncated, _ = env.step(DRIVE)
            assert not (terminated or truncated)
            sums.append(env.snapshot.wheel_load.sum())
        assert np.mean(sums[12:]) == pytest.approx(1.0, abs=0.05)  # normalised by the drawn weight
        drawn.append((mu, load))
    assert len(set(drawn)) == 3
    again = Xt28Env(lesson=1, terrain=FLAT, randomise=DomainRandomisation())
    assert (again.reset(seed=1)[1]["friction"], again.reset(seed=1)[1]["load_kg"]) == drawn[1]
    env.close()
    again.close()
    with pytest.raises(ConfigError, match=r"DomainRandomisation\.friction"):
        DomainRandomisation(friction=(1.0, 0.5))
    with pytest.raises(ConfigError, match=r"DomainRandomisation\.load_kg"):
        DomainRandomisation(load_kg=(0.0, 2e4))


def test_set_target_starts_a_new_episode_from_where_the_vehicle_stands():
    env = _make_env()
    env.reset(seed=0)
    for _ in range(10):
        env.step(DRIVE)
    ref, yaw = env.snapshot.ref_xyz.copy(), env.snapshot.yaw
    target = episode.Pose2D(float(ref[0]) + 3.0, float(ref[1]) + 4.0, 0.5)  # 5 m away
    obs = env.set_target(target)
    assert env.d0 == pytest.approx(5.0) and env.max_return == pytest.approx(5.0 * 12 / 0.95)
    assert env.k_tar == pytest.approx(0.05 * env.max_return)
    assert (env.steps, env.episode_return) == (0, 0.0)
    np.testing.assert_allclose(env.snapshot.ref_xyz, ref)  # the vehicle was not touched
    local = observation.split(obs)["target_xy"] * 20.0
    c, s = math.cos(yaw), math.sin(yaw)
    assert local == pytest.approx([3.0 * c + 4.0 * s, -3.0 * s + 4.0 * c], abs=1e-4)
    with pytest.raises(ConfigError, match="Pose2D"):
        env.set_target((1.0, 2.0, 0.0))
    env.close()
