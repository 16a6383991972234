"""The parts of the experiment suite: statistics, seeds, terrains, the route's target switch, figures, the baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest

from xt28_msgs_py import observation
from xt28_policy.classical import ClassicalController, obstacle_cells
from xt28_policy.experiments import common, figures, slopes
from xt28_policy.experiments.common import EpisodeResult, ExperimentError
from xt28_sim import sensors
from xt28_sim.episode import Pose2D

START, TARGET = Pose2D(0.0, 0.0, 0.0), Pose2D(20.0, 0.0, 0.0)


def _make_result(**overrides) -> EpisodeResult:
    n = 5
    fields = dict(case="c", index=0, seed=1, start=START, target=TARGET, reason="target_reached",
                  normalised_return=0.5, episode_return=100.0, max_return=200.0, steps=n, roll_deg_mean=1.0,
                  roll_deg_max=2.0, speed_max_mps=0.7, slip_max=np.zeros(6), slip_mean=np.zeros(6),
                  xy=np.column_stack([np.linspace(0, 20, n + 1), np.zeros(n + 1)]),
                  cum_norm=np.linspace(0, 0.5, n + 1), value=None, terms=np.zeros((n, 3)))
    fields.update(overrides)
    return EpisodeResult(**fields)


def test_success_and_statistics_from_reasons():
    rs = [_make_result(reason="target_reached", normalised_return=0.6),
          _make_result(reason="chassis_contact", normalised_return=0.2),
          _make_result(reason="target_reached", normalised_return=0.7),
          _make_result(reason="time_limit", normalised_return=0.5)]
    assert common.success_pct(rs) == "50.0 % (2/4)"
    assert common.fmt_pm(r.normalised_return for r in rs) == "0.50 ± 0.19"  # population std of .6 .2 .7 .5
    assert common.reasons(rs) == {"target_reached": 2, "chassis_contact": 1, "time_limit": 1}


def test_seeds_are_stable_and_distinct():
    # pinned: the same in every process and on every machine (not Python's salted hash)
    assert common.episode_seed(0, "18deg", 3) == 771441904
    seeds = {common.episode_seed(0, c, k) for c in ("18deg", "27deg") for k in range(40)}
    assert len(seeds) == 80


def test_ring_set_has_equally_spaced_headings_and_20m_targets():
    eps = slopes.ring_set(0, "x", 40)
    assert [round(e.start.heading, 6) for e in eps] == [round(2 * math.pi * k / 40, 6) for k in range(40)]
    for e in eps:
        assert max(abs(e.start.x), abs(e.start.y)) <= 1.0
        assert math.hypot(e.target.x - e.start.x, e.target.y - e.start.y) == pytest.approx(20.0)
        bearing = math.atan2(e.target.y - e.start.y, e.target.x - e.start.x)
        assert abs(math.remainder(bearing - e.start.heading, 2 * math.pi)) <= slopes.RING_PHI_MAX_RAD + 1e-9
    # the same poses on every terrain (only the case label and reset seeds differ)
    other = slopes.ring_set(0, "y", 40)
    assert [e.target for e in eps] == [e.target for e in other]


def test_the_boulders_lie_between_the_starts_and_the_targets_clear_of_the_vehicle_at_every_start():
    """The boulders experiment's terrain: its 32 boulders within 17 m of the centre, none under the vehicle at any
    start of the ring set (the rear frame's end is 7.8 m behind the reference point: with boulders from 5 m on,
    some starts stood with the rear frame 8-18 cm over a boulder and touched it within their first steps)."""
    import pybullet as p

    from xt28_policy.experiments import obstacles
    from xt28_sim.vehicle import CP_DISTANCE

    assert common._vehicle_reach_m() == pytest.approx(math.hypot(2.9 + 4.9, 0.7))  # the rear frame's corner
    terrain = common.build_terrain(f"boulders:{obstacles.BOULDER_TERRAIN_SEED}")
    centre = np.array(terrain.centre_xy)
    assert len(terrain.boulders) == 32
    for b in terrain.boulders:
        r = float(np.hypot(b.x - centre[0], b.y - centre[1]))
        assert common.BOULDER_CLEAR_RADIUS_M <= r - max(b.semi_a, b.semi_b) and r <= common.BOULDER_RING_OUTER_M
    spec, episodes = obstacles.episodes("boulders", f"boulders:{obstacles.BOULDER_TERRAIN_SEED}")
    env = common.make_env(spec)
    try:
        u = env.unwrapped
        for ep in episodes:
            env.reset(seed=ep.seed, options={"start": ep.start, "target": ep.target})
            v = u.vehicle
            clearance = min(c[CP_DISTANCE] for link in v.chassis_links
                            for c in p.getClosestPoints(v.body, u.ground, 1.0, linkIndexA=link, physicsClientId=u.cid))
            assert clearance > 0.4, (ep.index, clearance)  # ~0.7 m on open ground; 0.08-0.18 m over a boulder
    finally:
        env.close()


def test_unknown_terrain_key_names_it():
    with pytest.raises(ExperimentError, match="martian:1"):
        common.build_terrain("martian:1")
    with pytest.raises(ExperimentError, match="shipped:nowhere"):
        common.build_terrain("shipped:nowhere")


def test_paths_figure_with_and_without_the_critic(tmp_path):
    terrain = common.build_terrain("plane:5")
    plain = [_make_result(), _make_result(reason="time_limit")]
    figures.paths_figure(tmp_path / "a.png", terrain, plain, "t")
    valued = [_make_result(value=np.linspace(10, 0, 6)) for _ in range(2)]
    figures.paths_figure(tmp_path / "b.png", terrain, valued, "t")
    assert (tmp_path / "a.png").stat().st_size > 1000
    assert (tmp_path / "b.png").stat().st_size > (tmp_path / "a.png").stat().st_size  # two panels


def _heightmap01(h_m: np.ndarray) -> np.ndarray:
    return np.asarray(observation.scale_heightmap(h_m))


def _grid() -> tuple[np.ndarray, np.ndarray]:
    return np.meshgrid(sensors.HEIGHTMAP_X_M, sensors.HEIGHTMAP_Y_M, indexing="ij")


def test_classical_sees_a_boulder_but_not_a_smooth_bump_or_a_slope():
    X, Y = _grid()
    cfg = ClassicalController().config
    boulder = np.where((X - 4) ** 2 + Y**2 < 1.2**2, 1.2 * np.sqrt(np.clip(1 - ((X - 4) ** 2 + Y**2) / 1.44, 0, 1)), 0)
    assert obstacle_cells(_heightmap01(boulder), cfg).any()
    bump = np.exp(-0.5 * ((X - 4) ** 2 + Y**2) / 2.0**2)
    assert not obstacle_cells(_heightmap01(bump), cfg).any()
    slope = math.tan(math.radians(18)) * X
    assert not obstacle_cells(_heightmap01(slope), cfg).any()


def test_classical_steers_around_a_boulder_straight_ahead():
    ctl = ClassicalController()
    X, Y = _grid()
    boulder = np.where((X - 6.5) ** 2 + (Y - 0.3) ** 2 < 1.0, 1.3, 0.0)  # seen at the map's far edge
    kappa, blocked = ctl.steer(0.0, _heightmap01(boulder), 15.0)
    assert not blocked and abs(kappa) > 0.02
    assert ctl.steer(0.0, _heightmap01(np.zeros_like(X)), 15.0) == (0.0, False)


def test_classical_keeps_the_actor_interface():
    ctl = ClassicalController()
    obs = np.zeros(observation.OBS_SIZE, dtype=np.float32)
    obs[0] = 1.0  # target 20 m ahead
    obs[observation.SLICES["heightmap"]] = 0.5
    a = ctl(obs)
    assert a.shape == (14,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
    assert a[8:].min() > 0  # drives forward
    assert ctl(np.stack([obs, obs])).shape == (2, 14)
    assert ctl.name.startswith("classical")


def test_results_do_not_depend_on_how_episodes_are_cut_into_tasks():
    """Each episode depends on its seed, start and target only: one env for all or one env each, the same."""
    spec = common.EnvSpec("plane:5", max_steps=12)
    eps = [common.EpisodeSpec("c", k, common.episode_seed(0, "c", k), Pose2D(0.0, 0.0, 0.3 * k),
                              Pose2D(20.0 * math.cos(0.3 * k), 20.0 * math.sin(0.3 * k), 0.3 * k)) for k in range(3)]
    together = common.run_groups("classical", [(spec, eps)], workers=1, chunk=3)
    apart = common.run_groups("classical", [(spec, eps)], workers=1, chunk=1)
    assert [r.episode_return for r in together] == [r.episode_return for r in apart]
    assert all(np.array_equal(a.xy, b.xy) for a, b in zip(together, apart, strict=True))


def test_a_start_past_a_limit_is_turned_not_run_into_a_one_step_episode(monkeypatch):
    """A start whose settled vehicle already touches the ground is tried again turned by 1/8 of a turn,
    start and target together, and the result records what was driven."""
    env = common.make_env(common.EnvSpec("plane:0", max_steps=3))
    try:
        real = env._start_problem
        headings = []

        def fails_at_first(snap):
            headings.append(snap.yaw)
            return "chassis_contact" if len(headings) == 1 else real(snap)

        monkeypatch.setattr(env, "_start_problem", fails_at_first)
        spec = common.EpisodeSpec("c", 0, 5, START, TARGET)
        result = common.rollout(env, ClassicalController(), spec)
    finally:
        env.close()
    assert len(headings) == 2
    assert result.start.heading == pytest.approx(math.pi / 4)
    assert (result.target.x, result.target.y) == pytest.approx((20 * math.cos(math.pi / 4), 20 * math.sin(math.pi / 4)))
    assert result.target.heading == pytest.approx(math.pi / 4)
    assert result.steps == 3
