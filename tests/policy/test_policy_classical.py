"""The classical controller's steering: the rear articulation follows the front one kinematically.

Two articulation joints swung together at the same rate cannot keep three axles rolling: the middle
frame has to slide sideways (its wheels at the friction limit, their spin free to run away).  These tests
check the no-slide rate law and drive the simulator to see the slide go away, on lesson-1 ground, in the
first seconds of an episode, where the controller swings the articulation towards the target.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from xt28_policy.classical import ClassicalConfig, ClassicalController, rear_follow_rate
from xt28_sim import constants
from xt28_sim.env import Xt28Env

MIDDLE = [2, 3]  # middle_left, middle_right in WHEEL_POSITIONS order


def test_in_a_steady_turn_the_rear_joint_stays_where_it_is():
    for g in (-0.5, -0.1, 0.0, 0.2, 0.5):
        assert rear_follow_rate(g, 0.0, g, 0.7) == pytest.approx(0.0, abs=1e-12)


def test_at_a_standstill_the_rear_joint_counter_swings():
    # the front frame turns about its axle, the middle about its own: the rear must swing the other way
    assert rear_follow_rate(0.0, 0.3, 0.0, 0.0) == pytest.approx(-0.3)


def test_driving_forward_the_rear_joint_settles_on_the_front_angle():
    b, v, front = 1.7, 0.5, math.radians(20)
    rear, dt = 0.0, 0.01
    for _ in range(int(4 * b / v / dt)):  # four times b of travel
        rear += rear_follow_rate(front, 0.0, rear, v, b) * dt
    assert rear == pytest.approx(front, abs=math.radians(0.5))


def _launch(rear_follow: bool, steps: int = 48) -> dict:
    """The classical controller's first ``steps`` control steps on lesson-1 ground (seed 0: the target
    lies to the side, so it swings the articulation towards its limit)."""
    env = Xt28Env(lesson=1, max_steps=400, terrain_seed=0)
    ctrl = ClassicalController(replace(ClassicalConfig(), rear_follow=rear_follow))
    try:
        obs, _ = env.reset(seed=0)
        art, slip, alpha, load, r_par = [], [], [], [], []
        for _ in range(steps):
            obs, _, terminated, truncated, info = env.step(ctrl(obs))
            snap = env.snapshot
            art.append(snap.articulation.copy())
            slip.append(snap.slip.copy())
            alpha.append(snap.slip_angle.copy())
            load.append(snap.wheel_load.copy())
            r_par.append(info["reward_terms"]["r_slip_par"])
            assert not (terminated or truncated)
        return {k: np.asarray(v) for k, v in dict(art=art, slip=slip, alpha=alpha, load=load, r_par=r_par).items()}
    finally:
        env.close()


@pytest.fixture(scope="module")
def launches() -> dict:
    return {follow: _launch(follow) for follow in (True, False)}


def test_with_the_rear_following_the_middle_wheels_roll_while_it_steers(launches):
    run = launches[True]
    front, rear = np.abs(run["art"][-1])
    assert front > math.radians(25) and rear > math.radians(10)  # it steered hard, the rear lagging by ~b
    assert np.all(run["load"][:, MIDDLE] > 0.05)  # in contact throughout
    assert np.abs(run["slip"][:, MIDDLE]).mean() < 0.03
    assert np.degrees(np.abs(run["alpha"][:, MIDDLE])).max() < 10.0
    assert run["r_par"].mean() > 0.95


def test_both_joints_swung_together_drag_the_middle_axle_sideways(launches):
    """The physics the rear-follow law exists for: the same launch with both joints driven alike."""
    run = launches[False]
    assert np.abs(run["art"][-1]).min() > math.radians(25)
    assert np.all(run["load"][:, MIDDLE] > 0.05)  # loaded, yet sliding
    assert np.degrees(np.abs(run["alpha"][:, MIDDLE])).max() > 25.0
    assert np.abs(run["slip"][:, MIDDLE]).max() > 0.5  # the wheel spins free at the friction limit
    assert run["r_par"].mean() < launches[True]["r_par"].mean() - 0.2


def test_a_shorter_look_ahead_on_the_last_metres_settles_on_the_target_line():
    """Three episodes of lesson 4's evaluation terrain that pass their target 0.32-0.51 m to the side with the
    3 m look-ahead reach it with 2 m on the last 4 m (``approach_lookahead_m``, the default)."""
    from xt28_policy.envs import eval_terrain_seed, make_env
    from xt28_sim.episode import PASSED_TARGET, TARGET_REACHED

    env = make_env(4, eval_terrain_seed(4), eval_patch=True)
    try:
        ends = {}
        for approach in (0.0, 2.0):
            controller = ClassicalController(ClassicalConfig(approach_lookahead_m=approach))
            for seed in (2, 3, 6):
                obs, _ = env.reset(seed=seed)
                done = False
                while not done:
                    obs, _, terminated, truncated, info = env.step(controller(obs))
                    done = terminated or truncated
                ends[approach, seed] = info["reason"]
    finally:
        env.close()
    assert [ends[0.0, s] for s in (2, 3, 6)] == [PASSED_TARGET] * 3
    assert [ends[2.0, s] for s in (2, 3, 6)] == [TARGET_REACHED] * 3


def _boulder_heightmap01(cells: np.ndarray) -> np.ndarray:
    """A height map, scaled as observed, that is level but for a 1.5 m boulder on ``cells``."""
    from xt28_msgs_py import observation

    heights = np.where(cells, 1.5, 0.0)
    return (heights + observation.HEIGHTMAP_RANGE_M) / (2 * observation.HEIGHTMAP_RANGE_M)


def test_at_the_nose_an_obstacle_every_arc_meets_steers_where_it_was_going():
    """A boulder just ahead of the nose meets every candidate arc at once: no arc is clear and none runs
    longer, so the controller keeps the curvature it wanted instead of the first candidate (the tightest right
    turn: circles among boulders)."""
    from xt28_policy import classical

    at_nose = (np.abs(classical._HM_X - 2.75) < 0.3) & (np.abs(classical._HM_Y) < 0.3)
    heightmap01 = _boulder_heightmap01(at_nose)
    controller = ClassicalController()
    assert classical.obstacle_cells(heightmap01, controller.config)[at_nose].all()
    for wanted in (-0.1, 0.0, 0.05, 0.12):
        curvature, blocked = controller.steer(wanted, heightmap01, distance_m=15.0)
        nearest = controller._kappas[np.argmin(np.abs(controller._kappas - wanted))]
        assert blocked
        assert curvature == pytest.approx(nearest)


def test_a_boulder_beside_the_cabin_is_not_in_the_way():
    """The corridors start at the nose: a boulder beside the cabin, which no steering can avoid any more, does
    not block the arcs ahead (it used to block every one of them, and the vehicle slowed to the blocked speed
    beside every boulder it passed)."""
    from xt28_policy import classical

    beside = (np.abs(classical._HM_X) < 0.6) & (np.abs(classical._HM_Y - 1.25) < 0.3)
    heightmap01 = _boulder_heightmap01(beside)
    controller = ClassicalController()
    assert classical.obstacle_cells(heightmap01, controller.config)[beside].all()
    nose_m = constants.FRAME_BOX_M["front"][1] - constants.REFERENCE_X_M
    assert controller.config.avoid_range_m[0] == pytest.approx(nose_m)
    for wanted in (-0.1, 0.0, 0.05, 0.12):
        assert controller.steer(wanted, heightmap01, distance_m=15.0) == (wanted, False)


def test_among_boulders_passing_them_costs_no_time():
    """Episode 34 of the boulders experiment threads between boulders for most of its way.  Slowed to 0.3 m/s
    whenever no arc was clear, with the corridors checked from the reference point (a boulder beside the cabin
    then blocked them all), the controller ran out of time short of the target; checked from the nose, at its
    cruise speed, it reaches the target."""
    from xt28_policy.experiments import common, obstacles
    from xt28_sim.episode import TARGET_REACHED, TIME_LIMIT

    spec, episodes = obstacles.episodes("boulders", f"boulders:{obstacles.BOULDER_TERRAIN_SEED}")
    episode = episodes[34]
    env = common.make_env(spec)
    try:
        before = ClassicalController(ClassicalConfig(blocked_speed_mps=0.3, avoid_range_m=(0.0, 7.25)))
        now = common.rollout(env, ClassicalController(), episode)
        then = common.rollout(env, before, episode)
    finally:
        env.close()
    assert (now.reason, then.reason) == (TARGET_REACHED, TIME_LIMIT)
    assert now.steps < 0.85 * spec.max_steps
