"""The whole pipeline in one call: point-cloud file -> ground -> DEM (optionally one patch) with stats."""

from __future__ import annotations

from pathlib import Path

from xt28_sim.dem import Dem
from xt28_sim.errors import ScanError, require
from xt28_sim.scan.dem_build import DemConfig, GridSpec, Progress, _quiet, build_dem
from xt28_sim.scan.ground import GroundConfig, ground_points
from xt28_sim.scan.io import PointCloud, read_cloud
from xt28_sim.scan.patches import StatsConfig, patch_stats
from xt28_sim.scan.sources import source_for

DEFAULT_DEM = DemConfig()
DEFAULT_GROUND = GroundConfig()
DEFAULT_STATS = StatsConfig()


def dem_from_cloud(
    cloud: PointCloud,
    dem_config: DemConfig = DEFAULT_DEM,
    ground_config: GroundConfig = DEFAULT_GROUND,
    patch: tuple[float, float, float] | None = None,
    source: str | None = None,
    stats_config: StatsConfig = DEFAULT_STATS,
    progress: Progress = _quiet,
) -> Dem:
    """The DEM of ``cloud``'s ground, over its full extent or the square ``patch`` = (x0, y0, size_m).

    ``patch`` gives the lower-left node (x0, y0) in the cloud's CRS [m] and the side [m]
    (``round(size / resolution)`` nodes a side).  Stats and attribution are filled in.

    Raises:
        ScanError: no ground, or a patch outside the cloud.
    """
    progress(f"selecting ground in {len(cloud)} points ({ground_config.mode})")
    ground, method = ground_points(cloud, ground_config)
    progress(f"{ground.shape[0]} ground points ({method})")
    grid = None
    if patch is not None:
        x0, y0, size = patch
        require(size > 0, ScanError, f"patch size {size} m: expected > 0")
        xmin, xmax, ymin, ymax = cloud.bounds
        require(
            x0 < xmax and y0 < ymax and x0 + size > xmin and y0 + size > ymin,
            ScanError,
            f"patch ({x0}, {y0}, {size} m) lies outside the point cloud '{cloud.path}' "
            f"(x {xmin:.1f}..{xmax:.1f}, y {ymin:.1f}..{ymax:.1f}); give its lower-left corner inside that extent",
        )
        grid = GridSpec.square(x0, y0, size, dem_config.resolution_m)
    dem = build_dem(ground, dem_config, grid, cloud.crs, "", name=f"point cloud '{cloud.path}'", progress=progress)
    dem.source = source if source is not None else source_for(cloud.path)
    stats = patch_stats(dem, stats_config)
    rows, cols = dem.heights.shape
    x0, y0 = dem.origin_xy
    x1, y1 = x0 + (cols - 1) * dem.resolution_m, y0 + (rows - 1) * dem.resolution_m
    inside = (ground[:, 0] >= x0) & (ground[:, 0] <= x1) & (ground[:, 1] >= y0) & (ground[:, 1] <= y1)
    area = max((x1 - x0) * (y1 - y0), 1e-9)
    stats.update(
        {
            "ground_points": int(inside.sum()),
            "ground_density_per_m2": round(float(inside.sum()) / area, 3),
            "ground_method": method,
        }
    )
    dem.stats = stats
    return dem


def dem_from_file(path: str | Path, dem_config: DemConfig = DEFAULT_DEM, **kwargs) -> Dem:
    """:func:`dem_from_cloud` of the file at ``path`` (LAS/LAZ/PLY/PCD/XYZ)."""
    return dem_from_cloud(read_cloud(path), dem_config, **kwargs)
