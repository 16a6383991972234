"""Wheel-ground contact while driving: compliant suspension, loads, 3-D contact slip, episode starts.

A model is believed when its physical quantities are right while it drives on rough ground, not only
at rest: these tests drive the environment (a plain straight-line speed controller, no learning) on
lesson-1 Perlin ground, on an 18 deg plane and with 10 t on the bunk, and check the loads and slip that
the reward is made of.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from sim_helpers import MID_PISTON, roll_pitch_yaw

from xt28_msgs_py import pistons
from xt28_sim import constants, suspension
from xt28_sim import vehicle as vehicle_module
from xt28_sim.env import Xt28Env
from xt28_sim.episode import CHASSIS_CONTACT, PASSED_TARGET, ROLL_LIMIT, TARGET_REACHED, TIME_LIMIT, Pose2D
from xt28_sim.errors import ConfigError
from xt28_sim.terrain import flat_terrain, plane_terrain
from xt28_sim.vehicle import suspension_step_margin

SPEED_MPS = 0.5


def _straight_action(env: Xt28Env) -> np.ndarray:
    """The action of :func:`_drive`'s controller for the env's latest snapshot."""
    snap = env.snapshot
    observed = pistons.piston_action(snap.piston_length)
    hold = observed + 0.1 * (0.0 - observed)
    torque = float(np.clip(2.0 * (SPEED_MPS - snap.body_velocity[0]), -0.3, 0.3))
    # on a slope, hold the grade: m g sin(pitch) R / 6 per wheel
    torque += (
        -math.sin(snap.pitch) * constants.TOTAL_MASS_KG * constants.GRAVITY_MPS2 * constants.WHEEL_RADIUS_M / 6 / 20e3
    )
    share = snap.wheel_load / max(snap.wheel_load.mean(), 1e-9)
    action = np.zeros(constants.N_ACTIONS, dtype=np.float32)
    action[constants.ACTION_SUSPENSION] = hold
    action[constants.ACTION_WHEELS] = np.clip(torque * share, -1.0, 1.0)
    return action


def _drive(env: Xt28Env, steps: int, seed: int = 0, options: dict | None = None) -> dict:
    """Drive straight at 0.5 m/s and collect the per-step wheel loads, slip, speed and reward terms.

    Wheels: P control on the forward speed plus the grade's hold torque, shared by load.  Suspension: each
    piston is commanded to where the ground has pushed it (its observed length), pulled gently to mid
    stroke, as the classical controller's suspension does: the pistons yield to the terrain.  (Held at
    fixed lengths instead, the stiff cylinders lift wheels off Perlin ground 10 % of the time: six
    position-held wheels under one chassis, softened only by the gas springs.)"""
    obs, _ = env.reset(seed=seed, options=options)
    out = {"load": [], "slip": [], "speed": [], "r_forces": [], "r_slip_par": [], "ends": None}
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(_straight_action(env))
        out["load"].append(env.snapshot.wheel_load)
        out["slip"].append(env.snapshot.slip)
        out["speed"].append(env.snapshot.speed)
        out["r_forces"].append(info["reward_terms"]["r_forces"])
        out["r_slip_par"].append(info["reward_terms"]["r_slip_par"])
        if terminated or truncated:
            out["ends"] = info["reason"]
            break
    return {k: (np.asarray(v) if k != "ends" else v) for k, v in out.items()}


@pytest.fixture(scope="module")
def perlin_run():
    env = Xt28Env(lesson=1, max_steps=400)
    try:
        yield _drive(env, 240, seed=1), env.vehicle.static_loads.copy()
    finally:
        env.close()


def test_the_explicit_suspension_law_is_stable_at_60_hz():
    assert suspension_step_margin(constants.RATES.physics_dt_s) > 0.5
    assert suspension_step_margin(1.0 / 20.0) < 0.0  # (at 20 Hz the same law would not be)


def test_static_loads_balance_the_weight_and_the_pitch_moment():
    for load in (0.0, constants.MAX_BUNK_LOAD_KG):
        n = suspension.static_wheel_loads(load)
        x = np.array([constants.AXLE_X_M[constants.WHEEL_FRAME[w]] for w in constants.WHEEL_POSITIONS])
        weight = (constants.TOTAL_MASS_KG + load) * constants.GRAVITY_MPS2
        assert n.sum() == pytest.approx(weight)
        assert float(n @ x) == pytest.approx(weight * suspension.centre_of_mass_x(load))
        assert np.all(n > 0)
    # the unloaded split the vehicle measured at rest before the suspension had springs (docs/specification.md §2)
    frac = suspension.static_wheel_loads() / (constants.TOTAL_MASS_KG * constants.GRAVITY_MPS2)
    assert frac[[0, 2, 4]] == pytest.approx([0.214, 0.168, 0.117], abs=0.004)


def test_at_rest_on_level_ground_every_wheel_carries_its_static_load_steadily():
    env = Xt28Env(lesson=1, terrain=flat_terrain(size_m=50.0), max_steps=200)
    try:
        env.reset(seed=0, options={"start": Pose2D(0, 0, 0), "target": Pose2D(20, 0, 0)})
        hold = np.zeros(constants.N_ACTIONS, dtype=np.float32)
        hold[constants.ACTION_SUSPENSION] = pistons.piston_action(env.vehicle.servo_reference)
        loads = []
        for _ in range(60):
            env.step(hold)
            loads.append(env.snapshot.wheel_load)
        loads = np.asarray(loads)
        # the brake release at the start lets the trailing arms swing to where free wheels put them: a small
        # heave (up to 2.5 % of the weight in the sum) that has died out after the first second
        assert np.all(np.abs(loads.sum(axis=1) - 1.0) < 0.03)
        assert np.all(np.abs(loads[12:].sum(axis=1) - 1.0) < 0.01)  # every control step from then on
        assert loads[12:].std(axis=0).max() < 0.005
        assert loads.min() > 0.05  # no wheel hangs
    finally:
        env.close()


def test_driving_on_perlin_ground_every_wheel_stays_on_the_ground(perlin_run):
    run, static = perlin_run
    loads = run["load"]
    assert len(loads) > 200
    assert np.mean(loads == 0.0) <= 0.01  # (was 23 % with position-held arms under a rigid chassis)
    assert np.mean(run["r_forces"]) >= 0.85
    assert loads.max(axis=0).max() < 2.5 * static.max()


def test_driving_on_perlin_ground_wheels_in_contact_hardly_slip(perlin_run):
    run, _ = perlin_run
    moving = run["speed"] > 0.2
    slip = np.abs(run["slip"][moving])
    assert np.mean(slip) < 0.02  # straight driving: no articulation scrub
    assert np.mean(run["r_slip_par"]) > 0.9


def test_driving_up_an_18_degree_plane_reads_no_slip():
    """Slip along the slope (axle x contact normal): the horizontal reading gave -5.6 % at every wheel."""
    env = Xt28Env(lesson=1, terrain=plane_terrain(18.0, 0.0, size_m=60.0), max_steps=400)
    try:
        run = _drive(env, 200, options={"start": Pose2D(-8, 0, 0), "target": Pose2D(15, 0, 0)})
        moving = run["speed"] > 0.2
        assert moving.sum() > 100
        assert np.mean(np.abs(run["slip"][moving])) < 0.01
    finally:
        env.close()


def test_the_solver_contact_cut_off_changes_nothing_the_sensors_read_on_perlin_ground(monkeypatch):
    """The solver takes only the contact points within 1 cm (vehicle.SOLVER_CONTACT_DISTANCE_M); handing it
    every point PyBullet keeps (its default: four per wheel, most of them speculative, ~1.4x the physics'
    cost) drives the same on Perlin ground: the same loads step by step, the same slip and load spread."""

    def run() -> dict:
        env = Xt28Env(lesson=1, max_steps=400)
        try:
            return _drive(env, 150, seed=1)
        finally:
            env.close()

    cut = run()
    monkeypatch.setattr(vehicle_module, "SOLVER_CONTACT_DISTANCE_M", 1e30)  # (read when a vehicle is made)
    every = run()
    assert cut["ends"] == every["ends"] and len(cut["load"]) == len(every["load"]) == 150
    # (measured: loads within 0.005 of the weight at every step; mean |slip| 0.195 % against 0.181 %)
    assert np.max(np.abs(cut["load"] - every["load"])) < 0.01  # per wheel and step, of the weight
    assert abs(np.mean(np.abs(cut["slip"])) - np.mean(np.abs(every["slip"]))) < 0.0005
    assert abs(np.mean(cut["r_forces"]) - np.mean(every["r_forces"])) < 0.001
    assert abs(np.mean(cut["r_slip_par"]) - np.mean(every["r_slip_par"])) < 0.001
    assert np.mean(cut["load"] == 0.0) == np.mean(every["load"] == 0.0)


def test_with_10_t_on_the_bunk_no_wheel_hangs_or_carries_twice_its_static_load():
    env = Xt28Env(lesson=1, load_kg=constants.MAX_BUNK_LOAD_KG, max_steps=400)
    try:
        run = _drive(env, 200, seed=2)
        static = env.vehicle.static_loads
        assert np.mean(run["load"] == 0.0) <= 0.02
        assert np.max(run["load"] / static) < 2.0
        assert run["ends"] in (None, TIME_LIMIT, TARGET_REACHED, PASSED_TARGET)
    finally:
        env.close()


def _level_across(incline_deg: float, load_kg: float, gain: float, seconds: float = 12.0):
    """Start across a plane rising to the left (the env's start: dropped, warm-up, settled), then level it
    with an integrator of roll on a left/right piston offset; returns the vehicle's wheel readings, roll."""
    terrain = plane_terrain(incline_deg, uphill_heading_rad=math.pi / 2, size_m=50.0)
    env = Xt28Env(lesson=1, terrain=terrain, load_kg=load_kg, friction=1.0)
    try:
        env.reset(seed=0, options={"start": Pose2D(0, 0, 0), "target": Pose2D(20, 0, 0)})
        v = env.vehicle
        left = np.array([1.0 if w.endswith("left") else -1.0 for w in constants.WHEEL_POSITIONS])
        offset = float(np.mean((MID_PISTON - v.servo_reference) * left))
        for _ in range(int(seconds * constants.RATES.control_hz)):
            roll = roll_pitch_yaw(v)[0]
            offset = float(
                np.clip(offset + gain * roll, -0.5 * pistons.PISTON_STROKE_M, 0.5 * pistons.PISTON_STROKE_M)
            )
            v.set_targets(np.zeros(2), MID_PISTON - offset * left, np.zeros(constants.N_WHEELS))
            v.step()
        assert np.all(v.piston_lengths > pistons.PISTON_MIN_M - 0.01) and np.all(
            v.piston_lengths < pistons.PISTON_MAX_M + 0.01
        )
        return v.take_wheel_readings(), math.degrees(roll_pitch_yaw(v)[0])
    finally:
        env.close()


def test_across_a_27_degree_slope_the_suspension_levels_it_clear_of_the_ground():
    """The levelling limit is 27.5 deg: the springs carry the downhill side's extra load and the
    chassis levels without touching the ground or lifting a wheel."""
    wheels, roll = _level_across(27.0, 0.0, gain=0.2)
    assert abs(roll) < 2.0 and not wheels.chassis_contact and wheels.load_n.min() > 0.0


def test_with_10_t_on_the_bunk_across_a_15_degree_slope_it_levels_and_holds():
    """(The loaded machine's roll mode is slower: a levelling gain of 0.2 m/rad per step, right unloaded,
    made it oscillate +-5 deg; 0.1 converges.  With the pistons fully extended downhill the loaded
    machine's centre of mass is ~2.1 m high on a 2.2 m track: it tips near 24 deg.)"""
    wheels, roll = _level_across(15.0, constants.MAX_BUNK_LOAD_KG, gain=0.1)
    assert abs(roll) < 2.0 and not wheels.chassis_contact and wheels.load_n.min() > 0.0


def test_a_seed_gives_the_same_episode_in_a_fresh_env_after_other_episodes_and_in_a_kept_world():
    def episode(env: Xt28Env, seed: int) -> np.ndarray:
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        out = [obs]
        for _ in range(40):
            obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, constants.N_ACTIONS).astype(np.float32))
            out.append(obs)
            if terminated or truncated:
                break
        return np.asarray(out)

    fresh = Xt28Env(lesson=2)
    used = Xt28Env(lesson=2)
    try:
        first = episode(fresh, 7)
        assert np.array_equal(episode(fresh, 7), first)  # the same seed again, straight after itself
        episode(used, 1)
        episode(used, 2)
        assert np.array_equal(episode(used, 7), first)  # and after other episodes
        used_world = used.cid
        used.close()  # its world kept for the next env of this terrain (xt28_sim.world.open_world)
        kept = Xt28Env(lesson=2)
        try:
            assert kept.cid == used_world
            assert np.array_equal(episode(kept, 7), first)  # and in a kept world after its env was closed
        finally:
            kept.close()
    finally:
        fresh.close()
        used.close()


def test_a_start_past_a_limit_after_settling_is_sampled_again(monkeypatch):
    env = Xt28Env(lesson=1, terrain=flat_terrain(size_m=50.0))
    try:
        calls = []
        real = Xt28Env._start_problem

        def fails_twice(snap):
            calls.append(snap.ref_xyz[:2].copy())
            return CHASSIS_CONTACT if len(calls) <= 2 else real(snap)

        monkeypatch.setattr(env, "_start_problem", fails_twice)
        _, info = env.reset(seed=3)
        assert info["start_attempts"] == 3 and info["start_problem"] is None
        assert not np.allclose(calls[0], calls[2])  # a new start, not the same one again
        # a start the caller gives is kept, and the reset says what is wrong with it
        calls.clear()
        _, info = env.reset(seed=3, options={"start": Pose2D(0, 0, 0)})
        assert info["start_attempts"] == 1 and info["start_problem"] == CHASSIS_CONTACT
        # a terrain where no start can settle is refused with the reason
        monkeypatch.setattr(env, "_start_problem", lambda snap: ROLL_LIMIT)
        with pytest.raises(ConfigError, match="roll_limit"):
            env.reset(seed=4)
    finally:
        env.close()
