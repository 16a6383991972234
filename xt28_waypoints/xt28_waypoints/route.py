"""Routes: an ordered list of target poses in the map frame, read from a file, and their sequencing (no ROS).

File formats (by extension):

YAML (``.yaml``/``.yml``; JSON, a subset of YAML, also reads as ``.json``)::

    frame_id: map            # optional; must be "map"
    name: two straight legs  # optional
    start: {x: -14.0, y: 0.0, heading_deg: 0.0}   # optional: where the vehicle starts
    waypoints:
      - {x: 3.0, y: 0.0, heading_deg: 0.0}
      - {x: 18.0, y: 0.0, heading_deg: 0.0, tolerance_m: 0.5, tolerance_deg: 12.0}

CSV (``.csv``): a header line ``x,y,heading_deg[,tolerance_m[,tolerance_deg]]``,
then one waypoint per line; blank lines and lines starting with ``#`` are skipped.

Fields: ``x``, ``y`` [m] and ``heading_deg`` [deg, counter-clockwise from +x]
are required; ``tolerance_m`` (default 0.3 m) and ``tolerance_deg`` (default
9 deg) are the arrival tolerances, the paper's success criterion.  A malformed
file raises :class:`RouteFileError` naming the file, the line and the field.

Limits (a route file may come from anywhere): at most :data:`MAX_ROUTE_BYTES`
(1 MiB) of UTF-8 text, :data:`MAX_WAYPOINTS` waypoints, YAML nested at most
:data:`MAX_DEPTH` levels and without anchors or aliases (``&``/``*``: an alias
"bomb" of a few hundred bytes expands to gigabytes), coordinates within
:data:`MAX_COORDINATE_M` of the origin (the bring-up also checks them against
its terrain).  The file is read and parsed once.

Sequencing (:class:`RouteTracker`): the current waypoint is *reached* when the
vehicle is within its distance and heading tolerances; it is *missed* when
the vehicle has passed it (beyond the line through it across its heading, by
its distance tolerance: :func:`xt28_sim.episode.passed_target`); it has *timed
out* (and counts as missed) when neither happened within ``timeout_s`` of sim
time after it became current, e.g. a controller that stalls beside it.  Either
way the next waypoint becomes current; after the last the route is complete.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from xt28_msgs_py.layout import RATES
from xt28_sim.episode import Pose2D, passed_target, target_in_frame
from xt28_sim.reward import TARGET_DISTANCE_M, TARGET_HEADING_RAD

DEFAULT_TOLERANCE_M = TARGET_DISTANCE_M  # 0.3 m
DEFAULT_TOLERANCE_DEG = float(math.degrees(TARGET_HEADING_RAD))  # 9 deg
REQUIRED = ("x", "y", "heading_deg")
OPTIONAL = ("tolerance_m", "tolerance_deg")
REACHED = "reached"
MISSED = "missed"
TIMED_OUT = "timed_out"
#: the route experiment's truncation of a leg [control steps]
LEG_STEPS = 400
#: default time a waypoint may stay current: a leg's truncation, in sim time
DEFAULT_TIMEOUT_S = LEG_STEPS / RATES.control_hz
#: limits of a route file (module docstring)
MAX_ROUTE_BYTES = 1 << 20
MAX_WAYPOINTS = 10_000
MAX_DEPTH = 8
MAX_COORDINATE_M = 1.0e5


class Xt28WaypointsError(Exception):
    """Root of every error raised by xt28_waypoints."""


class RouteFileError(Xt28WaypointsError, ValueError):
    """A route file is missing or malformed; the message names the file, line and field."""


@dataclass(frozen=True)
class Waypoint:
    """A target pose in the map frame with its arrival tolerances."""

    x: float
    y: float
    heading_rad: float
    tolerance_m: float = DEFAULT_TOLERANCE_M
    tolerance_rad: float = float(TARGET_HEADING_RAD)

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.heading_rad)


@dataclass(frozen=True)
class Route:
    waypoints: tuple[Waypoint, ...]
    name: str = ""
    frame_id: str = "map"
    start: Pose2D | None = None  # where the vehicle starts (YAML ``start``), if the file says
    source: str = ""  # the file it was read from ("": made in code)

    def __len__(self) -> int:
        return len(self.waypoints)


def _number(where: str, key: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RouteFileError(f"{where}: field '{key}' must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise RouteFileError(f"{where}: field '{key}' must be finite, got {value!r}")
    if positive and v <= 0:
        raise RouteFileError(f"{where}: field '{key}' must be > 0, got {value!r}")
    return v


def _waypoint(where: str, entry: dict) -> Waypoint:
    if not isinstance(entry, dict):
        raise RouteFileError(f"{where}: a waypoint must be a mapping with {', '.join(REQUIRED)}, got {entry!r}")
    unknown = sorted(set(entry) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise RouteFileError(f"{where}: unknown field '{unknown[0]}'; allowed: {', '.join(REQUIRED + OPTIONAL)}")
    for key in REQUIRED:
        if key not in entry or entry[key] is None:
            raise RouteFileError(f"{where}: field '{key}' is missing")
    x, y, h = (_number(where, k, entry[k]) for k in REQUIRED)
    for key, v in (("x", x), ("y", y)):
        if abs(v) > MAX_COORDINATE_M:
            raise RouteFileError(f"{where}: field '{key}' = {v:g} m is beyond {MAX_COORDINATE_M:g} m of the origin")
    if abs(h) > 1e4:
        raise RouteFileError(f"{where}: field 'heading_deg' = {h:g} is not an angle in degrees (|h| <= 10000)")
    tol_m = _number(where, "tolerance_m", entry.get("tolerance_m", DEFAULT_TOLERANCE_M), positive=True)
    tol_deg = _number(where, "tolerance_deg", entry.get("tolerance_deg", DEFAULT_TOLERANCE_DEG), positive=True)
    return Waypoint(x, y, math.radians(h), tol_m, math.radians(tol_deg))


def _too_deep(path: Path, line: int) -> RouteFileError:
    return RouteFileError(f"{path}: line {line}: nested deeper than {MAX_DEPTH} levels; a route is a mapping with a "
                          f"list of waypoint mappings")


def _check_nodes(path: Path, root: yaml.Node) -> None:
    """No anchors or aliases, at most MAX_DEPTH levels also through aliases (walked without recursion)."""
    seen: set[int] = set()
    stack = [(root, 1)]
    while stack:
        node, depth = stack.pop()
        line = node.start_mark.line + 1
        if id(node) in seen:
            raise RouteFileError(f"{path}: line {line}: YAML anchors and aliases (&, *) are not allowed in a route")
        seen.add(id(node))
        if depth > MAX_DEPTH:
            raise _too_deep(path, line)
        if isinstance(node, yaml.SequenceNode):
            stack.extend((child, depth + 1) for child in node.value)
        elif isinstance(node, yaml.MappingNode):
            stack.extend((child, depth + 1) for pair in node.value for child in pair)


class _ShallowLoader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses a node deeper than MAX_DEPTH while it composes (the scanner reads tokens
    as they are needed, so a deep file is refused after its first few brackets: composed whole, 5000 nested
    brackets took 1.1 s, the scanner's simple-key bookkeeping being quadratic in the nesting)."""

    def __init__(self, path: Path, text: str):
        super().__init__(text)
        self.path, self.depth = path, 0

    def compose_node(self, parent, index):
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                raise _too_deep(self.path, self.peek_event().start_mark.line + 1)
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


