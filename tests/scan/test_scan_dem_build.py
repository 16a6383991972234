"""Triangulated DEM on synthetic ground: exact on planes, duplicates, hull fill, far mask, grids."""

from __future__ import annotations

import numpy as np
import pytest
from scan_helpers import make_plane_points

from xt28_sim.errors import ScanError
from xt28_sim.scan.dem_build import DemConfig, GridSpec, build_dem, dedupe_xy, interpolate_grid, triangulate


def _plane(x, y):
    return 5.0 + 0.2 * x - 0.1 * y


def test_plane_is_reproduced_exactly_inside_the_hull():
    dem = build_dem(make_plane_points(400), DemConfig(resolution_m=0.5), GridSpec.square(4.0, 4.0, 12.0, 0.5))
    xs = 4.0 + 0.5 * np.arange(24)
    X, Y = np.meshgrid(xs, xs)
    np.testing.assert_allclose(dem.heights, _plane(X, Y), atol=1e-9)
    assert dem.heights.shape == (24, 24) and dem.origin_xy == (4.0, 4.0)


def test_duplicate_xy_points_are_merged_not_fatal():
    pts = make_plane_points(200)
    dup = pts[:50].copy()
    dup[:, 2] += 0.2  # same x, y, different z: a degenerate triangulation if kept
    merged = dedupe_xy(np.vstack([pts, dup, pts[:10]]), 0.005)
    assert merged.shape[0] == 200
    dem = build_dem(np.vstack([pts, dup]), DemConfig(resolution_m=0.5))
    assert np.all(np.isfinite(dem.heights))


def test_outside_hull_is_filled_and_far_cells_flagged():
    pts = make_plane_points(300, size_m=10.0)
    grid = GridSpec.square(-5.0, -5.0, 20.0, 0.25)  # reaches 5 m beyond the points on every side
    dem = build_dem(pts, DemConfig(resolution_m=0.25, far_m=2.0), grid)
    assert np.all(np.isfinite(dem.heights))
    xs = -5.0 + 0.25 * np.arange(80)
    X, Y = np.meshgrid(xs, xs)
    inside = (X > 1) & (X < 9) & (Y > 1) & (Y < 9)
    assert not dem.far_mask[inside].any()
    assert dem.far_mask[(X < -2.5) | (Y > 12.5)].all()
    lo, hi = pts[:, 2].min(), pts[:, 2].max()
    assert lo - 1e-9 <= dem.heights.min() and dem.heights.max() <= hi + 1e-9  # no overshoot


@pytest.mark.parametrize("fill", ["nearest", "smooth"])
def test_fill_modes_are_continuous_at_the_hull(fill):
    pts = make_plane_points(300, size_m=10.0)
    dem = build_dem(pts, DemConfig(resolution_m=0.25, fill=fill), GridSpec.square(-5.0, -5.0, 20.0, 0.25))
    assert np.abs(np.diff(dem.heights, axis=0)).max() < 0.25 and np.abs(np.diff(dem.heights, axis=1)).max() < 0.25


def test_collinear_ground_is_a_clear_error():
    line = np.column_stack([np.arange(10.0), np.arange(10.0), np.zeros(10)])
    with pytest.raises(ScanError, match="cannot be triangulated"):
        build_dem(line, DemConfig(resolution_m=0.5))


@pytest.mark.parametrize("res", [0.0, -0.1, float("nan")])
def test_bad_resolution_is_rejected(res):
    with pytest.raises(ScanError, match="resolution"):
        DemConfig(resolution_m=res)


def test_square_grid_has_the_paper_node_count():
    grid = GridSpec.square(0.0, 0.0, 70.0, 0.1)
    assert grid.shape == (700, 700)
    xs, ys = grid.axes()
    assert xs[-1] == pytest.approx(69.9)


def test_the_triangulation_runs_blas_on_one_thread_and_gives_the_threads_back(monkeypatch):
    """scipy's barycentric transforms make a tiny LAPACK call per triangle, which OpenBLAS's threads turn into
    minutes on busy cores (dem_build.one_thread): the interpolation runs them on one thread, and the
    caller's thread counts are as they were afterwards."""
    from threadpoolctl import threadpool_info

    from xt28_sim.scan import dem_build

    before = {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}
    inside = []
    real = dem_build.LinearNDInterpolator

    def spy(*args, **kwargs):
        inside.append({i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
        return real(*args, **kwargs)

    monkeypatch.setattr(dem_build, "LinearNDInterpolator", spy)
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(0, 10, (200, 2)), rng.normal(size=200)])
    heights = interpolate_grid(triangulate(points), GridSpec((1.0, 1.0), (8, 8), 1.0))
    assert np.isfinite(heights[2:-2, 2:-2]).all()
    assert before and inside and set(inside[0].values()) == {1}
    assert {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"} == before
