"""``xt28-dem``: point clouds to simulator DEM files.

Usage::

    xt28-dem build IN.laz OUT.npz [--resolution 0.1] [--patch X0 Y0 SIZE] [--preview OUT.png]
    xt28-dem patches IN.laz OUTDIR --size 70 [--stride 10] [--count 4] [--order rough|steep|typical|packed]
    xt28-dem info FILE.npz|FILE.laz
    xt28-dem ship SCANS_DIR OUTDIR        # regenerate xt28_sim/data/terrains

``--patch`` gives the lower-left corner in the scan's CRS [m] (``xt28-dem info IN.laz``
prints the extent) and the side [m].  Errors print one line naming the input and
exit with status 1; no output file is left behind.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from xt28_sim.dem import load_dem, save_dem
from xt28_sim.errors import ScanError, Xt28SimError, require
from xt28_sim.scan.dem_build import DemConfig
from xt28_sim.scan.ground import GROUND_MODES, GroundConfig
from xt28_sim.scan.io import LAS_SUFFIXES, read_cloud
from xt28_sim.scan.patches import candidate_dem, candidates, pack, stat_maps
from xt28_sim.scan.pipeline import dem_from_cloud
from xt28_sim.scan.preview import write_preview
from xt28_sim.scan.shipset import write_shipped_set

PROG = "xt28-dem"


class _Progress:
    """Progress lines on stderr with the elapsed time."""

    def __init__(self, quiet: bool) -> None:
        self.quiet, self.t0 = quiet, time.perf_counter()

    def __call__(self, message: str) -> None:
        if not self.quiet:
            print(f"{PROG}: [{time.perf_counter() - self.t0:6.1f} s] {message}", file=sys.stderr, flush=True)


def _configs(args: argparse.Namespace) -> tuple[DemConfig, GroundConfig]:
    require(
        np.isfinite(args.resolution) and args.resolution > 0,
        ScanError,
        f"--resolution {args.resolution} (for '{args.input}'): expected a grid spacing > 0 m, e.g. 0.1",
    )
    require(args.far > 0, ScanError, f"--far {args.far} (for '{args.input}'): expected a distance > 0 m, e.g. 2")
    return DemConfig(resolution_m=args.resolution, far_m=args.far, fill=args.fill), GroundConfig(mode=args.ground)


def cmd_build(args: argparse.Namespace, progress: _Progress) -> None:
    dem_cfg, ground_cfg = _configs(args)
    progress(f"reading {args.input}")
    cloud = read_cloud(args.input)
    dem = dem_from_cloud(cloud, dem_cfg, ground_cfg, patch=args.patch, source=args.source, progress=progress)
    if args.preview:
        write_preview(dem, args.preview, title=Path(args.output).stem)
    save_dem(args.output, dem)
    progress(f"wrote {args.output}: {dem.heights.shape[0]} x {dem.heights.shape[1]} at {dem.resolution_m} m")
    print(json.dumps(dem.stats, sort_keys=True))


_ORDERS = {
    "rough": lambda c: -c.stats["roughness_m"],
    "steep": lambda c: -c.stats["slope_mean_deg"],
    "typical": None,  # closest to the median mean slope
    "packed": None,  # tightest non-overlapping packing
}


def cmd_patches(args: argparse.Namespace, progress: _Progress) -> None:
    dem_cfg, ground_cfg = _configs(args)
    require(args.size > 0, ScanError, f"--size {args.size} (for '{args.input}'): expected a patch side > 0 m")
    require(args.count >= 1, ScanError, f"--count {args.count}: expected at least 1 patch")
    progress(f"reading {args.input}")
    cloud = read_cloud(args.input)
    dem = dem_from_cloud(cloud, dem_cfg, ground_cfg, source=args.source, progress=progress)
    maps = stat_maps(dem)
    stem = Path(args.input).stem
    pool = [c for c in candidates(maps, stem, args.size, args.stride) if c.stats["far_fraction"] <= args.max_far]
    require(
        bool(pool),
        ScanError,
        f"point cloud '{args.input}' has no {args.size} m window with at most {args.max_far:.0%} far nodes "
        f"(its DEM is {dem.stats['size_m'][0]:.0f} x {dem.stats['size_m'][1]:.0f} m); "
        "try a smaller --size or larger --max-far",
    )
    if args.order == "packed":
        chosen = pack(pool, [], args.count)
    else:
        if args.order == "typical":
            median = float(np.median([c.stats["slope_mean_deg"] for c in pool]))
            order = lambda c: abs(c.stats["slope_mean_deg"] - median)  # noqa: E731
        else:
            order = _ORDERS[args.order]
        chosen = []
        for c in sorted(pool, key=order):
            if len(chosen) < args.count and not any(c.overlaps(o) for o in chosen):
                chosen.append(c)
    progress(f"chose {len(chosen)} non-overlapping patches of {len(pool)} candidates")
    patches = [candidate_dem(maps, c) for c in chosen]  # all built before anything is written
    out = Path(args.outdir)
    summary = []
    for i, (cand, patch) in enumerate(zip(chosen, patches, strict=True)):
        name = f"{stem}_{i:02d}.npz"
        save_dem(out / name, patch)
        if args.preview:
            write_preview(patch, out / f"{stem}_{i:02d}.png", title=name)
        summary.append({"file": name, "x0": cand.x0, "y0": cand.y0, **patch.stats})
    (out / f"{stem}_patches.json").write_text(json.dumps(summary, indent=1) + "\n")
    progress(f"wrote {len(patches)} patches to {out}")


def cmd_info(args: argparse.Namespace, progress: _Progress) -> None:
    path = Path(args.input)
    if path.suffix.lower() in LAS_SUFFIXES or path.suffix.lower() in (".ply", ".pcd", ".xyz"):
        cloud = read_cloud(path)
        x0, x1, y0, y1 = cloud.bounds
        info = {
            "points": len(cloud),
            "crs": cloud.crs[:80],
            "x": [x0, x1],
            "y": [y0, y1],
            "z": [float(cloud.xyz[:, 2].min()), float(cloud.xyz[:, 2].max())],
        }
        if cloud.classification is not None:
            values, counts = np.unique(cloud.classification, return_counts=True)
            info["classes"] = {int(v): int(n) for v, n in zip(values, counts, strict=True)}
    else:
        dem = load_dem(path)
        rows, cols = dem.heights.shape
        info = {
            "shape": [rows, cols],
            "resolution_m": dem.resolution_m,
            "origin_xy": list(dem.origin_xy),
            "crs": dem.crs,
            "height_range_m": [float(dem.heights.min()), float(dem.heights.max())],
            "far_fraction": None if dem.far_mask is None else float(np.mean(dem.far_mask)),
            "source": dem.source,
            "stats": dem.stats,
        }
    print(json.dumps(_finite_or_null(info), indent=1, allow_nan=False))


def _finite_or_null(value):
    """JSON has no NaN or inf: such numbers (e.g. the slope of an all-far DEM) are printed as null."""
    if isinstance(value, dict):
        return {k: _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_null(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def cmd_ship(args: argparse.Namespace, progress: _Progress) -> None:
    require(Path(args.input).is_dir(), ScanError, f"scans folder '{args.input}' does not exist")
    manifest = write_shipped_set(args.input, args.outdir, progress=progress)
    print(json.dumps({k: v for k, v in manifest.items() if k != "note"}, indent=1))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Point clouds (LAS/LAZ/PLY/PCD/XYZ) to xt28 DEM files.")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress messages")
    sub = p.add_subparsers(dest="command", required=True)

    def dem_options(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--resolution", type=float, default=0.1, help="grid spacing [m] (default 0.1)")
        sp.add_argument("--far", type=float, default=2.0, help="flag nodes farther than this from ground [m]")
        sp.add_argument("--ground", choices=GROUND_MODES, default="auto", help="class 2, CSF filter, or auto")
        sp.add_argument("--fill", choices=("smooth", "nearest"), default="smooth", help="outside-hull fill")
        sp.add_argument("--source", default=None, help="attribution text (default: from the scan's name)")

    b = sub.add_parser("build", help="one DEM file of a cloud (or of one square patch)")
    b.add_argument("input", help="point cloud file")
    b.add_argument("output", help="DEM file to write (.npz)")
    dem_options(b)
    b.add_argument("--patch", nargs=3, type=float, metavar=("X0", "Y0", "SIZE"), help="lower-left corner, side [m]")
    b.add_argument("--preview", help="also write a PNG preview here")
    b.set_defaults(func=cmd_build)

    pa = sub.add_parser("patches", help="cut non-overlapping square patches chosen by their statistics")
    pa.add_argument("input", help="point cloud file")
    pa.add_argument("outdir", help="folder for the patch files")
    dem_options(pa)
    pa.add_argument("--size", type=float, default=70.0, help="patch side [m] (default 70)")
    pa.add_argument("--stride", type=float, default=10.0, help="candidate window step [m]")
    pa.add_argument("--count", type=int, default=4, help="how many patches")
    pa.add_argument("--max-far", type=float, default=0.05, help="largest share of far nodes in a patch")
    pa.add_argument("--order", choices=tuple(_ORDERS), default="packed", help="which windows first")
    pa.add_argument("--preview", action="store_true", help="also write a PNG per patch")
    pa.set_defaults(func=cmd_patches)

    i = sub.add_parser("info", help="describe a DEM file or a point cloud")
    i.add_argument("input")
    i.set_defaults(func=cmd_info)

    s = sub.add_parser("ship", help="regenerate the shipped terrain set from the scans folder")
    s.add_argument("input", help="folder holding bcts_4.laz, bcts_1.laz, chablais3.laz")
    s.add_argument("outdir", help="output folder (xt28_sim/xt28_sim/data/terrains)")
    s.set_defaults(func=cmd_ship)
    for sp in (b, pa, i, s):  # -q also after the command
        sp.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS, help="no progress messages")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``xt28-dem``; returns the exit status (0 ok, 1 bad input, 2 bad usage)."""
    args = _parser().parse_args(argv)
    try:
        args.func(args, _Progress(args.quiet))
    except (Xt28SimError, OSError) as exc:
        message = " ".join(str(exc).split())  # one line, whatever the library put in it
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
