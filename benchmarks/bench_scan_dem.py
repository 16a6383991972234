"""Benchmark: bcts_4 (0.6 M points) -> 0.1 m DEM of its full extent, on one core.

Run: ``python benchmarks/bench_scan_dem.py [path/to/bcts_4.laz] [--resolution 0.1] [--repeat 3]``.
Prints the time of each stage and the total (the target is under 20 s).  BLAS and
OpenMP threads are pinned to one before numpy/open3d load.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

DEFAULT_SCAN = Path(__file__).resolve().parents[1] / ".." / "shared" / "scans" / "bcts_4.laz"
TARGET_S = 20.0


def run_once(path: Path, resolution_m: float) -> dict[str, float]:
    """Seconds per stage of one full build (read, ground, triangulate + grid + far mask + fill, stats)."""
    from xt28_sim.scan.dem_build import DemConfig, build_dem
    from xt28_sim.scan.ground import ground_points
    from xt28_sim.scan.io import read_cloud
    from xt28_sim.scan.patches import patch_stats

    times, t = {}, time.perf_counter()
    cloud = read_cloud(path)
    times["read"], t = time.perf_counter() - t, time.perf_counter()
    ground, _ = ground_points(cloud)
    times["ground"], t = time.perf_counter() - t, time.perf_counter()
    dem = build_dem(ground, DemConfig(resolution_m=resolution_m), crs=cloud.crs)
    times["dem"], t = time.perf_counter() - t, time.perf_counter()
    patch_stats(dem)
    times["stats"] = time.perf_counter() - t
    times["total"] = sum(times.values())
    rows, cols = dem.heights.shape
    print(f"  {len(cloud)} points, {ground.shape[0]} ground -> {rows} x {cols} = {rows * cols / 1e6:.1f} M nodes")
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scan", nargs="?", default=str(DEFAULT_SCAN))
    ap.add_argument("--resolution", type=float, default=0.1)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    path = Path(args.scan)
    if not path.is_file():
        raise SystemExit(f"bench_scan_dem: scan '{path}' not found; pass the path of bcts_4.laz")
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    except (AttributeError, OSError):
        pass
    best: dict[str, float] | None = None
    for i in range(args.repeat):
        times = run_once(path, args.resolution)
        print(f"run {i + 1}: " + ", ".join(f"{k} {v:.2f} s" for k, v in times.items()))
        if best is None or times["total"] < best["total"]:
            best = times
    verdict = "OK" if best["total"] < TARGET_S else "TOO SLOW"
    print(
        f"bcts_4 -> {args.resolution} m DEM, full extent, one core: best {best['total']:.2f} s "
        f"(target < {TARGET_S:.0f} s) {verdict}"
    )


if __name__ == "__main__":
    main()