def _load_yaml(path: Path, text: str) -> Route:
    loader = _ShallowLoader(path, text)
    try:
        try:
            root = loader.get_single_node()
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            line = f"line {mark.line + 1}" if mark is not None else "?"
            raise RouteFileError(f"{path}:{line}: not valid YAML/JSON: {getattr(e, 'problem', e)}") from None
        if not isinstance(root, yaml.MappingNode):
            raise RouteFileError(f"{path}: line 1: the file must be a mapping with a 'waypoints' list")
        _check_nodes(path, root)
        try:
            data = loader.construct_document(root)
        except yaml.YAMLError as e:
            raise RouteFileError(f"{path}: not a valid route: {getattr(e, 'problem', e)}") from None
    finally:
        loader.dispose()
    if any(not isinstance(k, str) for k in data):
        raise RouteFileError(f"{path}: line 1: field names must be strings, got {sorted(map(repr, data))}")
    nodes = {k.value: v for k, v in root.value}
    if "waypoints" not in nodes:
        raise RouteFileError(f"{path}: line 1: field 'waypoints' is missing")
    frame = data.get("frame_id", "map")
    if frame != "map":
        line = nodes["frame_id"].start_mark.line + 1
        raise RouteFileError(f"{path}: line {line}: field 'frame_id' must be 'map', got {frame!r}")
    wp_node = nodes["waypoints"]
    if not isinstance(wp_node, yaml.SequenceNode) or not wp_node.value:
        raise RouteFileError(f"{path}: line {wp_node.start_mark.line + 1}: field 'waypoints' must be a non-empty list")
    if len(wp_node.value) > MAX_WAYPOINTS:
        raise RouteFileError(f"{path}: {len(wp_node.value)} waypoints, at most {MAX_WAYPOINTS}")
    waypoints = tuple(
        _waypoint(f"{path}: line {node.start_mark.line + 1} (waypoint {i})", entry)
        for i, (node, entry) in enumerate(zip(wp_node.value, data["waypoints"], strict=True))
    )
    start = None
    if data.get("start") is not None:
        where = f"{path}: line {nodes['start'].start_mark.line + 1} (start)"
        s = _waypoint(where, data["start"])
        start = Pose2D(s.x, s.y, s.heading_rad)
    return Route(waypoints, name=str(data.get("name", path.stem)), frame_id=frame, start=start, source=str(path))


