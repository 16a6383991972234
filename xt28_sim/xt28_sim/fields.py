"""Config dataclass fields that carry their documentation (no ROS here).

``param(default, doc)`` is the field of every node configuration of the stack;
``xt28_msgs_py.params.declare_config`` turns each into a ROS parameter whose
description is the doc.
"""

from __future__ import annotations

import dataclasses
from typing import Any


def param(default: Any, doc: str) -> Any:
    """A dataclass field with a default and a doc (shown as the ROS parameter's description)."""
    return dataclasses.field(default=default, metadata={"doc": doc})
