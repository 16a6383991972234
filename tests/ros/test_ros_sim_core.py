"""xt28_sim.sim_core without ROS: equivalence with Xt28Env.step, command validation, watchdog, time."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from xt28_msgs_py.layout import SIM_STATUS_COUNTERS
from xt28_sim.env import Xt28Env
from xt28_sim.errors import ConfigError
from xt28_sim.sim_core import (
    ACCEPTED,
    CLAMPED,
    CONTROL_PERIOD_NS,
    REJECT_LENGTH,
    REJECT_NONFINITE,
    CommandCounters,
    SimConfig,
)

DRIVE = np.r_[0.1, 0.1, np.zeros(6), np.full(6, 0.6)]


def test_core_steps_exactly_like_the_environment(fresh_core):
    """Same seed, start, target and actions: SimCore and Xt28Env.step give the same states, bit for bit."""
    cfg = fresh_core.config
    env = Xt28Env(lesson=cfg.lesson, start=cfg.start, target=cfg.target, terrain_seed=cfg.terrain_seed)
    try:
        env.reset(seed=cfg.seed)
        fresh_core.reset()
        rng = np.random.default_rng(3)
        for _ in range(30):
            a = rng.uniform(-1, 1, 14).astype(np.float32)
            env.step(a)
            assert fresh_core.submit(a) == ACCEPTED
            s, _ = fresh_core.advance()
        np.testing.assert_array_equal(s.position, env.snapshot.ref_xyz)
        np.testing.assert_array_equal(s.q, env.vehicle.q)
        np.testing.assert_array_equal(s.heightmap_m, env.snapshot.heightmap_m)
    finally:
        env.close()


def test_invalid_commands_are_rejected_counted_and_not_applied(fresh_core):
    core = fresh_core
    assert core.submit(DRIVE, stamp_ns=core.state.stamp_ns) == ACCEPTED
    assert core.submit(np.r_[DRIVE[:13], np.nan]) == REJECT_NONFINITE
    assert core.submit(DRIVE[:10]) == REJECT_LENGTH
    assert core.submit(np.r_[DRIVE[:13], np.inf]) == REJECT_NONFINITE
    held, answers = core.held_command  # the last valid command is still the one held
    np.testing.assert_array_equal(held, DRIVE)
    assert answers == core.state.stamp_ns
    assert core.submit(np.r_[DRIVE[:13], 3.0]) == CLAMPED
    held, answers = core.held_command
    assert held[13] == 1.0 and answers is None
    held[:] = 0.0  # a copy: the core's command is not changed through it
    assert core.held_command[0][13] == 1.0
    c = core.counters
    assert (c.accepted, c.clamped, c.rejected_non_finite, c.rejected_length, c.rejected) == (2, 1, 2, 1, 3)


def test_the_status_names_every_counter_of_the_core():
    """sim/status reports, and a recording's reader finds, exactly the core's counters (one list of names)."""
    assert SIM_STATUS_COUNTERS == tuple(f.name for f in dataclasses.fields(CommandCounters))


def test_watchdog_brakes_after_a_quarter_second_without_valid_commands(fresh_core):
    core = fresh_core
    for _ in range(24):  # 2 s of driving
        core.submit(DRIVE)
        core.advance()
    assert core.state.speed > 0.2 and not core.state.braked
    last = core.last_command_ns
    events = []
    while not core.watchdog_active:
        core.submit(np.full(14, np.nan))  # invalid: does not feed the watchdog
        events.append(core.advance()[1])
    assert (core.watchdog_tripped_ns - last) * 1e-9 == pytest.approx(0.25, abs=1e-6)  # 3 periods, exactly
    assert events[-1] == "watchdog_tripped" and events.count("watchdog_tripped") == 1
    assert core.state.braked and core.counters.watchdog_trips == 1
    for _ in range(24):
        core.advance()
    assert core.state.speed < 0.05
    core.submit(DRIVE)
    assert core.advance()[1] == "watchdog_released" and not core.state.braked


def test_time_runs_forward_across_resets(fresh_core):
    t0 = fresh_core.time_ns
    fresh_core.submit(DRIVE)
    assert fresh_core.advance()[0].stamp_ns == t0 + CONTROL_PERIOD_NS
    assert fresh_core.reset().stamp_ns == t0 + 2 * CONTROL_PERIOD_NS
    assert fresh_core.steps == 0 and fresh_core.time_ns % CONTROL_PERIOD_NS == 0


def test_state_is_consistent(fresh_core):
    s = fresh_core.state
    assert s.q.shape == s.qd.shape == s.tau.shape == (14,)
    assert s.heightmap_m.shape == (30, 20)
    assert np.linalg.norm(s.quaternion) == pytest.approx(1.0)
    # right after a reset the specific force is gravity, up in the (nearly level) body frame
    assert s.linear_acceleration[2] == pytest.approx(9.81, abs=0.5)
    assert math.isclose(sum(s.wheel_load), 1.0, rel_tol=0.05)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [("mode", "fast", "mode must be one of"), ("lesson", 7, "lesson must be"),
     ("watchdog_timeout_s", 0.0, "watchdog_timeout_s"), ("start_x", math.nan, "start_x must be finite")],
)
def test_config_is_validated(field, value, match):
    with pytest.raises(ConfigError, match=match):
        SimConfig(**{field: value})


def test_terrain_spec_by_name_path_or_lesson(tmp_path):
    from xt28_sim.dem import Dem, save_dem
    from xt28_sim.errors import Xt28SimError
    from xt28_sim.sim_core import load_terrain_spec

    assert load_terrain_spec("") is None  # the lesson's procedural terrain
    route = load_terrain_spec("forest_route")
    assert route.name == "forest_route" and route.resolution_m == pytest.approx(0.1)
    path = save_dem(tmp_path / "tiny.npz", Dem(np.zeros((50, 40)), 0.5, (0.0, 0.0)))
    assert load_terrain_spec(str(path)).shape == (50, 40)
    with pytest.raises(Xt28SimError, match="neither a shipped terrain"):
        load_terrain_spec("no_such_terrain")


def test_watchdog_trips_at_the_physics_step_inside_a_period(fresh_core):
    """A command received one 60 Hz step into a period (realtime): the trip comes 0.25 s later, mid-period."""
    from xt28_sim.sim_core import PHYSICS_PERIOD_NS

    core = fresh_core
    core.submit(DRIVE, received_ns=core.time_ns + PHYSICS_PERIOD_NS)
    last = core.last_command_ns
    while not core.watchdog_active:
        core.advance()
    assert abs(core.watchdog_tripped_ns - (last + 250_000_000)) <= PHYSICS_PERIOD_NS // 2
    assert core.watchdog_tripped_ns % CONTROL_PERIOD_NS != 0 and core.state.braked
