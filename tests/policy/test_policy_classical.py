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


def test_beside_an_obstacle_every_arc_meets_steers_where_it_was_going():
    """A boulder beside the vehicle meets every candidate arc at once (its corridor covers the vehicle's own
    cells): no arc is clear and none runs longer, so the controller keeps the curvature it wanted, at the
    blocked speed, instead of the first candidate (the tightest right turn: circles among boulders)."""
    from xt28_policy import classical
    from xt28_sim import sensors

    heights = np.zeros(sensors.HEIGHTMAP_SHAPE)
    beside = (np.abs(classical._HM_X) < 0.6) & (np.abs(classical._HM_Y - 1.25) < 0.3)
    heights[beside] = 1.5  # a 1.5 m boulder 1 m to the left of the reference point
    heightmap01 = (heights + sensors.HEIGHTMAP_RANGE_M) / (2 * sensors.HEIGHTMAP_RANGE_M)
    controller = ClassicalController()
    assert classical.obstacle_cells(heightmap01, controller.config)[beside].all()
    for wanted in (-0.1, 0.0, 0.05, 0.12):
        curvature, blocked = controller.steer(wanted, heightmap01, distance_m=15.0)
        nearest = controller._kappas[np.argmin(np.abs(controller._kappas - wanted))]
        assert blocked
        assert curvature == pytest.approx(nearest)
