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
