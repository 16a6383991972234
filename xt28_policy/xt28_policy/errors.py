"""Exceptions of xt28_policy: one root, specific subclasses whose message names the input and the expected form."""

from __future__ import annotations


class Xt28PolicyError(Exception):
    """Root of every error raised by xt28_policy."""


class PolicyConfigError(Xt28PolicyError, ValueError):
    """A training or evaluation option is out of its domain (lesson, step count, n_envs, ...)."""


class ExportError(Xt28PolicyError, ValueError):
    """An exported actor file is missing, malformed or does not match its metadata."""


class LayoutVersionError(ExportError):
    """An exported actor was trained on another observation layout than this xt28_msgs_py's."""


class CheckpointError(Xt28PolicyError, ValueError):
    """A run directory has no checkpoint or curriculum state to resume or export from."""


def require(condition: bool, exc: type[Xt28PolicyError], message: str) -> None:
    """Raise ``exc(message)`` unless ``condition`` holds."""
    if not condition:
        raise exc(message)
