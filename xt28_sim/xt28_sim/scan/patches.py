"""Patches of a DEM: cutting, per-patch statistics, candidate windows and their selection.

Statistics (all in the DEM file's ``stats``):

- ``slope_mean_deg``, ``slope_median_deg``, ``slope_p90_deg``, ``slope_max_deg``: terrain
  slope on a ``slope_scale_m`` grid (1 m, the scale of the ground data and of SOURCES.md),
  over the nodes that are not far from ground points.
- ``roughness_m``: std of the residual after removing a Gaussian-smoothed surface
  (sigma ``roughness_sigma_m``): bumps and boulders of a few metres, not hills.
- ``relief_m``: max - min height.
- ``far_fraction``: share of nodes interpolated farther than ``far_m`` from any ground point.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from xt28_sim.dem import Dem
from xt28_sim.errors import ScanError, require


@dataclass(frozen=True)
class StatsConfig:
    """How patch statistics are measured.

    Attributes:
        slope_scale_m: grid step of the slope computation [m].
        roughness_sigma_m: Gaussian sigma of the smoothed surface the roughness is measured against [m].
    """

    slope_scale_m: float = 1.0
    roughness_sigma_m: float = 1.0


@dataclass(frozen=True)
class StatMaps:
    """Per-node maps of a DEM that window statistics are read from.

    Attributes:
        dem: the DEM.
        step: slope grid step in nodes (``slope_scale_m / resolution_m``).
        slope_deg: (ceil(rows/step), ceil(cols/step)) slope [deg] of the nodes ``[::step, ::step]``.
        residual: (rows, cols) heights minus the smoothed surface [m], NaN within 3 sigma of
            the DEM's edge (where the smoothing would see past the data and tilt planes).
        far: (rows, cols) bool far-node mask (all False when the DEM has none).
    """

    dem: Dem
    step: int
    slope_deg: np.ndarray
    residual: np.ndarray
    far: np.ndarray


def stat_maps(dem: Dem, config: StatsConfig = StatsConfig()) -> StatMaps:
    """The slope, residual and far maps of ``dem``."""
    h, res = dem.heights, dem.resolution_m
    step = max(1, int(round(config.slope_scale_m / res)))
    coarse = h[::step, ::step]
    if min(coarse.shape) >= 2:
        gy, gx = np.gradient(coarse, step * res)
        slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    else:
        slope = np.zeros_like(coarse)
    sigma = config.roughness_sigma_m / res
    residual = h - ndimage.gaussian_filter(h, sigma, mode="nearest", truncate=3.0)
    border = int(np.ceil(3.0 * sigma))
    if 2 * border < min(h.shape):
        edge = np.ones(h.shape, bool)
        edge[border : -border or None, border : -border or None] = False
        residual[edge] = np.nan
    far = np.zeros(h.shape, bool) if dem.far_mask is None else np.asarray(dem.far_mask, bool)
    return StatMaps(dem, step, slope, residual, far)


def window_stats(maps: StatMaps, r0: int, c0: int, rows: int, cols: int) -> dict:
    """Statistics (see the module doc) of the node window ``[r0:r0+rows, c0:c0+cols]``."""
    s = maps.step
    h = maps.dem.heights[r0 : r0 + rows, c0 : c0 + cols]
    far = maps.far[r0 : r0 + rows, c0 : c0 + cols]
    near = ~far if not far.all() else np.ones_like(far)
    sr0, sc0 = -(-r0 // s), -(-c0 // s)  # first coarse node inside the window
    sr1, sc1 = -(-(r0 + rows) // s), -(-(c0 + cols) // s)
    slope = maps.slope_deg[sr0:sr1, sc0:sc1]
    far_coarse = maps.far[sr0 * s : sr1 * s : s, sc0 * s : sc1 * s : s]
    if far_coarse.shape == slope.shape and not far_coarse.all():
        slope = slope[~far_coarse]
    slope = slope.ravel()
    res = maps.dem.resolution_m
    return {
        "slope_mean_deg": round(float(slope.mean()), 2),
        "slope_median_deg": round(float(np.median(slope)), 2),
        "slope_p90_deg": round(float(np.percentile(slope, 90)), 2),
        "slope_max_deg": round(float(slope.max()), 2),
        "roughness_m": round(_roughness(maps.residual[r0 : r0 + rows, c0 : c0 + cols], near), 4),
        "relief_m": round(float(h.max() - h.min()), 3),
        "far_fraction": round(float(far.mean()), 4),
        "size_m": [round(cols * res, 3), round(rows * res, 3)],
        "shape": [int(rows), int(cols)],
        "resolution_m": res,
    }


def _roughness(residual: np.ndarray, near: np.ndarray) -> float:
    """Std [m] of the finite residuals of near nodes (of all finite ones if none is near)."""
    finite = np.isfinite(residual)
    use = finite & near if np.any(finite & near) else finite
    return float(residual[use].std()) if np.any(use) else 0.0


def patch_stats(dem: Dem, config: StatsConfig = StatsConfig()) -> dict:
    """Statistics of a whole DEM (see the module doc)."""
    rows, cols = dem.heights.shape
    return window_stats(stat_maps(dem, config), 0, 0, rows, cols)


def node_index(dem: Dem, x: float, y: float) -> tuple[int, int]:
    """(row, col) of the node nearest world x, y [m] (may lie outside the grid)."""
    return (
        int(round((y - dem.origin_xy[1]) / dem.resolution_m)),
        int(round((x - dem.origin_xy[0]) / dem.resolution_m)),
    )


def cut_patch(dem: Dem, x0: float, y0: float, size_m: float, config: StatsConfig = StatsConfig()) -> Dem:
    """The ``size_m`` square of ``dem`` with its lower-left node at (x0, y0) [m], with its statistics.

    ``round(size_m / resolution)`` nodes a side, like the procedural terrains (70 m -> 700 x 700).

    Raises:
        ScanError: the square does not lie inside the DEM.
    """
    n = int(round(size_m / dem.resolution_m))
    r0, c0 = node_index(dem, x0, y0)
    rows, cols = dem.heights.shape
    require(
        n >= 2 and r0 >= 0 and c0 >= 0 and r0 + n <= rows and c0 + n <= cols,
        ScanError,
        f"patch {size_m} m at ({x0:.1f}, {y0:.1f}) does not fit in the DEM "
        f"x {dem.origin_xy[0]:.1f}..{dem.origin_xy[0] + (cols - 1) * dem.resolution_m:.1f}, "
        f"y {dem.origin_xy[1]:.1f}..{dem.origin_xy[1] + (rows - 1) * dem.resolution_m:.1f}; choose a corner inside it",
    )
    return _window_dem(dem, stat_maps(dem, config), r0, c0, n)


def _window_dem(dem: Dem, maps: StatMaps, r0: int, c0: int, n: int) -> Dem:
    far = None if dem.far_mask is None else dem.far_mask[r0 : r0 + n, c0 : c0 + n].copy()
    origin = (
        round(dem.origin_xy[0] + c0 * dem.resolution_m, 6),
        round(dem.origin_xy[1] + r0 * dem.resolution_m, 6),
    )
    return Dem(
        dem.heights[r0 : r0 + n, c0 : c0 + n].copy(),
        dem.resolution_m,
        origin,
        crs=dem.crs,
        source=dem.source,
        stats=window_stats(maps, r0, c0, n, n),
        far_mask=far,
    )


@dataclass(frozen=True)
class Candidate:
    """A square window of a scan's DEM that could become a patch.

    Attributes:
        scan: name of the scan (DEM) it lies in.
        x0, y0: world x, y of its lower-left node [m].
        size_m: side [m].
        r0, c0, n: its node window in the scan's DEM.
        stats: :func:`window_stats` of the window.
    """

    scan: str
    x0: float
    y0: float
    size_m: float
    r0: int
    c0: int
    n: int
    stats: dict = field(compare=False)

    def overlaps(self, other: Candidate) -> bool:
        """True when both lie in the same scan and their squares share area."""
        return (
            self.scan == other.scan
            and self.x0 < other.x0 + other.size_m
            and other.x0 < self.x0 + self.size_m
            and self.y0 < other.y0 + other.size_m
            and other.y0 < self.y0 + self.size_m
        )


def candidates(maps: StatMaps, scan: str, size_m: float, stride_m: float) -> list[Candidate]:
    """Every ``size_m`` window of ``maps.dem`` on a ``stride_m`` lattice, with its statistics."""
    dem = maps.dem
    n = int(round(size_m / dem.resolution_m))
    stride = max(1, int(round(stride_m / dem.resolution_m)))
    rows, cols = dem.heights.shape
    out = []
    for r0 in range(0, rows - n + 1, stride):
        for c0 in range(0, cols - n + 1, stride):
            x0 = round(dem.origin_xy[0] + c0 * dem.resolution_m, 6)
            y0 = round(dem.origin_xy[1] + r0 * dem.resolution_m, 6)
            out.append(Candidate(scan, x0, y0, size_m, r0, c0, n, window_stats(maps, r0, c0, n, n)))
    return out


def pick(
    pool: Sequence[Candidate],
    score: Callable[[Candidate], float],
    taken: Sequence[Candidate] = (),
    max_far_fraction: float = 1.0,
) -> Candidate | None:
    """The lowest-``score`` candidate that overlaps nothing in ``taken`` and is not too far-filled."""
    free = [c for c in pool if c.stats["far_fraction"] <= max_far_fraction and not any(c.overlaps(t) for t in taken)]
    return min(free, key=score) if free else None


def pack(
    pool: Sequence[Candidate], taken: Sequence[Candidate], count: int, max_far_fraction: float = 1.0
) -> list[Candidate]:
    """Up to ``count`` mutually non-overlapping candidates apart from ``taken``.

    Greedy maximum-independent-set: always take the free window that blocks the
    fewest other free windows (ties: fewest far nodes), which packs them tightly.
    """
    chosen: list[Candidate] = []
    free = [c for c in pool if c.stats["far_fraction"] <= max_far_fraction and not any(c.overlaps(t) for t in taken)]
    while free and len(chosen) < count:
        best = min(free, key=lambda c: (sum(c.overlaps(o) for o in free), c.stats["far_fraction"]))
        chosen.append(best)
        free = [c for c in free if not c.overlaps(best)]
    return chosen


def candidate_dem(maps: StatMaps, cand: Candidate) -> Dem:
    """The DEM patch of a candidate window, with its statistics."""
    require(maps.dem is not None, ScanError, "candidate_dem needs the maps of the candidate's scan")
    return _window_dem(maps.dem, maps, cand.r0, cand.c0, cand.n)
