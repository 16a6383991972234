"""Choosing and writing the shipped terrain set: forest route, rough patch, training and evaluation patches.

Every choice is made by statistics on candidate windows (see :mod:`patches`), and
all chosen windows of a scan are mutually non-overlapping, so evaluation (and
route, and rough) terrain is never trained on:

1. route: the ``route_size_m`` window of ``route_scan`` whose mean slope is closest
   to ``route_slope_deg`` (the paper's forest route: 12 deg);
2. rough: the roughest ``patch_size_m`` window of any scan (candidate for the paper's
   "scanned patch with the densest large boulders");
3. eval: in each of ``eval_scans``, the window whose mean slope is closest to that
   scan's median (a typical site);
4. train: the tightest packing of the remaining windows, up to ``train_per_scan`` a scan.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from xt28_sim.dem import Dem, save_dem
from xt28_sim.errors import ScanError, require
from xt28_sim.files import write_atomically
from xt28_sim.scan.dem_build import DemConfig, Progress, _quiet
from xt28_sim.scan.patches import Candidate, StatMaps, candidate_dem, candidates, pack, patch_stats, pick, stat_maps
from xt28_sim.scan.pipeline import dem_from_file
from xt28_sim.scan.sources import SCAN_SOURCES


@dataclass(frozen=True)
class ShipPlan:
    """What the shipped set holds.

    Attributes:
        scans: scan file stems to draw from (``<stem>.laz`` in the scans folder).
        route_scan: the scan the forest route is cut from.
        route_size_m: side of the route patch [m].
        route_slope_deg: target mean slope of the route [deg].
        patch_size_m: side of the training, evaluation and rough patches [m].
        stride_m: lattice step of the candidate windows [m].
        max_far_fraction: windows with more far-interpolated nodes are not used.
        train_per_scan: at most this many training patches per scan.
        eval_scans: one evaluation patch from each.
        build_resolution_m: resolution the DEMs are built and measured at [m].
        store_resolution_m: resolution the files are stored at [m] (a multiple of the build one).
    """

    scans: tuple[str, ...] = ("bcts_4", "bcts_1", "chablais3")
    route_scan: str = "bcts_4"
    route_size_m: float = 80.0
    route_slope_deg: float = 12.0
    patch_size_m: float = 70.0
    stride_m: float = 5.0
    max_far_fraction: float = 0.05
    train_per_scan: int = 3
    eval_scans: tuple[str, ...] = ("bcts_4", "bcts_1")
    build_resolution_m: float = 0.1
    store_resolution_m: float = 0.2


@dataclass
class Selection:
    """The chosen windows by role."""

    route: Candidate
    rough: Candidate
    eval: list[Candidate] = field(default_factory=list)
    train: list[Candidate] = field(default_factory=list)


def select(maps: dict[str, StatMaps], plan: ShipPlan, progress: Progress = _quiet) -> Selection:
    """Choose route, rough, eval and train windows (see the module doc) from each scan's maps."""
    pools = {s: candidates(m, s, plan.patch_size_m, plan.stride_m) for s, m in maps.items()}
    limit = plan.max_far_fraction
    route = pick(
        candidates(maps[plan.route_scan], plan.route_scan, plan.route_size_m, plan.stride_m),
        lambda c: abs(c.stats["slope_mean_deg"] - plan.route_slope_deg),
        max_far_fraction=limit,
    )
    require(route is not None, ScanError, f"scan '{plan.route_scan}' has no {plan.route_size_m} m route window")
    everything = [c for pool in pools.values() for c in pool]
    rough = pick(everything, lambda c: -c.stats["roughness_m"], [route], limit)
    require(rough is not None, ScanError, "no window is left for the rough patch; lower the patch size")
    chosen = Selection(route, rough)
    for scan in plan.eval_scans:
        median = float(np.median([c.stats["slope_mean_deg"] for c in pools[scan]]))
        typical = pick(pools[scan], lambda c, m=median: abs(c.stats["slope_mean_deg"] - m), _taken(chosen), limit)
        if typical is not None:
            chosen.eval.append(typical)
    for scan in plan.scans:
        coarse = [c for c in pools[scan] if _on_lattice(c, 2 * plan.stride_m)] or pools[scan]
        chosen.train.extend(pack(coarse, _taken(chosen), plan.train_per_scan, limit))
    progress(f"selected route, rough, {len(chosen.eval)} eval and {len(chosen.train)} train patches")
    return chosen


