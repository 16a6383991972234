"""xt28_waypoints.route: route files (YAML, JSON, CSV), their errors, and the sequencing of waypoints."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from xt28_waypoints.route import (
    DEFAULT_TOLERANCE_DEG,
    DEFAULT_TOLERANCE_M,
    MISSED,
    REACHED,
    TIMED_OUT,
    Route,
    RouteFileError,
    RouteTracker,
    Waypoint,
    Xt28WaypointsError,
    load_route,
    routes_dir,
)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_routes_load_and_agree():
    yaml_route = load_route(routes_dir() / "lesson1_straight.yaml")
    csv_route = load_route(routes_dir() / "lesson1_straight.csv")
    assert yaml_route.waypoints == csv_route.waypoints and len(yaml_route) == 2
    assert yaml_route.waypoints[1] == Waypoint(18.0, 0.0, 0.0, 1.0, math.radians(9.0))
    forest = load_route(routes_dir() / "forest_route.yaml")
    assert len(forest) == 9 and all(w.tolerance_m == 0.3 for w in forest.waypoints)


def test_defaults_are_the_papers_tolerances(tmp_path):
    route = load_route(_write(tmp_path, "r.json", '{"waypoints": [{"x": 1, "y": 2, "heading_deg": 90}]}'))
    wp = route.waypoints[0]
    assert (DEFAULT_TOLERANCE_M, DEFAULT_TOLERANCE_DEG) == (0.3, pytest.approx(9.0))
    assert (wp.x, wp.y, wp.heading_rad, wp.tolerance_m) == (1.0, 2.0, pytest.approx(math.pi / 2), 0.3)
    assert wp.tolerance_rad == pytest.approx(math.radians(9.0))


@pytest.mark.parametrize(
    ("name", "text", "expected"),
    [
        ("bad.yaml", "waypoints:\n  - {x: 1, y: 2, heading_deg: 0}\n  - {x: 1, y: oops, heading_deg: 0}\n",
         r"line 3 .*field 'y' must be a number"),
        ("bad.yaml", "waypoints:\n  - {x: 1, y: 2}\n", r"line 2 .*field 'heading_deg' is missing"),
        ("bad.yaml", "waypoints:\n  - {x: 1, y: 2, heading_deg: 0, speed: 3}\n", r"line 2 .*unknown field 'speed'"),
        ("bad.yaml", "waypoints:\n  - {x: 1, y: 2, heading_deg: 0, tolerance_m: -1}\n",
         r"line 2 .*field 'tolerance_m' must be > 0"),
        ("bad.yaml", "frame_id: odom\nwaypoints:\n  - {x: 1, y: 2, heading_deg: 0}\n", r"line 1: field 'frame_id'"),
        ("bad.yaml", "route:\n  - {x: 1}\n", r"field 'waypoints' is missing"),
        ("bad.yaml", "waypoints: []\n", r"line 1: field 'waypoints' must be a non-empty list"),
        ("bad.yaml", "waypoints:\n  - {x: 1, y: [2\n", r"line \d+: not valid YAML"),
        ("bad.csv", "x,y,heading_deg\n1,2,0\n# comment\n3,nan?,0\n", r"line 4 .*field 'y' must be a number"),
        ("bad.csv", "x,y\n1,2\n", r"line 1: header has no field 'heading_deg'"),
        ("bad.csv", "x,y,heading_deg\n1,2\n", r"line 2 .*2 fields, the header has 3"),
        ("bad.txt", "x", r"unknown route format"),
    ],
)
def test_malformed_route_files_name_the_line_and_field(tmp_path, name, text, expected):
    with pytest.raises(RouteFileError, match=expected):
        load_route(_write(tmp_path, name, text))


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(RouteFileError, match="not found"):
        load_route(tmp_path / "nope.yaml")


def _route() -> Route:
    return Route((Waypoint(10.0, 0.0, 0.0), Waypoint(20.0, 0.0, 0.0, tolerance_m=1.0)))


def test_tracker_reaches_in_tolerance_and_completes():
    t = RouteTracker(_route())
    assert t.update(np.array([9.0, 0.0]), 0.0) is None  # 1 m short
    assert t.update(np.array([9.8, 0.0]), math.radians(10.0)) is None  # close, but 10 deg off
    e = t.update(np.array([9.8, 0.1]), math.radians(5.0), stamp_ns=42)
    assert (e.kind, e.index, e.stamp_ns) == (REACHED, 0, 42) and t.index == 1
    assert t.update(np.array([19.2, 0.3]), 0.0).kind == REACHED  # the second one's 1 m tolerance
    assert t.complete and t.current is None and (t.reached, t.missed) == (2, 0)
    assert t.update(np.array([0.0, 0.0]), 0.0) is None


def test_tracker_advances_when_a_waypoint_is_passed_and_missed():
    t = RouteTracker(_route())
    assert t.update(np.array([10.2, 2.0]), 0.0) is None  # beside it, not beyond by 0.3 m
    e = t.update(np.array([10.5, 2.0]), 0.0)
    assert e.kind == MISSED and e.index == 0 and t.current.x == 20.0 and t.missed == 1


def test_tracker_times_out_a_waypoint_the_vehicle_stalls_beside():
    t = RouteTracker(_route(), timeout_s=10.0)
    s = 1_000_000_000
    assert t.update(np.array([0.0, 0.0]), 0.0, stamp_ns=5 * s) is None  # the clock starts at the first update
    assert t.update(np.array([9.5, 0.6]), 0.0, stamp_ns=14 * s) is None  # stalled beside it, 9 s
    e = t.update(np.array([9.5, 0.6]), 0.0, stamp_ns=15 * s)
    assert (e.kind, e.index) == (TIMED_OUT, 0) and t.missed == 1 and t.current.x == 20.0
    assert t.update(np.array([9.5, 0.6]), 0.0, stamp_ns=24 * s) is None  # the next one's 10 s start now
    assert t.update(np.array([9.5, 0.6]), 0.0, stamp_ns=25 * s).kind == TIMED_OUT and t.complete


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_tracker_refuses_a_bad_timeout(bad):
    with pytest.raises(Xt28WaypointsError, match="timeout_s"):
        RouteTracker(_route(), timeout_s=bad)
