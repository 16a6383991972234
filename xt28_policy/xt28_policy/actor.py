"""The actor interface every controller of the stack implements, and how to load one by name.

An actor maps a (634,) float32 observation (or a batch (n, 634)) to a (14,)
action in [-1, 1] (or (n, 14)).  The env, the evaluation, the experiments and
the ROS policy node all take an actor; none of them imports the trainer.

``load_actor(spec)`` accepts:
  * ``"classical"``: the classical controller (:mod:`xt28_policy.classical`) with its default configuration;
  * ``"classical:FILE.json"``: the classical controller configured by a JSON object of some of its
    :class:`~xt28_policy.classical.ClassicalConfig` fields (the rest keep their defaults), e.g.
    ``{"cruise_speed_mps": 0.6, "avoid_range_m": [2.1, 7.25]}``: a tuned controller runs through the
    evaluation, the experiments and the ROS stack as the default one does;
  * ``"shipped"``: the policy shipped with the package (``xt28_policy/data/policy/policy.pt``);
  * a path to an exported actor file (:mod:`xt28_policy.export`).

Episodes that run in other processes, or on other machines of a Ray cluster, get a :class:`PackedActor`
(``pack_actor(spec)``): the spec with the contents of the files it names, read once, so that every worker
loads the same actor whatever files lie on its machine (``load_packed``).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from xt28_policy.errors import ExportError


@runtime_checkable
class Actor(Protocol):
    name: str

    def __call__(self, obs: np.ndarray) -> np.ndarray: ...


CLASSICAL = "classical"
#: ``CLASSICAL_CONFIG + "FILE.json"``: the classical controller configured by that file
CLASSICAL_CONFIG = CLASSICAL + ":"
#: the largest controller configuration file read [bytes] (it holds a few dozen numbers)
CLASSICAL_CONFIG_MAX_BYTES = 64 * 1024
SHIPPED = "shipped"
SHIPPED_POLICY = Path(__file__).resolve().parent / "data" / "policy" / "policy.pt"


def is_classical(spec: str | Path) -> bool:
    """Whether ``spec`` names the classical controller (``"classical"`` or ``"classical:FILE.json"``)."""
    return str(spec) == CLASSICAL or str(spec).startswith(CLASSICAL_CONFIG)


def classical_config_path(spec: str | Path) -> Path | None:
    """The configuration file of a ``"classical:FILE.json"`` spec (None for any other spec)."""
    return Path(str(spec)[len(CLASSICAL_CONFIG):]) if str(spec).startswith(CLASSICAL_CONFIG) else None


def resolve_spec(spec: str | Path) -> str:
    """``spec`` with its file made absolute (``classical:FILE.json`` or an exported actor's path; ``classical``
    and ``shipped`` as they are): worker processes, and Ray workers started elsewhere, load it from there."""
    if str(spec) in (CLASSICAL, SHIPPED):
        return str(spec)
    if (config := classical_config_path(spec)) is not None:
        return CLASSICAL_CONFIG + str(config.resolve())
    return str(Path(spec).resolve())


def load_classical(path: Path):
    """The classical controller configured by the JSON file ``path`` (module docstring).  Raises ExportError
    naming the file (and the field) when it is missing, too large, not JSON or not a valid configuration."""
    from xt28_policy.classical import ClassicalController, config_from_dict

    where = f"classical controller configuration '{path}'"
    try:
        if not path.is_file():
            raise ExportError(f"{where} not found; expected a JSON file of ClassicalConfig fields")
        if path.stat().st_size > CLASSICAL_CONFIG_MAX_BYTES:
            raise ExportError(f"{where} is {path.stat().st_size} bytes; expected at most "
                              f"{CLASSICAL_CONFIG_MAX_BYTES}")
        values = json.loads(path.read_text(encoding="utf-8"))
    except ExportError:
        raise
    except OSError as e:
        raise ExportError(f"{where} cannot be read: {e.strerror or e}") from None
    except (ValueError, RecursionError) as e:  # (not UTF-8, not JSON, too deep, an int of > 4300 digits)
        raise ExportError(f"{where} is not valid JSON: {str(e)[:120]}") from None
    try:
        config = config_from_dict(values, where)
    except ValueError as e:
        raise ExportError(str(e)) from None
    controller = ClassicalController(config)
    controller.name = f"{ClassicalController.name}, configured by {path.name}"
    return controller


def load_actor(spec: str | Path) -> Actor:
    """An actor from ``"classical"``, ``"classical:FILE.json"``, ``"shipped"`` or the path of an exported actor
    file (module docstring)."""
    if str(spec) == SHIPPED:
        spec = SHIPPED_POLICY
    if str(spec) == CLASSICAL:
        from xt28_policy.classical import ClassicalController

        return ClassicalController()
    if (config := classical_config_path(spec)) is not None:
        return load_classical(config)
    from xt28_policy.export import load_exported  # torch is only needed for learned actors

    return load_exported(Path(spec))


@dataclass(frozen=True)
class PackedActor:
    """An actor spec with the contents of the files it names (:func:`pack_actor`): it loads the same actor in any
    process, on any machine, whatever files lie there (:func:`load_packed`).  ``files``: (file name, content)."""

    spec: str
    files: tuple[tuple[str, bytes], ...] = ()

    @property
    def digest(self) -> str:
        """SHA-256 of the spec's kind and the files (names and contents): the actor's identity."""
        h = hashlib.sha256(("config" if classical_config_path(self.spec) else "file" if self.files else self.spec)
                           .encode())
        for name, content in self.files:
            h.update(name.encode() + b"\0" + hashlib.sha256(content).digest())
        return h.hexdigest()


def pack_actor(spec: str | Path) -> PackedActor:
    """``spec`` (as :func:`load_actor` takes it) packed with its files, which are read now and checked by loading
    the actor once (a bad spec raises as :func:`load_actor` does, naming the file)."""
    spec = str(spec)
    load_actor(spec)
    if spec == CLASSICAL:
        return PackedActor(spec)
    if (config := classical_config_path(spec)) is not None:
        return PackedActor(spec, ((config.name, config.read_bytes()),))
    path = SHIPPED_POLICY if spec == SHIPPED else Path(spec)
    files = (path.with_suffix(".pt"), path.with_suffix(".json"))
    return PackedActor(spec, tuple((p.name, p.read_bytes()) for p in files))


_UNPACKED: dict[str, Actor] = {}


def load_packed(packed: PackedActor) -> Actor:
    """The actor of a :class:`PackedActor`, its files written once per machine into a folder named by their
    digest in the user's own cache (``xt28_sim.terrain_spec.packed_dir``, beside packed terrains; each file
    checked against its content before use), loaded once per process."""
    if not packed.files:
        return load_actor(packed.spec)
    key = packed.digest
    if key not in _UNPACKED:
        from xt28_sim.files import write_atomically
        from xt28_sim.terrain_spec import packed_dir

        folder = packed_dir() / "actors" / key[:24]
        folder.mkdir(parents=True, exist_ok=True)
        for name, content in packed.files:
            target = folder / name
            if not target.is_file() or target.read_bytes() != content:
                write_atomically(target, lambda f, c=content: f.write(c))  # (whole or not at all: workers at once)
        first = folder / packed.files[0][0]
        _UNPACKED[key] = load_actor(CLASSICAL_CONFIG + str(first) if classical_config_path(packed.spec) else first)
    return _UNPACKED[key]