def _load_csv(path: Path, text: str) -> Route:
    rows = [(n + 1, line) for n, line in enumerate(text.splitlines())
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise RouteFileError(f"{path}: line 1: empty; expected a header 'x,y,heading_deg' and waypoints")
    header_line, header = rows[0]
    columns = [c.strip() for c in next(csv.reader([header]))]
    for key in REQUIRED:
        if key not in columns:
            raise RouteFileError(f"{path}: line {header_line}: header has no field '{key}' (got {columns})")
    if len(rows) - 1 > MAX_WAYPOINTS:
        raise RouteFileError(f"{path}: {len(rows) - 1} waypoints, at most {MAX_WAYPOINTS}")
    waypoints = []
    for i, (n, line) in enumerate(rows[1:]):
        cells = [c.strip() for c in next(csv.reader([line]))]
        where = f"{path}: line {n} (waypoint {i})"
        if len(cells) != len(columns):
            raise RouteFileError(f"{where}: {len(cells)} fields, the header has {len(columns)}")
        entry = {}
        for key, cell in zip(columns, cells, strict=True):
            if cell == "" and key in OPTIONAL:
                continue
            try:
                entry[key] = float(cell)
            except ValueError:
                raise RouteFileError(f"{where}: field '{key}' must be a number, got {cell!r}") from None
        waypoints.append(_waypoint(where, entry))
    if not waypoints:
        raise RouteFileError(f"{path}: line {header_line}: no waypoints after the header")
    return Route(tuple(waypoints), name=path.stem, source=str(path))


def load_route(path: str | Path) -> Route:
    """The route in a YAML, JSON or CSV file (see the module docstring); raises :class:`RouteFileError`."""
    path = Path(path)
    if not path.is_file():
        raise RouteFileError(f"{path}: route file not found")
    suffix = path.suffix.lower()
    if suffix not in (".yaml", ".yml", ".json", ".csv"):
        raise RouteFileError(f"{path}: unknown route format '{suffix}'; use .yaml, .yml, .json or .csv")
    size = path.stat().st_size
    if size > MAX_ROUTE_BYTES:
        raise RouteFileError(f"{path}: {size} bytes; a route file has at most {MAX_ROUTE_BYTES} bytes")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        bad = raw[e.start:e.start + 1]
        raise RouteFileError(f"{path}: line {line}: not UTF-8 text (byte {e.start}: {bad!r})") from None
    if suffix in (".yaml", ".yml", ".json"):
        return _load_yaml(path, text)
    if suffix == ".csv":
        return _load_csv(path, text)
    raise RouteFileError(f"{path}: unknown route format '{suffix}'; use .yaml, .yml, .json or .csv")


def check_on_terrain(route: Route, extent: tuple[float, float, float, float], where: str = "the terrain",
                     margin_m: float = 5.0) -> None:
    """Raise :class:`RouteFileError` unless the route's start and waypoints lie on ``extent`` (x0, x1, y0, y1),
    at least ``margin_m`` inside its edges (the vehicle is ~10 m long)."""
    x0, x1, y0, y1 = extent
    poses = ([("start", route.start)] if route.start is not None else []) + [
        (f"waypoint {i}", w.pose) for i, w in enumerate(route.waypoints)]
    for name, pose in poses:
        if not (x0 + margin_m <= pose.x <= x1 - margin_m and y0 + margin_m <= pose.y <= y1 - margin_m):
            raise RouteFileError(
                f"{route.source + ': ' if route.source else ''}route '{route.name}': {name} at ({pose.x:g}, "
                f"{pose.y:g}) m is off {where}, which spans "
                f"x {x0:g}..{x1:g} m, y {y0:g}..{y1:g} m (keep {margin_m:g} m from its edges)")


def routes_dir() -> Path:
    """The example routes shipped with the package (``xt28_waypoints/data/routes``)."""
    return Path(__file__).resolve().parent / "data" / "routes"


@dataclass(frozen=True)
class Event:
    """A waypoint was reached, missed or timed out (``kind``), at sim time ``stamp_ns``, with the vehicle's
    distance to it."""

    kind: str
    index: int
    stamp_ns: int
    distance_m: float
    heading_error_rad: float


class RouteTracker:
    """Sequences a route's waypoints from the vehicle's pose; see the module docstring."""

    def __init__(self, route: Route, timeout_s: float = DEFAULT_TIMEOUT_S):
        if not len(route):
            raise RouteFileError("a route needs at least one waypoint")
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise Xt28WaypointsError(f"timeout_s must be a finite time > 0 s, got {timeout_s!r}")
        self.route = route
        self.timeout_ns = int(round(timeout_s * 1e9))
        self._current_since_ns: int | None = None  # sim time the current waypoint became current
        self.index = 0
        self.events: list[Event] = []
        self.distance_m = math.inf
        self.heading_error_rad = 0.0

    @property
    def complete(self) -> bool:
        return self.index >= len(self.route)

    @property
    def current(self) -> Waypoint | None:
        return None if self.complete else self.route.waypoints[self.index]

    @property
    def reached(self) -> int:
        return sum(e.kind == REACHED for e in self.events)

    @property
    def missed(self) -> int:
        """Waypoints passed or timed out."""
        return sum(e.kind in (MISSED, TIMED_OUT) for e in self.events)

    def update(self, ref_xy: np.ndarray, yaw: float, stamp_ns: int = 0) -> Event | None:
        """Check the current waypoint against the vehicle pose (map frame); the event if it advanced."""
        wp = self.current
        if wp is None:
            return None
        if self._current_since_ns is None:
            self._current_since_ns = int(stamp_ns)
        _, psi, d = target_in_frame(wp.pose, np.asarray(ref_xy, dtype=float), float(yaw))
        self.distance_m, self.heading_error_rad = d, psi
        kind = None
        if d < wp.tolerance_m and abs(psi) < wp.tolerance_rad:
            kind = REACHED
        elif passed_target(wp.pose, ref_xy, margin_m=wp.tolerance_m):
            kind = MISSED
        elif int(stamp_ns) - self._current_since_ns >= self.timeout_ns:
            kind = TIMED_OUT
        if kind is None:
            return None
        event = Event(kind, self.index, int(stamp_ns), d, psi)
        self.events.append(event)
        self.index += 1
        self._current_since_ns = int(stamp_ns)
        return event
