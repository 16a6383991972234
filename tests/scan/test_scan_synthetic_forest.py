"""The scan pipeline end to end without the real scans: a synthetic forest written as LAZ with laspy.

Ground on a known surface (a slope with hummocks and a boulder-like mound), trees as columns of vegetation
points above it, and some noise below it; ``xt28-dem build`` must recover the surface from the class-2 points
and, with the classes dropped, with the CSF filter.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scan_helpers import FOREST_SIZE_M, forest_surface, write_forest

from xt28_sim.dem import load_dem
from xt28_sim.scan.cli import main


@pytest.fixture(scope="module")
def forest(tmp_path_factory) -> tuple:
    folder = tmp_path_factory.mktemp("forest")
    return (*write_forest(folder), folder)


def _dem_error(path, capsys) -> float:
    dem = load_dem(path)
    rows, cols = dem.heights.shape
    x = dem.origin_xy[0] - 500_000.0 + dem.resolution_m * np.arange(cols)
    y = dem.origin_xy[1] - 6_000_000.0 + dem.resolution_m * np.arange(rows)
    truth = forest_surface(*np.meshgrid(x, y))
    return float(np.sqrt(np.mean((dem.heights - truth) ** 2)))


# measured: 1.4 cm from the class-2 points; 14.7 cm with CSF, whose cloth bridges the 0.3 m hummocks in part
@pytest.mark.parametrize("which, ground, rmse_m", [("classified", "class", 0.03), ("unclassified", "csf", 0.25)])
def test_build_recovers_the_ground_under_the_trees(forest, tmp_path, capsys, which, ground, rmse_m):
    laz = forest[0] if which == "classified" else forest[1]
    out = tmp_path / "dem.npz"
    rc = main(["-q", "build", str(laz), str(out), "--resolution", "0.5", "--ground", ground,
               "--patch", "500010", "6000010", "40"])
    err = capsys.readouterr()
    assert rc == 0, err.err
    assert load_dem(out).heights.shape == (80, 80)
    assert _dem_error(out, capsys) < rmse_m
    assert main(["info", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["shape"] == [80, 80] and info["resolution_m"] == 0.5


def _remove_every_copy(laz: Path, tmp_path: Path, key: str) -> None:
    """No file of the scan's DEM left on this machine: the scan, its DEM in the test's cache, and any packed copy
    (in this environment's cache and in the default one, which worker processes started before the test use)."""
    from xt28_sim.terrain_spec import packed_dir

    name = key.partition(":")[2]
    folders = {packed_dir(), Path.home() / ".cache" / "xt28" / "packed"}
    for path in {laz, *(tmp_path / "cache").rglob("*.npz"), *(f for d in folders for f in d.glob(f"{name}*"))}:
        path.unlink()


def test_evaluate_on_a_scan_of_ones_own(forest, tmp_path, capsys, monkeypatch):
    """xt28-evaluate --terrain takes a laser scan: its DEM is built once, cached, and the episodes run on it; packed
    once, the DEM travels with the episodes: worker processes load it when no file of it is left on the machine,
    with the same episodes."""
    import shutil
    from pathlib import Path

    from xt28_policy.evaluate import evaluate_spec
    from xt28_policy.evaluate import main as evaluate
    from xt28_sim import terrain_spec
    from xt28_sim.terrain_spec import cache_dir, load_terrain_spec, pack_terrain

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    laz = Path(shutil.copy(forest[0], tmp_path / "site.laz"))
    assert evaluate(["classical", "--lessons", "1", "--episodes", "2", "--workers", "2", "--terrain", str(laz),
                     "--out", str(tmp_path / "eval")]) == 0
    out = capsys.readouterr().out
    assert "building a 0.2 m DEM from the scan" in out and "on terrain" in out
    assert len(list(cache_dir().glob("site-*.npz"))) == 1
    summary = json.loads((tmp_path / "eval" / "evaluation.json").read_text())["lessons"][0]
    assert summary["terrain"] == str(laz) and summary["n_episodes"] == 2
    terrain_spec._LOADED.clear()  # (this process's own loads forgotten: the DEM comes from the cache on disk)
    terrain = load_terrain_spec(str(laz))
    assert "building" not in capsys.readouterr().out
    assert terrain.extent[1] - terrain.extent[0] == pytest.approx(FOREST_SIZE_M, abs=1.0)

    packed = pack_terrain(str(laz))
    assert packed.key.startswith("dem:site-") and packed.name == "site" and packed.dem
    _remove_every_copy(laz, tmp_path, packed.key)
    there = evaluate_spec("classical", 1, 2, workers=2, terrain=packed)
    assert [vars(e) for e in there.episodes] == summary["episodes"] and there.terrain == str(laz)


def test_experiments_on_a_scan_of_ones_own(forest, tmp_path, capsys, monkeypatch):
    """xt28-experiments --terrain takes a laser scan (its DEM built once, cached); its episodes carry the DEM, so
    worker processes that never saw a file run them on it, with the numbers of this process."""
    import shutil
    from pathlib import Path

    from xt28_policy.experiments import common
    from xt28_policy.experiments.cli import main as experiments
    from xt28_policy.experiments.obstacles import QUICK, episodes
    from xt28_policy.parallel import Workers

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    laz = shutil.copy(forest[0], tmp_path / "site.laz")
    out = tmp_path / "out"
    assert experiments(["run", "rough", "--quick", "--workers", "1", "--terrain", str(laz), "--out", str(out)]) == 0
    assert "building a 0.2 m DEM from the scan" in capsys.readouterr().out
    summary = json.loads((out / "rough" / "classical" / "summary.json").read_text())
    assert "terrain `dem:site-" in summary["notes"] and f"--terrain {laz}" in summary["command"], summary
    here = (out / "rough" / "classical" / "episodes.csv").read_text()
    assert here.count("\n") == 1 + QUICK.n_episodes, here

    packed = common.user_terrain(str(laz))  # (from the cache now)
    key, dem = packed.key, packed.dem
    assert "building" not in capsys.readouterr().out and key in summary["notes"]
    env_spec, eps = episodes("rough", key, 0, QUICK, dem)
    local = common.run_groups("classical", [(env_spec, eps)], Workers(1), chunk=1)
    _remove_every_copy(Path(laz), tmp_path, key)
    remote = common.run_groups("classical", [(env_spec, eps)], Workers(2), chunk=1)
    assert len(remote) == len(local) == QUICK.n_episodes
    for a, b in zip(local, remote, strict=True):  # field by field, arrays element by element
        assert vars(a).keys() == vars(b).keys()
        assert all(np.array_equal(np.asarray(v), np.asarray(getattr(b, k))) for k, v in vars(a).items()), (a, b)
    assert [r.reason for r in local] == [row.split(",")[9] for row in here.splitlines()[1:]]


@pytest.mark.parametrize("terrain, expected", [
    ("no_such_site.laz", "'no_such_site.laz' is neither a shipped terrain"),
    ("bad.npz", "DEM file"),
])
def test_experiments_refuse_a_bad_terrain_in_one_line(tmp_path, capsys, monkeypatch, terrain, expected):
    from xt28_policy.experiments.cli import main as experiments

    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.npz").write_bytes(b"not a DEM")
    assert experiments(["run", "rough", "--quick", "--terrain", terrain, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_the_csf_ground_is_the_same_every_run_on_one_openmp_thread(forest, monkeypatch):
    """CSF's OpenMP sums depend on the threads' order (23 563 or 23 564 ground points from run to run on two
    threads): it runs on one, so a scan gives the same ground, and DEM, every time."""
    import CSF
    from threadpoolctl import threadpool_info

    from xt28_sim.scan.ground import csf_ground
    from xt28_sim.scan.io import read_cloud

    threads = []

    class Spy(CSF.CSF):
        def do_filtering(self, *args):
            threads.append({i["num_threads"] for i in threadpool_info() if i["user_api"] == "openmp"})
            return super().do_filtering(*args)

    monkeypatch.setattr(CSF, "CSF", Spy)
    xyz = read_cloud(forest[1]).xyz
    runs = [csf_ground(xyz) for _ in range(3)]
    assert threads == [{1}] * 3
    for other in runs[1:]:
        np.testing.assert_array_equal(other, runs[0])
