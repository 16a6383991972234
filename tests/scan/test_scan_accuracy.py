"""Accuracy on the real scans: 10 % hold-out against plain linear triangulation, and CSF against class 2.

Run with ``pytest -s`` to see the figures (they are quoted in docs/scans.md).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import Delaunay

from xt28_sim.scan.dem_build import DemConfig, GridSpec, build_dem, one_thread
from xt28_sim.scan.ground import GroundConfig, ground_points
from xt28_sim.terrain import Terrain

HOLDOUT_FRACTION = 0.1
CSF_MAX_RMSE_M = 0.3


def holdout_rmse(ground: np.ndarray, resolution_m: float, seed: int = 0) -> tuple[float, float]:
    """(ours, plain) RMSE [m] at a random 10 % of the ground points, DEM built from the other 90 %.

    ``plain`` is scipy's linear triangulation evaluated exactly at the held-out x, y;
    ``ours`` is the regular DEM grid read back bilinearly there, as the simulator does.
    Points outside the training hull (where plain has no value) are left out of both.
    """
    rng = np.random.default_rng(seed)
    held = rng.random(ground.shape[0]) < HOLDOUT_FRACTION
    train, test = ground[~held], ground[held]
    centre = train[:, :2].mean(axis=0)
    with one_thread("blas"):  # (scipy's transforms: a tiny LAPACK call per triangle, slow on busy threads)
        plain = LinearNDInterpolator(train[:, :2] - centre, train[:, 2])(test[:, :2] - centre)
    inside = np.isfinite(plain)
    dem = build_dem(train, DemConfig(resolution_m=resolution_m))
    ours = Terrain(dem.heights, dem.resolution_m, dem.origin_xy).height_at(test[:, 0], test[:, 1])
    rmse = lambda z: float(np.sqrt(np.mean((z[inside] - test[inside, 2]) ** 2)))  # noqa: E731
    return rmse(ours), rmse(plain)


@pytest.mark.parametrize("scan, reference_m", [("chablais3", 0.06), ("bcts_4", 0.12)])
def test_holdout_rmse_no_worse_than_plain_linear(request, scan, reference_m):
    ground, method = ground_points(request.getfixturevalue(scan))
    assert method == "class 2"
    ours, plain = holdout_rmse(ground, 0.1)
    print(
        f"\n[holdout] {scan}: 10 % hold-out RMSE ours {ours:.3f} m, plain linear {plain:.3f} m "
        f"(reference ~{reference_m} m)"
    )
    assert ours <= plain + 1e-3
    assert ours < 1.5 * reference_m


def csf_vs_class2_rmse(cloud, resolution_m: float = 0.5) -> tuple[float, int, int]:
    """RMSE [m] over nodes (not far, inside the class-2 hull) between the CSF DEM and the class-2 DEM."""
    class2, _ = ground_points(cloud)
    csf, method = ground_points(cloud.without_classification(), GroundConfig())
    assert method == "CSF"
    lo, hi = class2[:, :2].min(axis=0), class2[:, :2].max(axis=0)
    grid = GridSpec.covering((lo[0], hi[0], lo[1], hi[1]), resolution_m)
    ref = build_dem(class2, DemConfig(resolution_m=resolution_m), grid)
    got = build_dem(csf, DemConfig(resolution_m=resolution_m), grid)
    X, Y = np.meshgrid(*grid.axes())
    with one_thread("blas"):  # (find_simplex walks by the same transforms)
        hull = Delaunay(class2[:, :2] - lo).find_simplex(np.column_stack([X.ravel() - lo[0], Y.ravel() - lo[1]])) >= 0
    keep = hull.reshape(X.shape) & ~ref.far_mask
    return float(np.sqrt(np.mean((got.heights - ref.heights)[keep] ** 2))), csf.shape[0], class2.shape[0]


def test_csf_ground_matches_class2_on_chablais3(chablais3):
    rmse, n_csf, n_class2 = csf_vs_class2_rmse(chablais3)
    print(f"\n[csf] chablais3: CSF DEM vs class-2 DEM RMSE {rmse:.3f} m ({n_csf} CSF vs {n_class2} class-2 points)")
    assert rmse < CSF_MAX_RMSE_M


def test_csf_ground_matches_class2_on_a_bcts4_sub_area(bcts_4):
    x0, _, y0, _ = bcts_4.bounds
    sub = bcts_4.crop(x0 + 60, x0 + 140, y0 + 60, y0 + 140)  # 80 x 80 m, 0.1 M points
    rmse, n_csf, n_class2 = csf_vs_class2_rmse(sub)
    print(f"\n[csf] bcts_4 80 m sub-area: CSF DEM vs class-2 DEM RMSE {rmse:.3f} m ({n_csf} vs {n_class2} points)")
    assert rmse < CSF_MAX_RMSE_M
