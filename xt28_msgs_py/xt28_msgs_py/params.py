"""ROS parameters declared from a frozen config dataclass: one source of truth for names, defaults and docs.

A config field's docstring goes in ``field(metadata={"doc": ...})`` (see
:func:`param`); :func:`declare_config` declares one parameter per field, with
the field's default (or a given instance's value) and its doc as the
description, reads the values back (overrides from the command line or
``parameter_overrides`` applied) and builds the config, whose own
``__post_init__`` validates them.
"""

from __future__ import annotations

import dataclasses
from typing import TypeVar

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from xt28_msgs_py.errors import ParameterError
from xt28_msgs_py.layout import param  # noqa: F401  (re-exported: the field of every node config)

T = TypeVar("T")


def declare_config(node: Node, cls: type[T], defaults: T | None = None) -> T:
    """Declare one ROS parameter per field of ``cls`` and return the config built from their values."""
    base = defaults if defaults is not None else cls()
    values = {}
    for f in dataclasses.fields(cls):
        default = getattr(base, f.name)
        descriptor = ParameterDescriptor(name=f.name, description=f.metadata.get("doc", ""), dynamic_typing=True)
        value = node.declare_parameter(f.name, default, descriptor).value
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not type(default):
            raise ParameterError(
                f"parameter '{f.name}' must be a {type(default).__name__}, got {value!r} ({type(value).__name__})"
            )
        values[f.name] = value
    try:
        return cls(**values)
    except ValueError as e:
        raise ParameterError(f"{cls.__name__}: {e}") from e


def use_sim_time_by_default(node: Node) -> None:
    """Switch ``node`` to sim time unless ``use_sim_time`` was given (command line or ``parameter_overrides``).

    Call it right after ``Node.__init__``, before creating timers.  (Passing
    ``use_sim_time`` in ``parameter_overrides`` from the node itself would
    silently beat a ``-p use_sim_time:=false`` on the command line.)
    """
    if "use_sim_time" not in node._parameter_overrides:  # rclpy keeps the merged overrides here
        node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
