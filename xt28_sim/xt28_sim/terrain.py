"""Terrains as regular height grids: procedural generators, boulders, and DEMs.

A :class:`Terrain` is a height grid ``heights[row, col]`` (metres), rows along
+y and columns along +x, with cell spacing ``resolution_m`` and the world x, y
of sample ``[0, 0]`` in ``origin_xy``.  The simulator turns it into a PyBullet
height field (see :mod:`xt28_sim.world`); the sensors sample it with bilinear
interpolation.  Boulders are semi-ellipsoids kept apart from the grid (they
become separate convex bodies in the physics and are rasterised into the grid
the height-map sensor reads), so they can move between episodes cheaply.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from xt28_sim.errors import TerrainError, require
from xt28_sim.perlin import perlin

TERRAIN_SIZE_M = 70.0  # [P III-C] 70 m x 70 m
TERRAIN_RESOLUTION_M = 0.1  # [P III-C] 700 x 700
MAX_HEIGHT_RANGE_M = 5.0  # [P III-C] height difference within a terrain
BOULDER_SIZE_RANGE_M = (0.5, 3.5)  # [P III-C] semi-ellipsoids across
BOULDER_HEIGHT_RANGE_M = (0.25, 1.75)  # [P III-C] semi-ellipsoids tall


@dataclass
class Terrain:
    """A height grid.

    Attributes:
        heights: (rows, cols) float64, metres; rows along +y, columns along +x.
        resolution_m: grid spacing [m], > 0.
        origin_xy: world (x, y) of ``heights[0, 0]`` [m].
        name: a label for logs and figures.
        source: attribution for terrains derived from third-party data.
    """

    heights: np.ndarray
    resolution_m: float = TERRAIN_RESOLUTION_M
    origin_xy: tuple[float, float] | None = None
    name: str = "terrain"
    source: str = ""
    boulders: list["Boulder"] = field(default_factory=list)

    def __post_init__(self) -> None:
        h = np.asarray(self.heights)
        require(
            h.ndim == 2 and h.shape[0] >= 2 and h.shape[1] >= 2,
            TerrainError,
            f"terrain '{self.name}': heights must be a 2-D array of at least 2 x 2 samples, got shape {h.shape}",
        )
        require(
            np.issubdtype(h.dtype, np.number),
            TerrainError,
            f"terrain '{self.name}': heights must be numeric, got dtype {h.dtype}",
        )
        require(
            bool(np.all(np.isfinite(h))),
            TerrainError,
            f"terrain '{self.name}': heights contain {int(np.sum(~np.isfinite(h)))} NaN/inf values; "
            "fill holes before simulating",
        )
        require(
            np.isfinite(self.resolution_m) and self.resolution_m > 0,
            TerrainError,
            f"terrain '{self.name}': resolution_m must be a positive number of metres, got {self.resolution_m}",
        )
        self.heights = h.astype(np.float64)
        if self.origin_xy is None:  # centred on the world origin
            rows, cols = self.heights.shape
            self.origin_xy = (-(cols - 1) * self.resolution_m / 2.0, -(rows - 1) * self.resolution_m / 2.0)
        self.origin_xy = (float(self.origin_xy[0]), float(self.origin_xy[1]))

    # ---- geometry ------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the sample grid [m]."""
        rows, cols = self.heights.shape
        x0, y0 = self.origin_xy
        return (x0, x0 + (cols - 1) * self.resolution_m, y0, y0 + (rows - 1) * self.resolution_m)

    @property
    def centre_xy(self) -> tuple[float, float]:
        x0, x1, y0, y1 = self.extent
        return (0.5 * (x0 + x1), 0.5 * (y0 + y1))

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Bilinearly interpolated height [m] at world x, y (clamped to the grid's edge)."""
        rows, cols = self.heights.shape
        fx = np.minimum(np.maximum((np.asarray(x, dtype=float) - self.origin_xy[0]) / self.resolution_m, 0.0),
                        cols - 1.000001)
        fy = np.minimum(np.maximum((np.asarray(y, dtype=float) - self.origin_xy[1]) / self.resolution_m, 0.0),
                        rows - 1.000001)
        ix, iy = fx.astype(np.intp), fy.astype(np.intp)
        tx, ty = fx - ix, fy - iy
        sx = 1 - tx
        # the four corners by flat index into the (contiguous) grid: the same values as h[iy, ix] etc.
        flat = self._flat_heights()
        k = iy * cols + ix
        h00, h01 = flat.take(k), flat.take(k + 1)
        k += cols
        h10, h11 = flat.take(k), flat.take(k + 1)
        return (h00 * sx + h01 * tx) * (1 - ty) + (h10 * sx + h11 * tx) * ty

    def _flat_heights(self) -> np.ndarray:
        """``heights`` as one contiguous row (a view; rebuilt when ``heights`` is replaced)."""
        cached = self.__dict__.get("_flat")
        if cached is None or cached[0] is not self.heights:
            cached = (self.heights, np.ascontiguousarray(self.heights).reshape(-1))
            self.__dict__["_flat"] = cached
        return cached[1]

    def with_boulders(self, boulders: list["Boulder"]) -> "Terrain":
        """A copy whose grid also holds ``boulders`` (rasterised), and which lists them with its own."""
        heights = self.heights.copy()
        for b in boulders:
            b.rasterise(heights, self.resolution_m, self.origin_xy)
        return Terrain(
            heights, self.resolution_m, self.origin_xy, self.name, self.source, [*self.boulders, *boulders]
        )


# ---------------------------------------------------------------------------
# Boulders: semi-ellipsoids.
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Boulder:
    """A semi-ellipsoid boulder on the ground.

    Attributes:
        x, y: centre [m].
        semi_a, semi_b: horizontal semi-axes [m] (along its yaw, across).
        height: top above ``base_z`` [m].
        yaw: orientation of ``semi_a`` [rad].
        base_z: height of its base plane [m] (the lowest ground under it, so it sits on the terrain).
    """

    x: float
    y: float
    semi_a: float
    semi_b: float
    height: float
    yaw: float
    base_z: float

    def surface(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the boulder's surface at x, y; -inf outside its footprint."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = x - self.x, y - self.y
        u = (c * dx + s * dy) / self.semi_a
        v = (-s * dx + c * dy) / self.semi_b
        q = 1.0 - u * u - v * v
        return np.where(q > 0, self.base_z + self.height * np.sqrt(np.clip(q, 0, None)), -np.inf)

    def rasterise(self, heights: np.ndarray, resolution_m: float, origin_xy: tuple[float, float]) -> None:
        """Raise ``heights`` in place to the boulder's surface inside its footprint."""
        r = max(self.semi_a, self.semi_b)
        rows, cols = heights.shape
        c0 = max(int((self.x - r - origin_xy[0]) / resolution_m), 0)
        c1 = min(int((self.x + r - origin_xy[0]) / resolution_m) + 2, cols)
        r0 = max(int((self.y - r - origin_xy[1]) / resolution_m), 0)
        r1 = min(int((self.y + r - origin_xy[1]) / resolution_m) + 2, rows)
        if c0 >= c1 or r0 >= r1:
            return
        xs = origin_xy[0] + resolution_m * np.arange(c0, c1)
        ys = origin_xy[1] + resolution_m * np.arange(r0, r1)
        X, Y = np.meshgrid(xs, ys)
        window = heights[r0:r1, c0:c1]
        np.maximum(window, self.surface(X, Y), out=window)

    def mesh_vertices(self, n_around: int = 16, n_up: int = 5, sink_m: float = 0.5) -> np.ndarray:
        """Vertices (N, 3) of the convex semi-ellipsoid, relative to (x, y, base_z), yaw applied.

        A ring ``sink_m`` below the base closes the hull under ground, so that
        the boulder has no gap where the terrain dips under its rim.
        """
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        verts = []
        for k in range(n_up + 1):
            elev = 0.5 * math.pi * k / n_up
            ring_r, z = math.cos(elev), self.height * math.sin(elev)
            count = 1 if k == n_up else n_around
            for m in range(count):
                az = 2.0 * math.pi * m / n_around
                u, v = self.semi_a * ring_r * math.cos(az), self.semi_b * ring_r * math.sin(az)
                verts.append((c * u - s * v, s * u + c * v, z))
        for m in range(n_around):
            az = 2.0 * math.pi * m / n_around
            u, v = self.semi_a * math.cos(az), self.semi_b * math.sin(az)
            verts.append((c * u - s * v, s * u + c * v, -sink_m))
        return np.asarray(verts)

    @staticmethod
    def mesh_triangles(n_around: int = 16, n_up: int = 5) -> np.ndarray:
        """Triangles (M, 3) over :meth:`mesh_vertices`' vertices, counter-clockwise seen from outside.

        Vertex order: ``n_up`` rings of ``n_around`` (azimuth counter-clockwise seen
        from above, ring 0 at the base), the top, the sunken ring.  The surface is
        closed: M = 2 N - 4 for N vertices.
        """
        n = n_around
        top = n_up * n
        sunk = top + 1

        def ring(k: int, m: int) -> int:
            return k * n + m % n

        tris = []
        for m in range(n):
            for k in range(n_up - 1):  # the sides, ring k up to ring k + 1
                lower, upper = (ring(k, m), ring(k, m + 1)), (ring(k + 1, m), ring(k + 1, m + 1))
                tris += [(lower[0], lower[1], upper[1]), (lower[0], upper[1], upper[0])]
            tris.append((ring(n_up - 1, m), ring(n_up - 1, m + 1), top))  # the cap
            b0, b1 = sunk + m, sunk + (m + 1) % n  # the skirt down to the sunken ring
            tris += [(b0, b1, ring(0, m + 1)), (b0, ring(0, m + 1), ring(0, m))]
        tris += [(sunk, sunk + m + 1, sunk + m) for m in range(1, n - 1)]  # the bottom, seen from below
        return np.asarray(tris, dtype=np.int64)


def sample_boulder(
    rng: np.random.Generator,
    x: float,
    y: float,
    base: Terrain,
    size_range_m: tuple[float, float] = BOULDER_SIZE_RANGE_M,
    height_range_m: tuple[float, float] = BOULDER_HEIGHT_RANGE_M,
) -> Boulder:
    """A boulder at x, y with random size (across, in ``size_range_m``), height and yaw, seated on ``base``."""
    a = 0.5 * rng.uniform(*size_range_m)
    b = 0.5 * rng.uniform(*size_range_m)
    height = rng.uniform(*height_range_m)
    yaw = rng.uniform(0.0, math.pi)
    r = max(a, b)
    ring = np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False)
    under = base.height_at(x + r * np.cos(ring), y + r * np.sin(ring))
    base_z = float(min(under.min(), base.height_at(x, y)))
    return Boulder(float(x), float(y), a, b, float(height), float(yaw), base_z)


def boulders_between(
    rng: np.random.Generator,
    base: Terrain,
    start_xy: tuple[float, float],
    target_xy: tuple[float, float],
    count: int,
    size_range_m: tuple[float, float] = BOULDER_SIZE_RANGE_M,
    height_range_m: tuple[float, float] = BOULDER_HEIGHT_RANGE_M,
    lateral_m: float = 4.0,
    keep_clear_m: float = 3.0,
) -> list[Boulder]:
    """``count`` boulders placed at random between start and target (the curriculum's lessons 2-3).

    Positions are uniform along the segment (keeping ``keep_clear_m`` free around
    start and target, where the vehicle stands or must stop) and uniform within
    +-``lateral_m`` across it.
    """
    sx, sy = start_xy
    tx, ty = target_xy
    length = math.hypot(tx - sx, ty - sy)
    ux, uy = ((tx - sx) / length, (ty - sy) / length) if length > 0 else (1.0, 0.0)
    out = []
    for _ in range(count):
        lo = min(keep_clear_m + 2.0, 0.5 * length)
        along = rng.uniform(lo, max(lo, length - keep_clear_m))
        across = rng.uniform(-lateral_m, lateral_m)
        x, y = sx + ux * along - uy * across, sy + uy * along + ux * across
        out.append(sample_boulder(rng, x, y, base, size_range_m, height_range_m))
    return out


# ---------------------------------------------------------------------------
# Generators.
# ---------------------------------------------------------------------------
def _grid(size_m: float, resolution_m: float) -> tuple[np.ndarray, np.ndarray]:
    require(resolution_m > 0, TerrainError, f"resolution_m must be > 0 m, got {resolution_m}")
    require(size_m > resolution_m, TerrainError, f"size_m must exceed the resolution, got {size_m}")
    n = int(round(size_m / resolution_m))
    axis = (np.arange(n) - (n - 1) / 2.0) * resolution_m
    return np.meshgrid(axis, axis)


def cap_height_range(heights: np.ndarray, max_range_m: float = MAX_HEIGHT_RANGE_M) -> np.ndarray:
    """Scale heights about their mean so that max - min <= ``max_range_m`` [P III-C]."""
    span = float(heights.max() - heights.min())
    if span <= max_range_m:
        return heights
    mean = heights.mean()
    return mean + (heights - mean) * (max_range_m / span)


def perlin_terrain(
    rng: np.random.Generator,
    amplitude_m: float,
    wavelength_m: float,
    octaves: int = 4,
    persistence: float = 0.5,
    size_m: float = TERRAIN_SIZE_M,
    resolution_m: float = TERRAIN_RESOLUTION_M,
    name: str = "perlin",
) -> Terrain:
    """Perlin-noise terrain: peak height ``amplitude_m`` at wavelength ``wavelength_m``, range capped to 5 m."""
    n = int(round(size_m / resolution_m))
    z = amplitude_m * perlin((n, n), wavelength_m / resolution_m, rng, octaves, persistence)
    return Terrain(cap_height_range(z), resolution_m, name=name)


def plane_terrain(
    incline_deg: float,
    uphill_heading_rad: float = 0.0,
    size_m: float = TERRAIN_SIZE_M,
    resolution_m: float = TERRAIN_RESOLUTION_M,
) -> Terrain:
    """A perfectly even plane inclined ``incline_deg``, rising towards ``uphill_heading_rad``.

    (The 5 m range cap does not apply: the paper's 18 and 27 deg test planes are not capped.)
    """
    require(
        -89.0 < incline_deg < 89.0, TerrainError, f"incline_deg must be in (-89, 89) degrees, got {incline_deg}"
    )
    X, Y = _grid(size_m, resolution_m)
    slope = math.tan(math.radians(incline_deg))
    z = slope * (X * math.cos(uphill_heading_rad) + Y * math.sin(uphill_heading_rad))
    return Terrain(z, resolution_m, name=f"plane_{incline_deg:g}deg")


def gaussian_bump_terrain(
    height_m: float = 1.0,
    sigma_m: float = 2.0,
    centre_xy: tuple[float, float] = (0.0, 0.0),
    size_m: float = TERRAIN_SIZE_M,
    resolution_m: float = TERRAIN_RESOLUTION_M,
) -> Terrain:
    """Flat ground with one Gaussian bump ``height_m`` tall [P VI: 1 m]; ``sigma_m`` is our choice."""
    X, Y = _grid(size_m, resolution_m)
    r2 = (X - centre_xy[0]) ** 2 + (Y - centre_xy[1]) ** 2
    return Terrain(height_m * np.exp(-0.5 * r2 / sigma_m**2), resolution_m, name=f"bump_{height_m:g}m")


def flat_terrain(size_m: float = TERRAIN_SIZE_M, resolution_m: float = TERRAIN_RESOLUTION_M) -> Terrain:
    X, _ = _grid(size_m, resolution_m)
    return Terrain(np.zeros_like(X), resolution_m, name="flat")
