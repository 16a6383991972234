"""Patch statistics (hand-worked on synthetic grids), cutting, selection, and the shipped terrain set."""

from __future__ import annotations

import math

import numpy as np
import pytest

from xt28_sim.dem import Dem, load_dem
from xt28_sim.errors import ScanError
from xt28_sim.scan import load_shipped, manifest, shipped_terrain_path, terrains_dir
from xt28_sim.scan.patches import Candidate, cut_patch, pack, patch_stats, pick
from xt28_sim.scan.sources import SCAN_SOURCES


def _make_dem(heights: np.ndarray, resolution_m: float = 0.1, **overrides) -> Dem:
    kwargs = dict(origin_xy=(100.0, 200.0), crs="EPSG:3005", source="test")
    kwargs.update(overrides)
    return Dem(heights, resolution_m, **kwargs)


def _plane(n: int = 300, res: float = 0.1, incline_deg: float = 12.0) -> np.ndarray:
    x = res * np.arange(n)
    return np.tile(math.tan(math.radians(incline_deg)) * x, (n, 1))


def test_plane_stats_are_hand_worked_values():
    stats = patch_stats(_make_dem(_plane()))
    assert stats["slope_mean_deg"] == pytest.approx(12.0, abs=0.01)
    assert stats["slope_p90_deg"] == pytest.approx(12.0, abs=0.01)
    assert stats["roughness_m"] < 1e-3  # a plane is smooth (the Gaussian's edge handling leaves ~0)
    assert stats["relief_m"] == pytest.approx(math.tan(math.radians(12.0)) * 29.9, abs=1e-3)
    assert stats["far_fraction"] == 0.0 and stats["size_m"] == [30.0, 30.0]


def test_bumps_raise_roughness_and_far_fraction_counts():
    rng = np.random.default_rng(0)
    bumpy = _plane() + 0.2 * rng.standard_normal((300, 300))
    far = np.zeros((300, 300), bool)
    far[:30] = True
    stats = patch_stats(_make_dem(bumpy, far_mask=far))
    assert 0.15 < stats["roughness_m"] < 0.21 and stats["far_fraction"] == pytest.approx(0.1)


def test_cut_patch_origin_shape_and_bounds():
    dem = _make_dem(_plane(), far_mask=np.zeros((300, 300), bool))
    patch = cut_patch(dem, 110.0, 205.0, 15.0)
    assert patch.heights.shape == (150, 150) and patch.origin_xy == (110.0, 205.0)
    np.testing.assert_array_equal(patch.heights, dem.heights[50:200, 100:250])
    with pytest.raises(ScanError, match="does not fit"):
        cut_patch(dem, 120.0, 205.0, 15.0)


def _cand(scan: str, x0: float, y0: float, **stats) -> Candidate:
    return Candidate(scan, x0, y0, 70.0, 0, 0, 700, {"far_fraction": 0.0, **stats})


def test_pick_and_pack_never_overlap():
    pool = [_cand("a", x, y, roughness_m=x + y) for x in range(0, 150, 10) for y in range(0, 150, 10)]
    rough = pick(pool, lambda c: -c.stats["roughness_m"])
    assert (rough.x0, rough.y0) == (140, 140)
    packed = pack(pool, [rough], 10)
    assert len(packed) == 8  # a 210 m square holds 3 x 3 squares of 70 m; one is taken
    chosen = [rough, *packed]
    assert not any(a.overlaps(b) for i, a in enumerate(chosen) for b in chosen[i + 1 :])
    assert not _cand("a", 0, 0).overlaps(_cand("b", 0, 0))  # other scan


def test_manifest_lists_every_shipped_file_with_its_stats():
    m = manifest()
    entries = [m["route"], m["rough"], *m["train"], *m["eval"]]
    assert len(m["train"]) >= 3 and 1 <= len(m["eval"]) <= 2
    scans = {e["stats"]["scan"] for e in m["train"]}
    assert scans == {"bcts_4", "bcts_1", "chablais3"}
    for e in entries:
        dem = load_dem(terrains_dir() / e["file"])
        assert dem.stats == e["stats"] and list(dem.origin_xy) == e["origin_xy"]
        assert dem.source == SCAN_SOURCES[e["stats"]["scan"]] and dem.crs.startswith("EPSG:")
        assert e["stats"]["far_fraction"] <= 0.05


def test_shipped_patches_do_not_overlap_each_other():
    m = manifest()
    entries = [m["route"], m["rough"], *m["train"], *m["eval"]]
    rects = [(e["stats"]["scan"], *e["origin_xy"], e["stats"]["size_m"][0]) for e in entries]
    for i, (sa, xa, ya, wa) in enumerate(rects):
        for sb, xb, yb, wb in rects[i + 1 :]:
            assert sa != sb or xa + wa <= xb or xb + wb <= xa or ya + wa <= yb or yb + wb <= ya


def test_route_is_a_forest_route_like_the_papers():
    route = manifest()["route"]["stats"]
    assert route["scan"] == "bcts_4" and abs(route["slope_mean_deg"] - 12.0) < 1.0
    assert route["size_m"][0] >= 70.0


def test_shipped_folder_is_small_and_attributed():
    size = sum(f.stat().st_size for f in terrains_dir().iterdir())
    assert size < 5_000_000
    text = (terrains_dir() / "ATTRIBUTION.md").read_text()
    assert all(key in text for key in ("lidaRtRee", "lasR", "INRAE", "BC Timber Sales"))


def test_load_shipped_gives_a_simulator_terrain_at_0_1_m():
    terrain = load_shipped("route")
    stored = load_dem(shipped_terrain_path("forest_route"))
    assert terrain.resolution_m == 0.1 and terrain.centre_xy == pytest.approx((0.0, 0.0), abs=1e-9)
    assert terrain.heights.shape == (2 * stored.heights.shape[0] - 1,) * 2
    np.testing.assert_allclose(terrain.heights[::2, ::2], stored.heights, atol=1e-9)
    assert "lasR" in terrain.source
    assert load_shipped(manifest()["train"][0]["file"], resolution_m=None).resolution_m == stored.resolution_m
    with pytest.raises(Exception, match="no shipped terrain"):
        shipped_terrain_path("nowhere")
