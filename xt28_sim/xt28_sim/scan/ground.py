"""Ground selection: ASPRS class 2 where the scan has it, else a cloth-simulation ground filter.

The filter is CSF (Zhang et al. 2016, the ``cloth-simulation-filter`` package,
``import CSF``): the cloud is turned upside down and a cloth of springs dropped
onto it; the points the settled cloth touches are ground.  Before it runs,
open3d's statistical outlier removal drops isolated returns (a single low
noise point would pull the cloth down) and an optional voxel grid thins dense
clouds.  In dense stands CSF also keeps understory returns a few decimetres
above the ground; a refinement step (one round of progressive TIN
densification) triangulates the lowest CSF point of each ``refine_cell_m``
cell and keeps only the CSF points within ``refine_tolerance_m`` of that TIN.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import QhullError

from xt28_sim.errors import ScanError, require
from xt28_sim.scan.dem_build import one_thread
from xt28_sim.scan.io import PointCloud

GROUND_CLASS = 2  # ASPRS LAS classification "ground"
GroundMode = Literal["auto", "class", "csf"]
GROUND_MODES = ("auto", "class", "csf")


@dataclass(frozen=True)
class GroundConfig:
    """How ground points are chosen.

    Attributes:
        mode: ``"auto"`` = class 2 if the file has class-2 points, else CSF;
            ``"class"`` = class 2 only (error if there is none); ``"csf"`` = always filter.
        cloth_resolution_m: CSF cloth grid spacing [m]; about the ground point spacing.
        rigidness: CSF cloth stiffness, 1 (steep terrain) to 3 (flat).
        class_threshold_m: CSF distance to the cloth under which a point is ground [m].
        iterations: CSF simulation steps.
        time_step: CSF integration step.
        slope_smooth: CSF post-processing for steep slopes.
        outlier_neighbours: neighbours of the statistical outlier removal (0 = off).
        outlier_std_ratio: points farther than mean + ratio * std from their neighbours are dropped.
        voxel_m: voxel down-sampling before CSF [m] (0 = off).
        refine_cell_m: cell of the lowest-point TIN that refines the CSF ground [m] (0 = off).
        refine_tolerance_m: CSF points farther than this from that TIN are dropped [m].
    """

    mode: GroundMode = "auto"
    cloth_resolution_m: float = 0.5
    rigidness: int = 2
    class_threshold_m: float = 0.2
    iterations: int = 500
    time_step: float = 0.65
    slope_smooth: bool = True
    outlier_neighbours: int = 12
    outlier_std_ratio: float = 3.0
    voxel_m: float = 0.0
    refine_cell_m: float = 3.0
    refine_tolerance_m: float = 0.1

    def __post_init__(self) -> None:
        require(self.mode in GROUND_MODES, ScanError, f"ground mode '{self.mode}': expected one of {GROUND_MODES}")
        require(self.cloth_resolution_m > 0, ScanError, f"cloth_resolution_m {self.cloth_resolution_m}: expected > 0 m")
        require(self.rigidness in (1, 2, 3), ScanError, f"CSF rigidness must be 1, 2 or 3, got {self.rigidness}")
        require(self.class_threshold_m > 0, ScanError, f"class_threshold_m must be > 0 m, got {self.class_threshold_m}")
        require(self.voxel_m >= 0, ScanError, f"voxel_m must be >= 0 m (0 = off), got {self.voxel_m}")
        require(self.refine_cell_m >= 0, ScanError, f"refine_cell_m must be >= 0 m (0 = off), got {self.refine_cell_m}")
        require(self.refine_tolerance_m > 0, ScanError, f"refine_tolerance_m {self.refine_tolerance_m}: expected > 0 m")


def ground_points(cloud: PointCloud, config: GroundConfig = GroundConfig()) -> tuple[np.ndarray, str]:
    """The ground returns of ``cloud`` and how they were found.

    Returns:
        ``(xyz, method)``: (M, 3) float64 metres, and ``"class 2"`` or ``"CSF"``.

    Raises:
        ScanError: no ground point could be found (message names the file).
    """
    has_class2 = cloud.classification is not None and bool(np.any(cloud.classification == GROUND_CLASS))
    if config.mode == "class" or (config.mode == "auto" and has_class2):
        require(
            has_class2,
            ScanError,
            f"point cloud '{cloud.path}' has no ground points (classification 2); "
            "use the ground filter (--ground csf) for unclassified scans",
        )
        ground, method = cloud.xyz[cloud.classification == GROUND_CLASS], "class 2"
    else:
        ground, method = csf_ground(cloud.xyz, config, name=cloud.path), "CSF"
    require(
        ground.shape[0] >= 3,
        ScanError,
        f"point cloud '{cloud.path}' has no ground points ({ground.shape[0]} found by {method}); "
        "expected at least 3 ground returns spread over an area",
    )
    return ground, method


def remove_outliers(xyz: np.ndarray, neighbours: int, std_ratio: float) -> np.ndarray:
    """(N, 3) points minus open3d's statistical outliers (unchanged if ``neighbours`` < 1 or too few points)."""
    if neighbours < 1 or xyz.shape[0] <= neighbours:
        return xyz
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    _, keep = pcd.remove_statistical_outlier(nb_neighbors=neighbours, std_ratio=std_ratio)
    return xyz[np.asarray(keep, dtype=np.intp)]


