"""Which targets of the boulders experiment have an impassable boulder in their final approach, and how each
episode ended there: the counts behind the README's account of the experiment's failures.

    python scripts/boulder_approaches.py [EPISODES_CSV ...] [--terrain-seed 3] [--count-poses]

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

For each blocked target it then asks whether the simulator's vehicle can stand anywhere that counts as the target
reached: its reference point 0.2 m or less along and across from the target and its heading up to 8 deg off
(3 x 3 x 5 poses within the 0.3 m / 9 deg criterion), each joint bent by up to 30 deg (2 deg steps), no frame box
(1.4 m wide, its bottom at the clearance) over a boulder's cross-section at the clearance and no wheel (a sphere of
0.65 m at half the track, 1.1 m, either side of its axle) against a boulder's section at the wheel centres' height
(a wheel may ride up a boulder's lower flank).  A target where it can stand nowhere cannot be reached, however the
vehicle drives; one where it can may still have no way in.  ``--count-poses`` counts the poses and bends.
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


#: The vehicle's shapes in the simulator, per frame, in the frame's own axis from the joint it hangs on (the front
#: frame's from the reference point) [m]: the frame box's extent along it and its half width (the box's bottom is
#: at the ground clearance), the wheels' positions along it (the axle; each wheel a sphere of the wheel radius,
#: half the track either side), and where the next joint sits on it.
_FRONT = dict(along=(constants.FRAME_BOX_M["front"][0] - constants.REFERENCE_X_M,
                     constants.FRAME_BOX_M["front"][1] - constants.REFERENCE_X_M),
              half_width=constants.FRAME_BOX_M["front"][2],
              axle=constants.AXLE_X_M["front"] - constants.REFERENCE_X_M,
              joint=constants.ARTICULATION_X_M["articulation_front"] - constants.REFERENCE_X_M)
_MIDDLE = dict(along=(constants.FRAME_BOX_M["middle"][0] - constants.ARTICULATION_X_M["articulation_front"],
                      constants.FRAME_BOX_M["middle"][1] - constants.ARTICULATION_X_M["articulation_front"]),
               half_width=constants.FRAME_BOX_M["middle"][2],
               axle=constants.AXLE_X_M["middle"] - constants.ARTICULATION_X_M["articulation_front"],
               joint=constants.ARTICULATION_X_M["articulation_rear"] - constants.ARTICULATION_X_M["articulation_front"])
_REAR = dict(along=(constants.FRAME_BOX_M["rear"][0] - constants.ARTICULATION_X_M["articulation_rear"],
                    constants.FRAME_BOX_M["rear"][1] - constants.ARTICULATION_X_M["articulation_rear"]),
             half_width=constants.FRAME_BOX_M["rear"][2],
             axle=constants.AXLE_X_M["rear"] - constants.ARTICULATION_X_M["articulation_rear"], joint=None)


def _frame_hits(box_pts: np.ndarray, wheel_pts: np.ndarray, origin: np.ndarray, headings: np.ndarray,
                frame: dict) -> np.ndarray:
    """For each of ``headings`` [rad], whether the frame at ``origin`` (its joint, or the reference point) holds a
    boulder point: its box a point of ``box_pts`` (the boulders' sections at the clearance), or a wheel's equator a
    point of ``wheel_pts`` (their sections at the wheel centres' height, which a wheel cannot climb)."""
    c, s = np.cos(headings)[:, None], np.sin(headings)[:, None]  # (k, 1)
    d = box_pts - origin
    a, lat = c * d[:, 0] + s * d[:, 1], c * d[:, 1] - s * d[:, 0]  # (k, n)
    hit = ((a >= frame["along"][0]) & (a <= frame["along"][1]) & (np.abs(lat) <= frame["half_width"])).any(axis=1)
    d = wheel_pts - origin
    a, lat = c * d[:, 0] + s * d[:, 1], c * d[:, 1] - s * d[:, 0]
    half_track = 0.5 * constants.TRACK_WIDTH_M
    for side in (half_track, -half_track):  # (a wheel's centre: the axle along the frame, half the track across)
        hit |= ((a - frame["axle"]) ** 2 + (lat - side) ** 2 <= constants.WHEEL_RADIUS_M ** 2).any(axis=1)
    return hit


#: poses within the target criterion (0.3 m, 9 deg) that :func:`standing_poses` tries: offsets along and across
#: the target's heading [m] and heading errors [deg]
POSE_OFFSETS_M = (-0.2, 0.0, 0.2)
POSE_HEADINGS_DEG = (-8.0, -4.0, 0.0, 4.0, 8.0)


def standing_poses(target: episode.Pose2D, boulders, step_deg: float = 2.0, first: bool = False) -> int:
    """How many (pose, bend) the vehicle can stand at that count as the target reached: the poses of
    :data:`POSE_OFFSETS_M` x :data:`POSE_HEADINGS_DEG` around the target, each with :func:`standing_bends`
    (``first``: 1 at the first one found, 0 if there is none)."""
    points = _boulder_points(target, boulders)
    c, s = math.cos(target.heading), math.sin(target.heading)
    n = 0
    for along in POSE_OFFSETS_M:
        for across in POSE_OFFSETS_M:
            for dh in POSE_HEADINGS_DEG:
                pose = episode.Pose2D(target.x + along * c - across * s, target.y + along * s + across * c,
                                      target.heading + math.radians(dh))
                n += len(_bends(pose, *points, step_deg))
                if first and n:
                    return 1
    return n


def standing_bends(target: episode.Pose2D, boulders, step_deg: float = 2.0) -> list[tuple[float, float]]:
    """The articulation angles (front joint, rear joint) [deg], each within the joints' limits on a ``step_deg``
    grid, at which the simulator's vehicle stands with its front frame at the pose ``target`` (the reference point
    on it, heading its heading) clear of every boulder taller than the frames' ground clearance: no frame box
    over the boulder's cross-section at the clearance and no wheel against its section at the wheel centres'
    height (a wheel may ride on a boulder's lower flank)."""
    return _bends(target, *_boulder_points(target, boulders), step_deg)


def _boulder_points(target: episode.Pose2D, boulders) -> tuple[np.ndarray, np.ndarray]:
    """The points of the boulders taller than the clearance that the vehicle at ``target`` (within 0.3 m of it) can
    reach: their sections at the clearance (for the frame boxes) and at the wheel centres' height (the wheels)."""
    tall = [b for b in boulders if b.height > constants.GROUND_CLEARANCE_M]
    reach = -_FRONT["joint"] - _MIDDLE["joint"] - _REAR["along"][0] + 2.0  # (beyond it no part of the vehicle)

    def near(height_m: float) -> np.ndarray:
        pts = np.concatenate([_section(b, height_m) for b in tall] or [np.empty((0, 2))])
        return pts[np.hypot(pts[:, 0] - target.x, pts[:, 1] - target.y) <= reach]

    return near(constants.GROUND_CLEARANCE_M), near(constants.WHEEL_RADIUS_M)


def _bends(target: episode.Pose2D, box_pts: np.ndarray, wheel_pts: np.ndarray,
           step_deg: float) -> list[tuple[float, float]]:
    """:func:`standing_bends` against the boulder points of :func:`_boulder_points`."""
    origin, h = np.array([target.x, target.y]), target.heading
    if _frame_hits(box_pts, wheel_pts, origin, np.array([h]), _FRONT)[0]:
        return []
    angles = _angles(step_deg)
    front_joint = origin + _FRONT["joint"] * np.array([math.cos(h), math.sin(h)])
    middle_hits = _frame_hits(box_pts, wheel_pts, front_joint, h + np.radians(angles), _MIDDLE)
    found = []
    for a1 in angles[~middle_hits]:
        hm = h + math.radians(a1)
        rear_joint = front_joint + _MIDDLE["joint"] * np.array([math.cos(hm), math.sin(hm)])
        rear_hits = _frame_hits(box_pts, wheel_pts, rear_joint, hm + np.radians(angles), _REAR)
        found += [(float(a1), float(a2)) for a2 in angles[~rear_hits]]
    return found


def _angles(step_deg: float) -> np.ndarray:
    limit = math.degrees(constants.ARTICULATION_LIMIT_RAD)
    return np.round(np.arange(-limit, limit + 1e-9, step_deg), 6)


def _in_target_frame(b, target: episode.Pose2D) -> tuple[float, float]:
    dx, dy = b.x - target.x, b.y - target.y
    hx, hy = math.cos(target.heading), math.sin(target.heading)
    return dx * hx + dy * hy, -dx * hy + dy * hx


def report(csv_path: Path, boulders, count_poses: bool = False) -> Counter:
    """Print each episode with a blocked approach or a failure, and return the counts of (blocked, end reason)."""
    counts: Counter = Counter()
    print(f"== {csv_path}")
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    n_grid = len(_angles(2.0)) ** 2 * len(POSE_OFFSETS_M) ** 2 * len(POSE_HEADINGS_DEG)
    for row in rows:
        target = episode.Pose2D(float(row["target_x"]), float(row["target_y"]), float(row["target_heading"]))
        found = blockers(target, boulders)
        kind = "clear"
        if found:
            stands = standing_poses(target, boulders, first=not count_poses)
            kind = "blocked, bent" if stands else "blocked, nowhere"
        counts[(kind, row["reason"])] += 1
        if found or row["reason"] != episode.TARGET_REACHED:
            where = ", ".join(f"{a:+.1f} m along / {lat:+.1f} m across, {b.height:.2f} m tall"
                              for b in found for a, lat in [_in_target_frame(b, target)])
            stand = ("" if not found else f"; stands at {stands} of {n_grid} poses and bends" if count_poses
                     else "; can stand at the target" if stands else "; can stand nowhere at the target")
            print(f"  episode {row['index']:>2}: {row['reason']:<16} {where or 'approach clear'}{stand}")
    for label, kinds in (("blocked approaches", ("blocked, bent", "blocked, nowhere")),
                         ("clear approaches", ("clear",)),
                         ("  of the blocked, the vehicle can stand bent at the target", ("blocked, bent",)),
                         ("  of the blocked, it can stand nowhere at the target", ("blocked, nowhere",))):
        ends = Counter()
        for (kind, reason), n in counts.items():
            if kind in kinds:
                ends[reason] += n
        print(f"  {label}: {sum(ends.values())} of {len(rows)}: "
              + (", ".join(f"{reason} {n}" for reason, n in sorted(ends.items())) or "none"))
    return counts


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("episodes", nargs="*", type=Path,
                   help="episodes.csv of a boulders run (default: the committed ones)")
    p.add_argument("--terrain-seed", type=int, default=None,
                   help="the boulder terrain's seed (default: the experiment's)")
    p.add_argument("--count-poses", action="store_true",
                   help="count every pose and bend the vehicle can stand at for a blocked target (slower)")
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
        report(path, boulders, a.count_poses)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
