"""The compiled sub-step loop (``xt28_sim/substeps.c``, a PyBullet plugin) drives exactly as the Python loop it
stands in for: the same observations, rewards, joint readings and wheel readings to the last bit, driving on rough
ground and among boulders, loaded, braked (the starts' settling), parked on a slope, in control periods cut into
parts, two vehicles in one world, more touching contact points than the plugin keeps.  And its set-up says what is
wrong: an unknown mode, no compiler, a plugin PyBullet does not load, a block of another layout.

Which loop a vehicle runs is read when it is built (``XT28_SUBSTEPS``), so each test builds one vehicle per loop, in
a kept world of its terrain where the process has one (xt28_sim.world's pool): a plugin loaded into a client runs
only for the vehicle that armed its block.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pybullet as p
import pytest

from xt28_sim import constants, native, world
from xt28_sim.dem import Dem, save_dem
from xt28_sim.env import Xt28Env
from xt28_sim.lessons import get_lesson
from xt28_sim.sim_core import SimConfig, SimCore
from xt28_sim.terrain import plane_terrain
from xt28_sim.vehicle import StepReadings, Vehicle, VehicleParams


def _builds() -> bool:
    try:
        native.build()
        return True
    except RuntimeError:
        return False


needs_compiler = pytest.mark.skipif(not _builds(), reason="the sub-step plugin does not build here (no C compiler?)")


def _readings(v: Vehicle, step: StepReadings | None = None) -> np.ndarray:
    """Everything a vehicle keeps after a step: joints, pistons, servo references, the last sensing's wheel frames
    and touching wheel contact points (and the step's work and fastest wheel)."""
    points, wheels = v.wheel_contact_points()
    done = [] if step is None else [step.work_j, step.max_wheel_speed_radps]
    return np.concatenate([v.q, v.qd, v.tau, v.piston_lengths, v.servo_reference, np.ravel(v.last_wheel_frames),
                           np.ravel(points), wheels, done])


def _episodes(monkeypatch, loop: str, lesson: int, steps: int, params: VehicleParams) -> dict:
    """Random actions for ``steps`` control steps (episodes restarted as they end) with the ``loop`` sub-step loop."""
    monkeypatch.setenv(native.MODE_ENV, loop)
    env = Xt28Env(lesson=lesson, terrain_seed=2, friction=params.friction, load_kg=params.load_kg)
    try:
        assert (env.vehicle._block is not None) == (loop == "native")
        rng = np.random.default_rng(lesson)
        obs, _ = env.reset(seed=5)
        rows, vehicle_rows = [obs], []
        for _ in range(steps):
            obs, r, terminated, truncated, info = env.step(rng.uniform(-1, 1, 14).astype(np.float32))
            v = env.vehicle
            rows.append(np.concatenate([obs, [r], list(info["reward_terms"].values())]))
            vehicle_rows.append(_readings(v))
            if terminated or truncated:
                obs, _ = env.reset()
                rows.append(obs)
        return {"env": np.concatenate(rows), "vehicle": np.concatenate(vehicle_rows)}
    finally:
        env.close()


@needs_compiler
@pytest.mark.parametrize("lesson, params", [
    (1, VehicleParams()),  # Perlin ground
    (3, VehicleParams(friction=0.4, load_kg=constants.MAX_BUNK_LOAD_KG)),  # hills and boulders, loaded, slippery
])
def test_the_compiled_loop_drives_as_the_python_loop_to_the_last_bit(monkeypatch, lesson, params):
    python = _episodes(monkeypatch, "python", lesson, 90, params)
    compiled = _episodes(monkeypatch, "native", lesson, 90, params)
    for part in ("env", "vehicle"):
        assert python[part].shape == compiled[part].shape
        assert np.array_equal(python[part], compiled[part]), \
            f"{part}: largest difference {np.abs(python[part] - compiled[part]).max():.3g}"


def _parked_on_a_slope(monkeypatch, tmp_path, loop: str) -> np.ndarray:
    """The simulator's core on an 18 deg plane, loaded: driving across it, then the watchdog's stop (the parking
    brake), which cuts the control period it trips in into two parts."""
    monkeypatch.setenv(native.MODE_ENV, loop)
    parts = []
    step = Vehicle.step

    def counted(self, substeps=constants.RATES.substeps):
        parts.append(substeps)
        return step(self, substeps)

    monkeypatch.setattr(Vehicle, "step", counted)
    terrain = plane_terrain(18.0, size_m=60.0)
    dem = save_dem(tmp_path / f"plane-{loop}.npz", Dem(terrain.heights, terrain.resolution_m, (0.0, 0.0)))
    core = SimCore(SimConfig(terrain=str(dem), load_kg=constants.MAX_BUNK_LOAD_KG, start_heading=math.pi / 2,
                             target_x=0.0, target_y=20.0, target_heading=math.pi / 2,
                             watchdog_timeout_s=0.3))  # (3.6 periods: the watchdog trips inside one)
    try:
        assert (core.env.vehicle._block is not None) == (loop == "native")
        action = core._hold_action()
        action[constants.ACTION_WHEELS] = 0.3
        rows = []
        for k in range(4 * int(constants.RATES.control_hz)):
            if k < 12:
                core.submit(action)
            state = core.advance()[0]
            rows.append(np.concatenate([state.position, state.qd, [state.braked, state.speed]]))
        assert rows[-1][-2] == 1.0  # braked by the watchdog at the end
        assert any(0 < n < constants.RATES.substeps for n in parts), parts  # a period in parts
        return np.array(rows)
    finally:
        core.close()


@needs_compiler
def test_the_compiled_loop_brakes_and_parks_as_the_python_loop(monkeypatch, tmp_path):
    python = _parked_on_a_slope(monkeypatch, tmp_path, "python")
    compiled = _parked_on_a_slope(monkeypatch, tmp_path, "native")
    assert np.array_equal(python, compiled), f"largest difference {np.abs(python - compiled).max():.3g}"


def _two_vehicles(monkeypatch, loop: str, max_points: int) -> np.ndarray:
    """Two vehicles in one world, stepped in turn with random actions for random numbers of sub-steps (0-5)."""
    monkeypatch.setenv(native.MODE_ENV, loop)
    monkeypatch.setattr(native, "MAX_POINTS", max_points)  # (0: every step reads its contact points again)
    opened = world.open_world(get_lesson(1).seeded_terrain(4))  # (the other loop's world, kept, if it ran first)
    cid = opened.cid
    try:
        vehicles = [Vehicle(cid, VehicleParams()), Vehicle(cid, VehicleParams(load_kg=5000.0))]
        for k, v in enumerate(vehicles):
            assert (v._block is not None) == (loop == "native")
            v.reset(np.array([0.0, 6.0 * k, 2.5]), 0.3 * k)
            v.set_brake(True)
        rng = np.random.default_rng(7)
        rows = []
        for t in range(120):
            v = vehicles[t % 2]
            if t == 24:
                v.set_brake(False)
                vehicles[1].set_brake(False)
            v.set_action(rng.uniform(-1, 1, 14))
            done = v.step(int(rng.integers(0, constants.RATES.substeps + 1)))
            rows.append(_readings(v, done))
            if t % 5 == 4:
                readings = v.take_wheel_readings()
                rows.append(np.concatenate([readings.load_n, readings.slip, readings.slip_angle,
                                            [readings.chassis_contact]]))
        return np.concatenate(rows)
    finally:
        world.close_world(opened)


@needs_compiler
@pytest.mark.parametrize("max_points", [native.MAX_POINTS, 0])
def test_two_vehicles_in_one_world_step_alike_by_either_loop(monkeypatch, max_points):
    python = _two_vehicles(monkeypatch, "python", max_points)
    compiled = _two_vehicles(monkeypatch, "native", max_points)
    assert python.shape == compiled.shape
    assert np.array_equal(python, compiled), f"largest difference {np.abs(python - compiled).max():.3g}"


def test_an_unknown_mode_is_refused_naming_the_variable(monkeypatch):
    monkeypatch.setenv(native.MODE_ENV, "fast")
    with pytest.raises(Exception, match=rf"{native.MODE_ENV} must be one of auto, native, python, got 'fast'"):
        native.mode()


def test_without_a_compiler_auto_runs_the_python_loop_and_native_says_why(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(native, "_library", None)
    monkeypatch.setattr(native, "_unavailable", None)
    monkeypatch.setenv(native.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv(native.MODE_ENV, "auto")
    assert native.library() is None
    assert "the Python sub-step loop runs" in capsys.readouterr().err
    monkeypatch.setenv(native.MODE_ENV, "native")
    with pytest.raises(RuntimeError, match="XT28_SUBSTEPS=native, but the sub-step plugin is not available"):
        native.library()


@needs_compiler
def test_the_plugin_is_built_once_and_kept_under_its_sources_hash(monkeypatch, tmp_path):
    first = native.build(tmp_path)
    inode = first.stat().st_ino
    os.utime(first, ns=(10**18, 10**18))
    assert native.build(tmp_path) == first and first.stat().st_ino == inode  # not built again (a new file each build)
    assert first.stat().st_mtime_ns > 10**18  # marked used: the prune keeps the builds used last
    assert first.name.startswith("substeps-") and first.suffix == ".so"
    assert [f.name for f in tmp_path.iterdir()] == [first.name]  # no temporary file left behind


@needs_compiler
def test_a_new_build_keeps_the_newest_builds_of_other_versions_only(monkeypatch, tmp_path):
    """Checkouts of other versions share the cache: a new build keeps the KEEP_BUILDS newest of the others."""
    olds = [tmp_path / f"substeps-{k:016x}.so" for k in range(native.KEEP_BUILDS + 2)]
    for age, path in enumerate(olds):  # olds[0] the newest
        path.write_bytes(b"an older build")
        os.utime(path, ns=(10**18 - age * 10**9,) * 2)
    in_progress = tmp_path / "substeps-0000000000000000.x1y2z3.so"  # (another process's build, not yet renamed)
    in_progress.write_bytes(b"")
    other = tmp_path / "notes.txt"
    other.write_text("not a build")
    built = native.build(tmp_path)
    left = {f.name for f in tmp_path.iterdir()}
    assert left == {built.name, in_progress.name, other.name, *(f.name for f in olds[:native.KEEP_BUILDS])}


@needs_compiler
def test_a_build_pruned_from_the_cache_is_built_again_when_a_vehicle_needs_it(monkeypatch, tmp_path):
    """Another version's build removed this process's plugin from the shared cache: the next attach builds it again."""
    monkeypatch.setenv(native.MODE_ENV, "native")
    built = native.build(tmp_path)
    monkeypatch.setattr(native, "_library", built)
    built.unlink()
    cid = p.connect(p.DIRECT)
    try:
        block = native.Block()
        assert native.attach(cid, block) and native.attached(cid, block) and built.is_file()
    finally:
        p.disconnect(cid)


@needs_compiler
def test_a_block_of_another_layout_is_refused(monkeypatch):
    monkeypatch.setenv(native.MODE_ENV, "native")
    cid = p.connect(p.DIRECT)
    try:
        block = native.Block()
        assert native.attach(cid, block) and native.attached(cid, block)
        monkeypatch.setattr(native, "LAYOUT", native.LAYOUT[:-1] + (("seconds", 2),))
        with pytest.raises(RuntimeError, match="refused the vehicle's block"):
            native.attach(cid, native.Block())
    finally:
        p.disconnect(cid)


def test_a_plugin_pybullet_does_not_load_leaves_auto_on_the_python_loop(monkeypatch, tmp_path, capsys):
    """A file under the plugin's name that is no plugin (a cache on a noexec mount, another machine's build): under
    ``auto`` the env runs the Python loop, saying why once; under ``native`` building a vehicle raises."""
    monkeypatch.setattr(native, "_library", tmp_path / "substeps-broken.so")
    monkeypatch.setattr(native, "_unavailable", None)
    (tmp_path / "substeps-broken.so").write_bytes(b"not a shared library")
    monkeypatch.setenv(native.MODE_ENV, "native")
    with pytest.raises(RuntimeError, match="PyBullet did not load the sub-step plugin"):
        Xt28Env(lesson=1)
    monkeypatch.setenv(native.MODE_ENV, "auto")
    env = Xt28Env(lesson=1)
    try:
        assert env.vehicle._block is None
        assert "the Python sub-step loop runs: PyBullet did not load" in capsys.readouterr().err
        env.reset(seed=0)
        env.step(env.action_space.sample())
    finally:
        env.close()
