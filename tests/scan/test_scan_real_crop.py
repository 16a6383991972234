"""The scan pipeline on real airborne data shipped with the tests (``tests/data/chablais3_crop40.laz``, a crop of
the chablais3 scan: ``tests/data/ATTRIBUTION.md``), so that it runs without the full scans: its ground points,
coordinate system and classes read as the source has them, the DEM built from its ground passes through them, and
the simulator takes it as a terrain (LAZ -> DEM, cached)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from xt28_sim.dem import load_dem
from xt28_sim.scan.cli import main
from xt28_sim.scan.io import read_cloud

CROP = Path(__file__).resolve().parents[1] / "data" / "chablais3_crop40.laz"


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(["-q", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_the_crop_reads_as_its_source_has_it(capsys):
    cloud = read_cloud(CROP)
    assert len(cloud.xyz) == 21_801 and int((cloud.classification == 2).sum()) == 1_523 and cloud.crs == "EPSG:2154"
    assert cloud.bounds == pytest.approx((974_346.0, 974_385.99, 6_581_639.0, 6_581_678.99))
    rc, stdout, _ = _run(capsys, "info", str(CROP))
    assert rc == 0 and json.loads(stdout)["classes"] == {"2": 1_523, "4": 14_724, "15": 5_554}


def test_its_dem_passes_through_its_ground_points_on_an_alpine_slope(tmp_path, capsys):
    out = tmp_path / "crop.npz"
    rc, stdout, err = _run(capsys, "build", str(CROP), str(out), "--resolution", "0.2")
    assert rc == 0, err
    stats = json.loads(stdout)
    assert stats["ground_method"] == "class 2" and stats["ground_points"] == 1_523
    assert 15 < stats["slope_mean_deg"] < 25 and 10 < stats["relief_m"] < 25  # (measured: 20.4 deg, 16.9 m)
    dem = load_dem(out)
    assert dem.heights.shape == (201, 201) and dem.resolution_m == 0.2 and dem.crs == "EPSG:2154"
    cloud = read_cloud(CROP)
    ground = cloud.xyz[cloud.classification == 2]
    residual = dem.to_terrain(name="crop", centred=False).height_at(ground[:, 0], ground[:, 1]) - ground[:, 2]
    # (a triangulation through the points, sampled on a 0.2 m grid: measured 1.3 cm rms, 13 cm at worst)
    assert np.sqrt(np.mean(residual ** 2)) < 0.03 and np.abs(residual).max() < 0.3


def test_the_simulator_takes_it_as_a_terrain(tmp_path, monkeypatch, capsys):
    from xt28_sim import terrain_spec

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    messages: list[str] = []
    terrain = terrain_spec.load_terrain_spec(str(CROP), progress=messages.append)
    assert any("building a 0.2 m DEM from the scan" in m for m in messages)
    assert len(list(terrain_spec.cache_dir().glob("chablais3_crop40-*.npz"))) == 1
    x0, x1, y0, y1 = terrain.extent
    assert x1 - x0 == pytest.approx(40.0, abs=0.5) and y1 - y0 == pytest.approx(40.0, abs=0.5)
    assert 10 < float(terrain.heights.max() - terrain.heights.min()) < 25
