"""A recorded run read back from MCAP into numpy arrays (no rclpy: decoded with ``mcap_ros2`` from the schemas).

:func:`iter_messages` reads the file sequentially, so a finished file and an
unfinished one (a killed recorder: every complete chunk) read alike.
:func:`load_run` collects the stack's streams, found by topic name within the
recorded namespace (``/xt28/odom``, ``/robot2/odom``, ...) and by type:

* odometry -> trajectory (x, y [m]), yaw [rad], planar speed [m/s];
* IMU (else odometry) orientation -> roll, pitch [rad];
* wheel contact -> slip [-], slip angle [rad], normal load [fraction of weight], (n, 6);
* joint states -> velocity [rad/s] and effort [N m], (n, 14): mechanical power;
* command -> brake requests; target -> the targets sent; route progress,
  simulator and policy status -> their latest key/values.

Times are the messages' header stamps (sim time) [s]; /clock gives the sim-time span.
"""

from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory

from xt28_msgs_py import conventions
from xt28_msgs_py.layout import diagnostic_values
from xt28_msgs_py.mcap_record import RecordingError

DIAGNOSTICS = "diagnostic_msgs/msg/DiagnosticArray"


@dataclass(frozen=True)
class Recorded:
    """One decoded message: topic, ``pkg/msg/Type``, log and publish time [ns], the decoded object."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    msg: Any


def iter_messages(path: str | Path, status: dict[str, Any] | None = None) -> Iterator[Recorded]:
    """Every message of ``path`` in file order, decoded; stops quietly at a cut-off end.

    ``status`` (optional dict) receives ``finished`` (footer read) and ``error`` (why reading stopped early).
    """
    status = status if status is not None else {}
    status.update(finished=False, error="")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()
    with open(path, "rb") as f:
        records = StreamReader(f, emit_chunks=True).records
        while True:
            try:
                rec = next(records)
                inner = breakup_chunk(rec, validate_crc=True) if isinstance(rec, Chunk) else [rec]
            except StopIteration:
                break
            except Exception as e:  # a cut-off or damaged record ends what can be read
                status["error"] = f"{type(e).__name__}: {e}".rstrip(": ")
                if not schemas and not channels:
                    raise RecordingError(f"{path} is not a readable MCAP file ({status['error']})") from e
                break
            for r in inner:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Message) and r.channel_id in channels:
                    ch = channels[r.channel_id]
                    schema = schemas.get(ch.schema_id)
                    if ch.id not in decoders:
                        try:
                            with contextlib.redirect_stderr(io.StringIO()):  # (mcap_ros2 prints its error too)
                                decoders[ch.id] = factory.decoder_for(ch.message_encoding, schema)
                        except Exception as e:  # a damaged or hostile schema text
                            raise RecordingError(f"{path}: the schema of {ch.topic} "
                                                 f"({schema.name if schema else '?'}) does not parse "
                                                 f"({_brief(e)})") from e
                    decode = decoders[ch.id]
                    if decode is not None:
                        try:
                            msg = decode(r.data)
                        except Exception as e:  # a payload that is not what its schema says
                            raise RecordingError(f"{path}: a message on {ch.topic} at log time {r.log_time} ns "
                                                 f"does not decode as {schema.name} ({_brief(e)})") from e
                        yield Recorded(ch.topic, schema.name, r.log_time, r.publish_time, msg)
                elif isinstance(r, Footer):
                    status["finished"] = True


def _brief(e: Exception, limit: int = 160) -> str:
    text = " ".join(f"{type(e).__name__}: {e}".split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _stamp_s(msg: Any) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def roll_pitch_yaw(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw [rad] (z-y-x) of a quaternion."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


@dataclass
class Series:
    """Samples of one stream: ``t`` (n,) [s, sim time] and named (n, ...) arrays."""

    t: list[float] = field(default_factory=list)
    values: dict[str, list] = field(default_factory=dict)
    names: tuple[str, ...] = ()

    def add(self, t: float, **values: Any) -> None:
        self.t.append(t)
        for k, v in values.items():
            self.values.setdefault(k, []).append(v)

    def __len__(self) -> int:
        return len(self.t)

    def array(self, key: str) -> np.ndarray:
        return np.asarray(self.values.get(key, []), dtype=float)

    @property
    def time(self) -> np.ndarray:
        return np.asarray(self.t, dtype=float)


@dataclass
class Run:
    """A recorded run (see the module docstring); series are empty where the topic was not recorded."""

    path: Path
    namespace: str = conventions.NAMESPACE
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    finished: bool = True
    read_error: str = ""
    clock_s: list[float] = field(default_factory=list)
    log_ns: list[int] = field(default_factory=list)
    odom: Series = field(default_factory=Series)
    imu: Series = field(default_factory=Series)
    wheels: Series = field(default_factory=Series)
    joints: Series = field(default_factory=Series)
    commands: Series = field(default_factory=Series)
    targets: Series = field(default_factory=Series)
    progress: list[tuple[float, dict[str, str]]] = field(default_factory=list)
    status: dict[str, dict[str, str]] = field(default_factory=dict)


def _namespace_of(topics: list[str]) -> str:
    for t in topics:
        if t.endswith("/" + conventions.TOPIC_ODOM):
            return t[: -len(conventions.TOPIC_ODOM) - 1] or "/"
    return conventions.NAMESPACE


def load_run(path: str | Path, namespace: str | None = None) -> Run:
    """Read the stack's streams of a recording (see the module docstring); ``namespace`` default: guessed."""
    path = Path(path)
    status: dict[str, Any] = {}
    msgs = list(iter_messages(path, status))
    topics = list(dict.fromkeys(m.topic for m in msgs))
    ns = (namespace or _namespace_of(topics)).rstrip("/")
    run = Run(path=path, namespace=ns or "/", finished=status["finished"], read_error=status["error"])

    def name(rel: str) -> str:
        return conventions.resolved(rel, ns or "/")

    for m in msgs:
        run.counts[m.topic] = run.counts.get(m.topic, 0) + 1
        run.types.setdefault(m.topic, m.type_name)
        run.log_ns.append(m.log_time_ns)
        msg, topic = m.msg, m.topic
        if topic == conventions.TOPIC_CLOCK:
            run.clock_s.append(msg.clock.sec + 1e-9 * msg.clock.nanosec)
        elif topic == name(conventions.TOPIC_ODOM):
            p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear
            run.odom.add(_stamp_s(msg), x=p.x, y=p.y, z=p.z, speed=math.hypot(v.x, v.y),
                         rpy=roll_pitch_yaw(q.x, q.y, q.z, q.w))
        elif topic == name(conventions.TOPIC_IMU):
            q = msg.orientation
            run.imu.add(_stamp_s(msg), rpy=roll_pitch_yaw(q.x, q.y, q.z, q.w))
        elif topic == name(conventions.TOPIC_WHEEL_CONTACT):
            run.wheels.names = tuple(msg.name)
            run.wheels.add(_stamp_s(msg), slip=list(msg.position), slip_angle=list(msg.velocity),
                           load=list(msg.effort))
        elif topic == name(conventions.TOPIC_JOINT_STATES):
            run.joints.names = tuple(msg.name)
            run.joints.add(_stamp_s(msg), qd=list(msg.velocity), tau=list(msg.effort))
        elif topic == name(conventions.TOPIC_COMMAND):
            requests = dict(zip(msg.name, msg.velocity, strict=False))
            brake = bool(requests) and all(
                requests.get(w, 0.0) >= conventions.BRAKE_REQUEST_THRESHOLD for w in conventions.WHEEL_NAMES
            )
            run.commands.add(_stamp_s(msg), brake=float(brake))
        elif topic == name(conventions.TOPIC_TARGET):
            q = msg.pose.orientation
            run.targets.add(_stamp_s(msg), x=msg.pose.position.x, y=msg.pose.position.y,
                            yaw=roll_pitch_yaw(q.x, q.y, q.z, q.w)[2])
        elif m.type_name == DIAGNOSTICS:
            values = diagnostic_values(msg)
            run.status.setdefault(topic, {}).update(values)
            if topic == name(conventions.TOPIC_ROUTE_PROGRESS):
                run.progress.append((_stamp_s(msg), values))
    return run