def voxel_downsample(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """(N, 3) points thinned to one (the centroid) per ``voxel_m`` cube; unchanged if ``voxel_m`` is 0."""
    if voxel_m <= 0:
        return xyz
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    return np.asarray(pcd.voxel_down_sample(voxel_m).points, dtype=np.float64)


def csf_ground(xyz: np.ndarray, config: GroundConfig = GroundConfig(), name: str = "cloud") -> np.ndarray:
    """Ground points of an unclassified (N, 3) cloud [m] by the cloth simulation filter."""
    import CSF

    pts = voxel_downsample(xyz, config.voxel_m)
    pts = remove_outliers(pts, config.outlier_neighbours, config.outlier_std_ratio)
    if pts.shape[0] < 3:
        return pts[:0]
    centre = pts.mean(axis=0)  # CSF works in float; keep its numbers small
    csf = CSF.CSF()
    csf.params.bSloopSmooth = config.slope_smooth
    csf.params.cloth_resolution = config.cloth_resolution_m
    csf.params.rigidness = config.rigidness
    csf.params.class_threshold = config.class_threshold_m
    csf.params.interations = config.iterations  # sic: the package's spelling
    csf.params.time_step = config.time_step
    csf.setPointCloud(pts - centre)
    ground, off_ground = CSF.VecInt(), CSF.VecInt()
    try:
        with _quiet_stdout(), one_thread("openmp"):  # CSF prints its progress from C++; one thread: dem_build
            csf.do_filtering(ground, off_ground, False)
    except Exception as exc:
        raise ScanError(f"point cloud '{name}': the CSF ground filter failed: {exc}") from exc
    ground_pts = pts[np.asarray(ground, dtype=np.intp)]
    return refine_ground(ground_pts, config.refine_cell_m, config.refine_tolerance_m)


def lowest_per_cell(xyz: np.ndarray, cell_m: float) -> np.ndarray:
    """(K, 3): the lowest of the (N, 3) points [m] in each ``cell_m`` x ``cell_m`` square."""
    ij = np.floor((xyz[:, :2] - xyz[:, :2].min(axis=0)) / cell_m).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    order = np.lexsort((xyz[:, 2], key))
    sorted_key = key[order]
    first = np.r_[True, sorted_key[1:] != sorted_key[:-1]]
    return xyz[order[first]]


def refine_ground(xyz: np.ndarray, cell_m: float, tolerance_m: float) -> np.ndarray:
    """Ground candidates (N, 3) [m] minus those more than ``tolerance_m`` off the lowest-point TIN.

    The TIN joins the lowest candidate of each ``cell_m`` cell.
    Returns ``xyz`` unchanged if ``cell_m`` is 0 or the TIN cannot be built.
    """
    if cell_m <= 0 or xyz.shape[0] < 4:
        return xyz
    skeleton = lowest_per_cell(xyz, cell_m)
    if skeleton.shape[0] < 3:
        return xyz
    centre = skeleton[:, :2].mean(axis=0)
    with one_thread("blas"):
        try:
            tin = LinearNDInterpolator(skeleton[:, :2] - centre, skeleton[:, 2])
        except (QhullError, ValueError):  # all on a line
            return xyz
        residual = xyz[:, 2] - tin(xyz[:, :2] - centre)
    close = np.isfinite(residual) & (np.abs(residual) <= tolerance_m)
    return xyz[close]  # the skeleton's own points lie on the TIN (residual 0), so they stay


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Send file descriptor 1 to /dev/null for the duration (silences C++ prints)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no real stdout (embedded interpreter)
        yield
        return
    try:
        with open(os.devnull, "wb") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
