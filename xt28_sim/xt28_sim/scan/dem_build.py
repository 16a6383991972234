"""Ground points -> regular DEM by piecewise-planar interpolation over a Delaunay triangulation.

As in the reference paper (Sec. III-C), the ground returns are triangulated in
x, y and every grid node takes the height of the plane of the triangle it lies
in (barycentric interpolation).  Nodes outside the triangulation's convex hull
take the height of the nearest interpolated node, blended into a Gaussian-
smoothed version of that fill farther out (no cliffs, no streaks).  Nodes more
than ``far_m`` from every ground point are flagged in ``far_mask``: the DEM
there is a guess across a gap in the data.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import ndimage
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import Delaunay, QhullError, cKDTree

from xt28_sim.dem import Dem
from xt28_sim.errors import ScanError, require

FillMode = Literal["nearest", "smooth"]
Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


@dataclass(frozen=True)
class DemConfig:
    """How the DEM grid is built.

    Attributes:
        resolution_m: grid spacing [m], > 0.
        far_m: nodes farther than this from every ground point are flagged far [m].
        fill: outside the hull, ``"nearest"`` interpolated node or ``"smooth"`` (nearest
            blended into its Gaussian smoothing with distance from the hull).
        fill_smooth_m: Gaussian sigma of the ``"smooth"`` fill [m].
        dedupe_m: ground points whose x, y agree to this tolerance are merged (mean z) [m].
    """

    resolution_m: float = 0.1
    far_m: float = 2.0
    fill: FillMode = "smooth"
    fill_smooth_m: float = 2.0
    dedupe_m: float = 0.005

    def __post_init__(self) -> None:
        require(
            math.isfinite(self.resolution_m) and self.resolution_m > 0,
            ScanError,
            f"resolution {self.resolution_m} m: expected a DEM grid spacing > 0 m (e.g. 0.1)",
        )
        require(self.far_m > 0, ScanError, f"far_m {self.far_m}: expected a distance > 0 m (e.g. 2.0)")
        require(self.fill in ("nearest", "smooth"), ScanError, f"fill '{self.fill}': expected 'nearest' or 'smooth'")
        require(self.fill_smooth_m > 0, ScanError, f"fill_smooth_m must be > 0 m, got {self.fill_smooth_m}")
        require(self.dedupe_m > 0, ScanError, f"dedupe_m must be > 0 m, got {self.dedupe_m}")


@dataclass(frozen=True)
class GridSpec:
    """A regular grid of nodes: ``x = origin_x + col * resolution``, ``y = origin_y + row * resolution``.

    Attributes:
        origin_xy: x, y of node [0, 0] [m].
        shape: (rows, cols).
        resolution_m: spacing [m].
    """

    origin_xy: tuple[float, float]
    shape: tuple[int, int]
    resolution_m: float

    @staticmethod
    def covering(bounds: tuple[float, float, float, float], resolution_m: float) -> GridSpec:
        """The grid aligned to multiples of ``resolution_m`` that covers (x_min, x_max, y_min, y_max)."""
        x0 = round(math.floor(bounds[0] / resolution_m) * resolution_m, 6)
        y0 = round(math.floor(bounds[2] / resolution_m) * resolution_m, 6)
        cols = int(math.ceil((bounds[1] - x0) / resolution_m - 1e-9)) + 1
        rows = int(math.ceil((bounds[3] - y0) / resolution_m - 1e-9)) + 1
        return GridSpec((x0, y0), (max(rows, 2), max(cols, 2)), resolution_m)

    @staticmethod
    def square(x0: float, y0: float, size_m: float, resolution_m: float) -> GridSpec:
        """``round(size / resolution)`` nodes a side from corner (x0, y0), like the procedural terrains (700 x 700)."""
        n = int(round(size_m / resolution_m))
        require(n >= 2, ScanError, f"patch size {size_m} m: expected at least two grid spacings ({resolution_m} m)")
        return GridSpec((float(x0), float(y0)), (n, n), resolution_m)

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """(cols,) x and (rows,) y of the nodes [m]."""
        rows, cols = self.shape
        return (
            self.origin_xy[0] + self.resolution_m * np.arange(cols),
            self.origin_xy[1] + self.resolution_m * np.arange(rows),
        )


def dedupe_xy(points: np.ndarray, tolerance_m: float) -> np.ndarray:
    """(N, 3) points with those sharing x, y (within ``tolerance_m``) merged into one at their mean z.

    Duplicate x, y with different z would make the triangulation degenerate.
    """
    keys = np.floor(points[:, :2] / tolerance_m).astype(np.int64)
    _, first, inverse, counts = np.unique(keys, axis=0, return_index=True, return_inverse=True, return_counts=True)
    if counts.max(initial=1) == 1:
        return points
    inverse = inverse.ravel()
    z = np.bincount(inverse, weights=points[:, 2]) / counts
    return np.column_stack([points[first, 0], points[first, 1], z])


@dataclass(frozen=True)
class Triangulation:
    """A Delaunay triangulation of ground points, in x, y relative to ``offset_xy`` (keeps qhull's numbers small).

    Attributes:
        tri: the scipy triangulation of the shifted x, y.
        z: (N,) heights of its vertices [m].
        offset_xy: the x, y subtracted before triangulating [m].
    """

    tri: Delaunay
    z: np.ndarray
    offset_xy: tuple[float, float]


def triangulate(ground: np.ndarray, name: str = "ground") -> Triangulation:
    """Delaunay triangulation of (N, 3) ground points [m] in x, y.

    Raises:
        ScanError: fewer than 3 points or all on a line.
    """
    require(ground.shape[0] >= 3, ScanError, f"{name}: {ground.shape[0]} ground points; need at least 3 to triangulate")
    centre = ground[:, :2].mean(axis=0)
    try:
        tri = Delaunay(ground[:, :2] - centre)
    except (QhullError, ValueError) as exc:
        raise ScanError(f"{name}: the ground points cannot be triangulated (all on a line?): {exc}") from exc
    return Triangulation(tri, ground[:, 2].copy(), (float(centre[0]), float(centre[1])))


@contextlib.contextmanager
def one_thread(api: str = "blas") -> Iterator[None]:
    """Within: every thread pool of ``api`` loaded ("blas": numpy's and scipy's OpenBLAS; "openmp": e.g. the
    CSF filter's libgomp) on one thread; the caller's thread counts come back afterwards.

    scipy's barycentric transforms of a triangulation (``LinearNDInterpolator``) make one tiny LAPACK call per
    triangle, which OpenBLAS's threads slow by orders of magnitude on busy cores; CSF's OpenMP sums depend on the
    threads' order, so on one thread a scan gives the same ground every run (measurements: docs/scans.md).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, user_api=api):
        yield


def interpolate_grid(tri: Triangulation, grid: GridSpec, chunk_rows: int = 512) -> np.ndarray:
    """Piecewise-planar heights (rows, cols) [m] at the grid nodes; NaN outside the hull."""
    xs, ys = grid.axes()
    out = np.empty(grid.shape)
    xs = xs - tri.offset_xy[0]
    with one_thread("blas"):
        interp = LinearNDInterpolator(tri.tri, tri.z)
        for r0 in range(0, grid.shape[0], chunk_rows):
            yy = ys[r0 : r0 + chunk_rows] - tri.offset_xy[1]
            X, Y = np.meshgrid(xs, yy)
            out[r0 : r0 + len(yy)] = interp(X, Y)
    return out


def far_mask(ground_xy: np.ndarray, grid: GridSpec, far_m: float) -> np.ndarray:
    """(rows, cols) bool: nodes with no ground point within ``far_m`` [m] (cKDTree)."""
    xs, ys = grid.axes()
    tree = cKDTree(ground_xy)
    out = np.empty(grid.shape, dtype=bool)
    for r0 in range(0, grid.shape[0], 512):
        X, Y = np.meshgrid(xs, ys[r0 : r0 + 512])
        d, _ = tree.query(np.column_stack([X.ravel(), Y.ravel()]), distance_upper_bound=far_m)
        out[r0 : r0 + X.shape[0]] = np.isinf(d).reshape(X.shape)
    return out


def fill_outside(heights: np.ndarray, resolution_m: float, config: DemConfig) -> np.ndarray:
    """``heights`` with its NaN nodes (outside the hull) filled; see :class:`DemConfig` ``fill``."""
    holes = np.isnan(heights)
    if not holes.any():
        return heights
    require(
        not holes.all(), ScanError, "the DEM grid does not overlap the ground points; choose a patch inside the scan"
    )
    dist, (ri, ci) = ndimage.distance_transform_edt(holes, return_indices=True)
    filled = heights[ri, ci]
    if config.fill == "smooth":
        sigma = config.fill_smooth_m / resolution_m
        smooth = ndimage.gaussian_filter(filled, sigma, mode="nearest")
        w = np.clip(dist * resolution_m / (2.0 * config.fill_smooth_m), 0.0, 1.0)
        filled = np.where(holes, (1.0 - w) * filled + w * smooth, heights)
    return filled


def build_dem(
    ground: np.ndarray,
    config: DemConfig = DemConfig(),
    grid: GridSpec | None = None,
    crs: str = "",
    source: str = "",
    name: str = "ground",
    progress: Progress = _quiet,
) -> Dem:
    """A DEM of (N, 3) ground points [m] on ``grid`` (default: the grid covering the points).

    Returns:
        :class:`~xt28_sim.dem.Dem` with heights (rows, cols) float64 [m], ``far_mask`` and empty stats.
    """
    pts = dedupe_xy(np.asarray(ground, dtype=np.float64), config.dedupe_m)
    if grid is None:
        lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
        grid = GridSpec.covering((lo[0], hi[0], lo[1], hi[1]), config.resolution_m)
    progress(f"triangulating {pts.shape[0]} ground points")
    tri = triangulate(pts, name)
    progress(f"interpolating a {grid.shape[0]} x {grid.shape[1]} grid at {grid.resolution_m} m")
    heights = interpolate_grid(tri, grid)
    progress(f"flagging nodes farther than {config.far_m} m from ground points")
    far = far_mask(pts[:, :2], grid, config.far_m)
    heights = fill_outside(heights, grid.resolution_m, config)
    return Dem(heights, grid.resolution_m, grid.origin_xy, crs=crs, source=source, far_mask=far)
