"""Helpers of the bring-up tests (a module of its own: ``from conftest import`` resolves to whichever test
folder's conftest was imported first when several folders run together)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from mcap.reader import make_reader

from xt28_waypoints.route import routes_dir

#: a short route on lesson 1's terrain (a few hundred control steps)
ROUTE = routes_dir() / "lesson1_straight.yaml"


def counts_mcap(path: Path) -> Counter:
    """Messages per topic, from the MCAP's own statistics."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return Counter({summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()})


def finished(path: Path) -> bool:
    """An MCAP with its summary and footer (what an unfinished file lacks)."""
    with open(path, "rb") as f:
        return make_reader(f).get_summary() is not None
