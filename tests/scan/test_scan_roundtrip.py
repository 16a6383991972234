"""Round trips: DEM file write/read, and the simulator's height field against the DEM (ray tests)."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
from scan_helpers import FOREST_OFFSET, write_forest

from xt28_sim.dem import load_dem, load_terrain, save_dem
from xt28_sim.files import user_file_mode
from xt28_sim.scan.dem_build import DemConfig
from xt28_sim.scan.io import read_cloud
from xt28_sim.scan.pipeline import dem_from_cloud
from xt28_sim.terrain import Terrain

PATCH_SIZE_M = 30.0  # 300 x 300 nodes at 0.1 m: a real patch, quick to ray-test


@pytest.fixture(scope="module", params=["synthetic", "chablais3"])
def patch(request, tmp_path_factory):
    """A 30 m x 30 m, 0.1 m DEM patch of a scan: the synthetic forest (``scan_helpers.write_forest``, always there)
    and chablais3 (steep: 20 deg mean slope; skipped without the real scans)."""
    if request.param == "chablais3":
        cloud = request.getfixturevalue("chablais3")
        x0, _, y0, _ = cloud.bounds
        return dem_from_cloud(cloud, DemConfig(resolution_m=0.1), patch=(x0 + 25.0, y0 + 25.0, PATCH_SIZE_M))
    cloud = read_cloud(write_forest(tmp_path_factory.mktemp("forest"))[0])
    x0, y0 = FOREST_OFFSET[:2]
    return dem_from_cloud(cloud, DemConfig(resolution_m=0.1), patch=(x0 + 15.0, y0 + 15.0, PATCH_SIZE_M))


def test_file_round_trip_keeps_heights_origin_resolution(tmp_path, patch):
    path = save_dem(tmp_path / "patch.npz", patch)
    back = load_dem(path)
    assert np.abs(back.heights - patch.heights).max() <= 0.0005 + 1e-9  # 1 mm integers: half a mm off at most
    assert back.origin_xy == patch.origin_xy and back.resolution_m == patch.resolution_m
    assert (back.crs, back.source, back.stats) == (patch.crs, patch.source, patch.stats) and back.source
    assert back.stats == patch.stats and np.array_equal(back.far_mask, patch.far_mask)
    assert not list(tmp_path.glob("*.tmp"))
    assert path.stat().st_mode & 0o777 == user_file_mode()  # the user's umask, not mkstemp's 0600


def _heightfield(cid: int, terrain: Terrain) -> None:
    """A PyBullet height field of ``terrain``, built as the brief says but with PyBullet's axis naming.

    PyBullet's ``numHeightfieldRows`` counts samples along x (our columns); for the
    row-major ``heights.ravel()`` it must be ``cols``.  (Square grids cannot tell.)
    """
    rows, cols = terrain.shape
    shape = p.createCollisionShape(
        p.GEOM_HEIGHTFIELD,
        meshScale=[terrain.resolution_m, terrain.resolution_m, 1],
        heightfieldData=terrain.heights.ravel(),
        numHeightfieldRows=cols,
        numHeightfieldColumns=rows,
        physicsClientId=cid,
    )
    cx, cy = terrain.centre_xy
    h = terrain.heights
    p.createMultiBody(0, shape, basePosition=[cx, cy, (h.min() + h.max()) / 2], physicsClientId=cid)


def _build(cid: int, terrain: Terrain) -> None:
    try:
        from xt28_sim.world import build_heightfield
    except ImportError:  # the simulator's loader is not there yet: build it ourselves
        _heightfield(cid, terrain)
    else:
        build_heightfield(cid, terrain)


def _ray_heights(cid: int, x: np.ndarray, y: np.ndarray, top: float, bottom: float) -> np.ndarray:
    starts = [[a, b, top] for a, b in zip(x, y, strict=True)]
    ends = [[a, b, bottom] for a, b in zip(x, y, strict=True)]
    hits = p.rayTestBatch(starts, ends, physicsClientId=cid)
    assert all(hit[0] >= 0 for hit in hits), "a ray missed the height field"
    return np.array([hit[3][2] for hit in hits])


def _sim_vs_dem(terrain: Terrain, build, n: int = 400, seed: int = 0) -> tuple[float, float]:
    """Max |sim - DEM| [m] at random nodes and at random cell centres."""
    rng = np.random.default_rng(seed)
    rows, cols = terrain.shape
    r, c = rng.integers(1, rows - 1, n), rng.integers(1, cols - 1, n)
    x0, y0 = terrain.origin_xy
    res = terrain.resolution_m
    top, bottom = terrain.heights.max() + 10.0, terrain.heights.min() - 10.0
    cid = p.connect(p.DIRECT)
    try:
        build(cid, terrain)
        node = _ray_heights(cid, x0 + c * res, y0 + r * res, top, bottom) - terrain.heights[r, c]
        xc, yc = x0 + (c + 0.5) * res, y0 + (r + 0.5) * res
        centre = _ray_heights(cid, xc, yc, top, bottom) - terrain.height_at(xc, yc)
    finally:
        p.disconnect(cid)
    return float(np.abs(node).max()), float(np.abs(centre).max())


# on the real patch only: the synthetic forest's DEM, interpolated from ~0.2 points per 0.1 m cell with 2 cm noise,
# twists within cells, where the simulator's triangles and the DEM's bilinear surface part by up to 15 mm
@pytest.mark.parametrize("patch", ["chablais3"], indirect=True)
@pytest.mark.parametrize("centred", [True, False])
def test_simulator_height_equals_dem_height(tmp_path, patch, centred):
    terrain = load_dem(save_dem(tmp_path / "patch.npz", patch)).to_terrain(centred=centred)
    if centred:  # the simulator's own loading path
        assert terrain.centre_xy == pytest.approx((0.0, 0.0), abs=1e-9)
        assert load_terrain(tmp_path / "patch.npz").heights.shape == (300, 300)
    at_nodes, at_centres = _sim_vs_dem(terrain, _build)
    print(
        f"\n[sim] {patch.source[:40]} patch (centred={centred}): max |sim - DEM| {1000 * at_nodes:.2f} mm at nodes, "
        f"{1000 * at_centres:.2f} mm at cell centres"
    )
    assert at_nodes < 0.01 and at_centres < 0.01


def test_non_square_grid_needs_columns_as_pybullet_rows(patch):
    h = patch.heights[:120, :300]  # 12 m x 30 m
    terrain = Terrain(h, patch.resolution_m, patch.origin_xy)
    at_nodes, at_centres = _sim_vs_dem(terrain, _heightfield)
    assert at_nodes < 0.01 and at_centres < 0.01
