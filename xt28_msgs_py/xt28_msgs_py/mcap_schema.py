"""ROS 2 type names, ``ros2msg`` schema texts and rosbag2's QoS YAML: what an MCAP recording describes itself with.

* :func:`message_definition`: a type's ``.msg`` text from ``<prefix>/share/<pkg>/msg/`` with
  every dependent definition appended after a line of 80 ``=`` and ``MSG: pkg/Type``
  (rclpy's classes carry no definition text);
* :func:`type_hash`: the ``RIHS01_...`` hash from the type's installed ``.json`` description;
* :func:`qos_profiles_yaml`: ``offered_qos_profiles`` as rosbag2 (metadata version 9) writes it.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterable, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

from xt28_msgs_py.errors import Xt28MsgsError

DEFINITION_SEPARATOR = "=" * 80
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "string", "wstring", "time", "duration",
})



class RecordingError(Xt28MsgsError):
    """Recording or reading back an MCAP file failed."""


class SchemaError(RecordingError, LookupError):
    """A message type's definition cannot be built (no ``.msg`` file, malformed type name)."""


# ------------------------------------------------------------------ type names and definitions
def split_type_name(type_name: str) -> tuple[str, str]:
    """(package, Type) of ``pkg/msg/Type`` or ``pkg/Type``; raises :class:`SchemaError` otherwise."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg" and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise SchemaError(f"message type '{type_name}' is not of the form 'pkg/msg/Type' (or 'pkg/Type')")


def full_type_name(type_name: str) -> str:
    """``pkg/msg/Type`` of ``pkg/msg/Type`` or ``pkg/Type``."""
    pkg, name = split_type_name(type_name)
    return f"{pkg}/msg/{name}"


def type_name_of(message: Any) -> str:
    """``pkg/msg/Type`` of an rclpy message or class (``sensor_msgs.msg._imu.Imu``: ``sensor_msgs/msg/Imu``)."""
    cls = message if isinstance(message, type) else type(message)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or parts[1] != "msg":
        raise SchemaError(f"{cls.__module__}.{cls.__name__} is not a ROS 2 message class (module pkg.msg._type)")
    return f"{parts[0]}/msg/{cls.__name__}"


def share_dirs() -> tuple[Path, ...]:
    """``<prefix>/share`` of every prefix in ``AMENT_PREFIX_PATH``, then of this Python's ``sys.prefix``."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    seen: list[Path] = []
    for p in prefixes:
        d = Path(p) / "share"
        if d not in seen and d.is_dir():
            seen.append(d)
    return tuple(seen)


def _interface_file(pkg: str, name: str, suffix: str, dirs: Sequence[Path]) -> Path | None:
    for d in dirs:
        f = d / pkg / "msg" / f"{name}{suffix}"
        if f.is_file():
            return f
    return None


def _field_types(text: str, pkg: str) -> list[str]:
    """``pkg/Type`` of every non-primitive field of a ``.msg`` text, in order (constants and comments skipped)."""
    out: list[str] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) < 2 or "=" in tokens[1]:  # constants are primitive
            continue
        base = tokens[0].split("[", 1)[0].split("<=", 1)[0]
        if base in _PRIMITIVES:
            continue
        if base == "Header":
            dep = "std_msgs/Header"
        elif "/" in base:
            dep_pkg, dep_name = split_type_name(base)
            dep = f"{dep_pkg}/{dep_name}"
        else:
            dep = f"{pkg}/{base}"
        if dep not in out:
            out.append(dep)
    return out


@lru_cache(maxsize=256)
def _definition(type_name: str, dirs: tuple[Path, ...]) -> str:
    pkg, name = split_type_name(type_name)
    texts: dict[str, str] = {}
    order: list[str] = []

    def visit(t: str) -> None:
        p, n = split_type_name(t)
        f = _interface_file(p, n, ".msg", dirs)
        if f is None:
            where = ", ".join(str(d) for d in dirs) or "(no share directories)"
            raise SchemaError(f"no {p}/msg/{n}.msg under {where}: install the package of '{type_name}' "
                              "or set AMENT_PREFIX_PATH to its prefix")
        texts[t] = f.read_text(encoding="utf-8")
        for dep in _field_types(texts[t], p):
            if dep not in texts:
                order.append(dep)
                visit(dep)

    top = f"{pkg}/{name}"
    visit(top)
    parts = [texts[top].rstrip("\n")]
    parts += [f"{DEFINITION_SEPARATOR}\nMSG: {dep}\n{texts[dep].rstrip(chr(10))}" for dep in order]
    return "\n".join(parts) + "\n"


def message_definition(type_name: str, dirs: Sequence[Path] | None = None) -> str:
    """The ``ros2msg`` schema text of ``type_name``: its ``.msg`` file, then each dependency's after a separator.

    Dependencies are listed once each, depth first in field order, as rosbag2 does.
    Raises :class:`SchemaError` naming the missing ``.msg`` file.
    """
    return _definition(type_name, tuple(dirs) if dirs is not None else share_dirs())


def type_hash(type_name: str, dirs: Sequence[Path] | None = None) -> str | None:
    """The type's ``RIHS01_...`` hash from its installed ``.json`` description, or None when there is none."""
    pkg, name = split_type_name(type_name)
    f = _interface_file(pkg, name, ".json", tuple(dirs) if dirs is not None else share_dirs())
    if f is None:
        return None
    full = f"{pkg}/msg/{name}"
    for entry in json.loads(f.read_text(encoding="utf-8")).get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string"))
    return None


# ------------------------------------------------------------------ QoS
def _policy_name(value: Any) -> str:
    name = getattr(value, "name", None)
    if not isinstance(name, str):
        raise RecordingError(f"QoS policy {value!r} has no enum name (expected an rclpy QoS policy)")
    return name.lower()


def _duration_yaml(key: str, value: Any) -> list[str]:
    ns = int(getattr(value, "nanoseconds", value))
    sec, nsec = divmod(ns, 1_000_000_000)
    return [f"  {key}:", f"    sec: {sec}", f"    nsec: {nsec}"]


def qos_profiles_yaml(profiles: Iterable[Any]) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML (metadata version 9) of rclpy QoS profiles.

    Policies as lower-case names (``keep_last``, ``best_effort``, ``transient_local``, ...),
    durations as ``sec``/``nsec``.  Any object with the attributes of ``rclpy.qos.QoSProfile`` works.
    """
    lines: list[str] = []
    for q in profiles:
        lines += [
            f"- history: {_policy_name(q.history)}",
            f"  depth: {int(q.depth)}",
            f"  reliability: {_policy_name(q.reliability)}",
            f"  durability: {_policy_name(q.durability)}",
            *_duration_yaml("deadline", q.deadline),
            *_duration_yaml("lifespan", q.lifespan),
            f"  liveliness: {_policy_name(q.liveliness)}",
            *_duration_yaml("liveliness_lease_duration", q.liveliness_lease_duration),
            f"  avoid_ros_namespace_conventions: {'true' if q.avoid_ros_namespace_conventions else 'false'}",
        ]
    return "\n".join(lines)


def qos_text(qos: Any) -> str:
    """``offered_qos_profiles`` text of a profile, a list of profiles, ready YAML text or None ('')."""
    if qos is None:
        return ""
    if isinstance(qos, str):
        return qos
    if isinstance(qos, Sequence):
        return qos_profiles_yaml(qos)
    return qos_profiles_yaml([qos])
