"""Helpers of the bring-up tests (a module of its own: ``from conftest import`` resolves to whichever test
folder's conftest was imported first when several folders run together)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from mcap.reader import make_reader

from xt28_waypoints.route import routes_dir

#: a short route on lesson 1's terrain (a few hundred control steps)
ROUTE = routes_dir() / "lesson1_straight.yaml"


def long_drive_on_a_plane(folder: Path) -> tuple[Path, Path]:
    """A long drive on a small ground of its own, written to ``folder``: (its DEM, its route).  A 3 deg
    plane of 60 m x 60 m at 0.2 m (a seventh of the forest terrain's cells: the simulator builds it in a tenth of
    the time) and three legs of 14-15 m (more than a minute of driving: a test stops the run while it drives)."""
    from xt28_sim.dem import Dem, save_dem
    from xt28_sim.terrain import plane_terrain

    plane = plane_terrain(3.0, size_m=60.0, resolution_m=0.2)
    dem = save_dem(folder / "plane3.npz", Dem(plane.heights, plane.resolution_m, (0.0, 0.0)))
    route = folder / "long_drive.yaml"
    route.write_text("frame_id: map\nname: long drive on a plane\nstart: {x: -20.0, y: -15.0, heading_deg: 0.0}\n"
                     "waypoints:\n  - {x: -5.0, y: -15.0, heading_deg: 0.0}\n"
                     "  - {x: 10.0, y: -15.0, heading_deg: 0.0}\n  - {x: 20.0, y: -5.0, heading_deg: 60.0}\n")
    return dem, route


def counts_mcap(path: Path) -> Counter:
    """Messages per topic, from the MCAP's own statistics."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return Counter({summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()})


def finished(path: Path) -> bool:
    """An MCAP with its summary and footer (what an unfinished file lacks)."""
    with open(path, "rb") as f:
        return make_reader(f).get_summary() is not None