def _taken(sel: Selection) -> list[Candidate]:
    return [sel.route, sel.rough, *sel.eval, *sel.train]


def _on_lattice(c: Candidate, stride_m: float) -> bool:
    step = int(round(stride_m / (c.size_m / c.n)))
    return c.r0 % step == 0 and c.c0 % step == 0


def _stored(maps: StatMaps, cand: Candidate, plan: ShipPlan) -> Dem:
    dem = candidate_dem(maps, cand)
    k = max(1, int(round(plan.store_resolution_m / dem.resolution_m)))
    far = None if dem.far_mask is None else dem.far_mask[::k, ::k].copy()
    stored = Dem(dem.heights[::k, ::k].copy(), dem.resolution_m * k, dem.origin_xy, dem.crs, dem.source, {}, far)
    stored.stats = {**patch_stats(stored), "scan": cand.scan, "built_at_m": dem.resolution_m}
    return stored


def write_shipped_set(
    scans_dir: str | Path, out_dir: str | Path, plan: ShipPlan = ShipPlan(), progress: Progress = _quiet
) -> dict:
    """Build the DEMs of ``plan.scans``, choose the patches and write them, ``manifest.json`` and ATTRIBUTION.md.

    Everything is computed before the first file is written.  Returns the manifest.
    """
    scans_dir, out_dir = Path(scans_dir), Path(out_dir)
    maps = {}
    for scan in plan.scans:
        progress(f"building the {plan.build_resolution_m} m DEM of {scan}")
        dem = dem_from_file(scans_dir / f"{scan}.laz", DemConfig(resolution_m=plan.build_resolution_m))
        maps[scan] = stat_maps(dem)
    sel = select(maps, plan, progress)
    files: dict[str, Dem] = {"forest_route": _stored(maps[sel.route.scan], sel.route, plan)}
    files[f"rough_{sel.rough.scan}"] = _stored(maps[sel.rough.scan], sel.rough, plan)
    roles: dict = {"route": "forest_route", "rough": f"rough_{sel.rough.scan}", "eval": [], "train": []}
    for role in ("eval", "train"):
        for cand in getattr(sel, role):
            name = f"{role}_{cand.scan}_{sum(n.startswith(f'{role}_{cand.scan}_') for n in files):02d}"
            files[name] = _stored(maps[cand.scan], cand, plan)
            roles[role].append(name)

    def entry(name: str) -> dict:
        d = files[name]
        return {"file": f"{name}.npz", "origin_xy": list(d.origin_xy), "crs": d.crs, "stats": d.stats}

    manifest = {
        "route": entry(roles["route"]),
        "rough": entry(roles["rough"]),
        "eval": [entry(n) for n in roles["eval"]],
        "train": [entry(n) for n in roles["train"]],
        "note": (
            f"Chosen by xt28-dem ship: route = {plan.route_size_m:g} m window of {plan.route_scan} with mean slope "
            f"closest to {plan.route_slope_deg:g} deg; rough = roughest {plan.patch_size_m:g} m window; eval = "
            "typical-slope window per scan; train = packed remaining windows; no two overlap. "
            f"Built at {plan.build_resolution_m:g} m, stored at {plan.store_resolution_m:g} m "
            "(load_shipped resamples to 0.1 m)."
        ),
    }
    for name, dem in files.items():
        progress(f"writing {name}.npz")
        save_dem(out_dir / f"{name}.npz", dem).chmod(0o644)
    _write_text(out_dir / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    _write_text(out_dir / "ATTRIBUTION.md", attribution_text(plan.scans))
    return manifest


def attribution_text(scans: tuple[str, ...]) -> str:
    """ATTRIBUTION.md of the shipped terrains."""
    lines = [
        "# Attribution of the shipped terrains",
        "",
        "The DEM files here are derived (ground returns, class 2 -> Delaunay triangulation -> regular grid)",
        "from third-party airborne laser scans. Each file's `source` field repeats its line below.",
        "",
    ]
    lines += [f"- `{s}`: {SCAN_SOURCES.get(s, s)}" for s in scans]
    return "\n".join(lines) + "\n"


def _write_text(path: Path, text: str) -> None:
    write_atomically(path, lambda f: f.write(text), binary=False)
