"""Builders shared by the scan tests (a plain module: tests/scan has no __init__.py, pytest puts it on sys.path)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

SCANS_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "scans"


def scan_path(name: str) -> Path:
    """Path of a real scan, or skip the test with the reason."""
    path = SCANS_DIR / f"{name}.laz"
    if not path.is_file():
        pytest.skip(f"real scan {name}.laz not found in {SCANS_DIR.resolve()} (the shared/scans folder is absent)")
    return path


def make_las(path: Path, xyz: np.ndarray, classification: np.ndarray | None = None) -> Path:
    """Write a LAS/LAZ file of (N, 3) points [m] (point format 1, 1 cm scale)."""
    import laspy

    header = laspy.LasHeader(point_format=1, version="1.2")
    header.scales = np.array([0.01, 0.01, 0.01])
    header.offsets = np.floor(xyz.min(axis=0)) if len(xyz) else np.zeros(3)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if classification is not None:
        las.classification = classification.astype(np.uint8)
    las.write(str(path))
    return path


def make_plane_points(n: int = 400, seed: int = 0, size_m: float = 20.0, slope: tuple[float, float] = (0.2, -0.1)):
    """(n, 3) random points on the plane z = 5 + a x + b y over a ``size_m`` square [m]."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, size_m, size=(n, 2))
    z = 5.0 + slope[0] * xy[:, 0] + slope[1] * xy[:, 1]
    return np.column_stack([xy, z])


#: the synthetic forest's side [m] and where it lies (a projected CRS's easting/northing, as real scans have)
FOREST_SIZE_M = 60.0
FOREST_OFFSET = np.array([500_000.0, 6_000_000.0, 0.0])


def forest_surface(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The synthetic forest's true ground [m] (local x, y): a 10 % slope, 0.3 m hummocks every ~8 m and a 1 m
    mound of 3 m radius."""
    return (100.0 + 0.1 * x + 0.3 * np.sin(x / 1.3) * np.cos(y / 1.7)
            + 1.0 * np.exp(-((x - 30.0) ** 2 + (y - 25.0) ** 2) / (2 * 3.0**2)))


def write_forest(folder: Path) -> tuple[Path, Path]:
    """A synthetic airborne scan of a forest, ``folder/forest.laz`` with classes (2 ground, 5 vegetation) and
    ``folder/forest_raw.laz`` without: ground on :func:`forest_surface` (~17 points per m^2, 2 cm noise) under 120
    trees 5-20 m tall, crowns 2-4 m across."""
    rng = np.random.default_rng(7)
    n_ground = 60_000  # ~17 points per m^2, an airborne scan's ground density
    gx, gy = rng.uniform(0, FOREST_SIZE_M, (2, n_ground))
    ground = np.c_[gx, gy, forest_surface(gx, gy) + rng.normal(0, 0.02, n_ground)]
    trees = []
    for tx, ty in rng.uniform(3, FOREST_SIZE_M - 3, (120, 2)):
        height, crown = rng.uniform(5, 20), rng.uniform(1, 2)
        n = 300
        r, a = crown * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
        z = forest_surface(np.array([tx]), np.array([ty]))[0] + rng.uniform(1.5, height, n)
        trees.append(np.c_[tx + r * np.cos(a), ty + r * np.sin(a), z])
    vegetation = np.vstack(trees)
    xyz = np.vstack([ground, vegetation]) + FOREST_OFFSET
    classes = np.r_[np.full(len(ground), 2), np.full(len(vegetation), 5)]
    return make_las(folder / "forest.laz", xyz, classes), make_las(folder / "forest_raw.laz", xyz, np.zeros(len(xyz)))
