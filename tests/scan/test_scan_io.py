"""Reading clouds: LAS/LAZ with classification and CRS, PLY/PCD/XYZ through open3d."""

from __future__ import annotations

import numpy as np
import pytest
from scan_helpers import FOREST_OFFSET, make_las, make_plane_points, write_forest

from xt28_sim.errors import ScanError
from xt28_sim.scan.io import read_cloud


def test_real_laz_has_points_classes_and_crs(chablais3, bcts_4):
    assert len(chablais3) == 92_097 and chablais3.crs == "EPSG:2154"
    assert int(np.sum(chablais3.classification == 2)) == 8_047
    assert len(bcts_4) == 591_489 and bcts_4.crs == "EPSG:3005"
    assert bcts_4.xyz.dtype == np.float64 and bcts_4.xyz.shape == (591_489, 3)


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz"])
def test_open3d_formats_round_trip(tmp_path, suffix):
    import open3d as o3d

    pts = make_plane_points(50)
    path = tmp_path / f"cloud{suffix}"
    o3d.io.write_point_cloud(str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)))
    cloud = read_cloud(path)
    assert cloud.classification is None and cloud.crs == ""
    np.testing.assert_allclose(cloud.xyz, pts, atol=1e-5)


def test_las_without_class_codes_reads_as_unclassified(tmp_path):
    pts = make_plane_points(30)
    cloud = read_cloud(make_las(tmp_path / "c.las", pts, np.zeros(30)))
    assert cloud.classification is None and len(cloud) == 30
    np.testing.assert_allclose(cloud.xyz, pts, atol=0.006)


def test_crop_and_drop_classification(chablais3):
    x0, x1, y0, y1 = chablais3.bounds
    part = chablais3.crop(x0, x0 + 20, y0, y0 + 20)
    assert 0 < len(part) < len(chablais3) and part.bounds[1] <= x0 + 20
    assert part.without_classification().classification is None


def test_synthetic_laz_has_its_points_and_classes_and_crops(tmp_path):
    cloud = read_cloud(write_forest(tmp_path)[0])
    assert len(cloud) == 60_000 + 120 * 300 and int(np.sum(cloud.classification == 2)) == 60_000
    x0, y0 = FOREST_OFFSET[:2]
    part = cloud.crop(x0, x0 + 20, y0, y0 + 20)
    assert 0 < len(part) < len(cloud) and part.bounds[1] <= x0 + 20 and part.bounds[3] <= y0 + 20
    assert part.without_classification().classification is None


def test_unsupported_extension_names_the_file(tmp_path):
    bad = tmp_path / "cloud.txt"
    bad.write_text("1 2 3\n")
    with pytest.raises(ScanError, match="cloud.txt.*unsupported extension"):
        read_cloud(bad)
