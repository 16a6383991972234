"""Exceptions of xt28_sim: one root, specific subclasses whose message names the input."""


class Xt28SimError(Exception):
    """Root of every error raised by xt28_sim."""


class ConfigError(Xt28SimError, ValueError):
    """A configuration value (friction, load, lesson, start, target...) is out of its domain."""


class TerrainError(Xt28SimError, ValueError):
    """A terrain or DEM is malformed (shape, NaNs, resolution)."""


class ActionError(Xt28SimError, ValueError):
    """An action has the wrong shape or non-finite values."""


class StateError(Xt28SimError, ValueError):
    """The simulated vehicle's state cannot be observed: a value of it is not finite (the physics diverged)."""


def require(condition: bool, exc: type[Xt28SimError], message: str) -> None:
    """Raise ``exc(message)`` unless ``condition`` holds."""
    if not condition:
        raise exc(message)


class ScanError(Xt28SimError, ValueError):
    """A point cloud cannot be turned into a DEM (missing, empty, corrupt, no ground, bad option)."""
