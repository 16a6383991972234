"""Which targets of the boulders experiment have an impassable boulder in their final approach, and how each
episode ended there: the counts behind the README's account of the experiment's failures.

    python scripts/boulder_approaches.py [EPISODES_CSV ...] [--terrain-seed 3]

EPISODES_CSV: the ``episodes.csv`` of ``xt28-experiments run boulders`` (default: the committed results of the
classical controller and of the shipped policy, ``docs/results/boulders/*/episodes.csv``); it gives each episode's
target pose and how it ended.  The terrain is the experiment's (``boulders:3``) unless ``--terrain-seed`` says
otherwise.

A target's final approach is the vehicle's outline standing straight at the target pose: from its nose 2.1 m
ahead of the reference point to the rear frame's end 7.8 m behind it, 1.45 m either side of the target line (half
the real machine's 2.9 m over the tyres).  A boulder blocks it when it is taller than the frames' ground clearance
(0.78 m: the vehicle cannot pass over it) and a point of its cross-section at that height (the semi-ellipsoid's
footprint scaled by sqrt(1 - (clearance / height)^2)) lies in that outline.  A blocked target is not unreachable:
with the frames bent at the articulation joints the vehicle can stand at the target pose with its rear frames beside
such a boulder, arriving on a curve.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections import Counter
from pathlib import Path

import numpy as np

from xt28_sim import constants, episode

#: the vehicle's outline standing straight at the target, in the target's frame [m]: along (rear frame's end, nose)
OUTLINE_ALONG_M = (constants.FRAME_BOX_M["rear"][0] - constants.REFERENCE_X_M,
                   constants.FRAME_BOX_M["front"][1] - constants.REFERENCE_X_M)
#: ... and its half width [m]: half the real machine's width over the tyres (constants.TRACK_WIDTH_M's note)
OUTLINE_HALF_WIDTH_M = 1.45
DEFAULT_RESULTS = ("docs/results/boulders/classical/episodes.csv", "docs/results/boulders/policy/episodes.csv")


def _section(b, at_m: float, rings: int = 6, points: int = 36) -> np.ndarray:
    """(n, 2) points of a boulder's cross-section ``at_m`` above its base, its outline and inside, in the world [m]
    (the semi-ellipsoid's footprint scaled by sqrt(1 - (at / height)^2))."""
    scale = math.sqrt(max(0.0, 1.0 - (at_m / b.height) ** 2))
    r = scale * np.repeat(np.linspace(0.0, 1.0, rings), points)
    t = np.tile(np.linspace(0.0, 2.0 * math.pi, points, endpoint=False), rings)
    ex, ey = r * b.semi_a * np.cos(t), r * b.semi_b * np.sin(t)
    c, s = math.cos(b.yaw), math.sin(b.yaw)
    return np.column_stack([b.x + c * ex - s * ey, b.y + s * ex + c * ey])


def blockers(target: episode.Pose2D, boulders, min_height_m: float = constants.GROUND_CLEARANCE_M) -> list:
    """The boulders taller than ``min_height_m`` with a point of their cross-section at that height in the
    vehicle's straight outline at ``target`` (:data:`OUTLINE_ALONG_M`, :data:`OUTLINE_HALF_WIDTH_M`)."""
    hx, hy = math.cos(target.heading), math.sin(target.heading)
    found = []
    for b in boulders:
        if b.height <= min_height_m:
            continue
        pts = _section(b, min_height_m) - (target.x, target.y)
        along, lateral = pts @ (hx, hy), pts @ (-hy, hx)
        inside = ((along >= OUTLINE_ALONG_M[0]) & (along <= OUTLINE_ALONG_M[1])
                  & (np.abs(lateral) <= OUTLINE_HALF_WIDTH_M))
        if inside.any():
            found.append(b)
    return found


def _in_target_frame(b, target: episode.Pose2D) -> tuple[float, float]:
    dx, dy = b.x - target.x, b.y - target.y
    hx, hy = math.cos(target.heading), math.sin(target.heading)
    return dx * hx + dy * hy, -dx * hy + dy * hx


def report(csv_path: Path, boulders) -> Counter:
    """Print each episode with a blocked approach or a failure, and return the counts of (blocked, end reason)."""
    counts: Counter = Counter()
    print(f"== {csv_path}")
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        target = episode.Pose2D(float(row["target_x"]), float(row["target_y"]), float(row["target_heading"]))
        found = blockers(target, boulders)
        counts[("blocked" if found else "clear", row["reason"])] += 1
        if found or row["reason"] != episode.TARGET_REACHED:
            where = ", ".join(f"{a:+.1f} m along / {lat:+.1f} m across, {b.height:.2f} m tall"
                              for b in found for a, lat in [_in_target_frame(b, target)])
            print(f"  episode {row['index']:>2}: {row['reason']:<16} {where or 'approach clear'}")
    for blocked in ("blocked", "clear"):
        ends = {reason: n for (kind, reason), n in sorted(counts.items()) if kind == blocked}
        print(f"  {blocked} approaches: {sum(ends.values())} of {len(rows)}: "
              + (", ".join(f"{reason} {n}" for reason, n in ends.items()) or "none"))
    return counts


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("episodes", nargs="*", type=Path,
                   help="episodes.csv of a boulders run (default: the committed ones)")
    p.add_argument("--terrain-seed", type=int, default=None,
                   help="the boulder terrain's seed (default: the experiment's)")
    a = p.parse_args(argv)
    from xt28_policy.experiments.common import boulder_terrain
    from xt28_policy.experiments.obstacles import BOULDER_TERRAIN_SEED

    paths = a.episodes or [Path(x) for x in DEFAULT_RESULTS]
    missing = [str(x) for x in paths if not x.is_file()]
    if missing:
        p.error(f"no episodes.csv at {', '.join(missing)} (write one with xt28-experiments run boulders)")
    seed = BOULDER_TERRAIN_SEED if a.terrain_seed is None else a.terrain_seed
    boulders = boulder_terrain(seed).boulders
    for path in paths:
        report(path, boulders)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
