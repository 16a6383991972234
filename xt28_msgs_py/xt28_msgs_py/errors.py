"""Exceptions of xt28_msgs_py: one root, specific subclasses whose message names the bad input."""

from __future__ import annotations


class Xt28MsgsError(Exception):
    """Root of every error raised by xt28_msgs_py."""


class MessageError(Xt28MsgsError, ValueError):
    """A message does not follow the conventions (joint names, array lengths, encoding, frame)."""


class CommandError(MessageError):
    """A command message is malformed; ``reason`` is one of the ``REJECT_*`` codes of :mod:`conventions`."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


class ParameterError(Xt28MsgsError, ValueError):
    """A ROS parameter has a value its config dataclass does not accept."""


def require(condition: bool, exc: type[Xt28MsgsError], message: str) -> None:
    """Raise ``exc(message)`` unless ``condition`` holds."""
    if not condition:
        raise exc(message)
