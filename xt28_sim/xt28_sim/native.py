"""The vehicle's physics sub-step loop in compiled code: a PyBullet plugin (``substeps.c``), built on first use.

:meth:`xt28_sim.vehicle.Vehicle.step` runs, at each of a control period's physics steps, the suspension law, the
wheel motors' clamp, a read of the joints, the actuators' work and the wheels' sensing.  In Python that is a
quarter of an env step's time around the physics (``docs/design_notes.md``, "Where a control step's time goes").
The plugin does the same arithmetic inside ``stepSimulation`` (PyBullet calls a plugin before and after each
physics step), on a block of doubles that Python fills before the period and reads after it.  The Python loop
stays the reference: the plugin must give the same trajectories to the last bit (``tests/sim/test_sim_native.py``).

Which loop runs is :data:`MODE_ENV`: ``auto`` (the default: the plugin where a C compiler builds it, else the
Python loop, said once on stderr), ``native`` (the plugin or an error) or ``python``.  The plugin is compiled
with the system's C compiler (``cc``, or ``$CC``) into :func:`cache_dir`, named by a hash of its source and of
PyBullet's API version, so a change of either builds it again; ``python -m xt28_sim.native`` builds it ahead
(a container image does, so that its processes do not each compile it).
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pybullet as p

from xt28_sim.errors import ConfigError

#: environment variable: which sub-step loop vehicles run (one of :data:`MODES`)
MODE_ENV = "XT28_SUBSTEPS"
MODES = ("auto", "native", "python")
#: environment variable: where the built plugin is kept (default: ``$XDG_CACHE_HOME/xt28`` or ``~/.cache/xt28``)
CACHE_ENV = "XT28_CACHE_DIR"
SOURCE = Path(__file__).with_name("substeps.c")
#: the plugin's function names end in this (PyBullet's ``loadPlugin`` postfix)
POSTFIX = "_xt28"

#: the plugin keeps this many touching wheel contact points of a step (more are counted, not kept)
MAX_POINTS = 64
#: The block's fields in order, (name, number of doubles): the same list as FIELDS in ``substeps.c`` (the plugin
#: refuses a block whose list differs).  Constants (set once), inputs of a control period, the state carried
#: from one physics step to the next, and outputs; ``seconds`` is the wall time the plugin spent working on the
#: block (benchmarks count it as the env's), ``error`` what failed there (:data:`ERRORS`).
LAYOUT = (
    ("body", 1), ("joints", 14), ("arm_dofs", 6), ("wheel_dofs", 6), ("wheel_links", 6), ("chassis_links", 3),
    ("spring", 1), ("damper", 1), ("force_limit", 1), ("piston_step_max", 1), ("piston_gain_dt", 1),
    ("pin_cx", 1), ("pin_cz", 1), ("pin_a", 1), ("dt", 1), ("speed_limit", 1), ("torque_limit", 1),
    ("contact_distance", 1), ("radius", 1), ("slip_guard", 1), ("hold", 6),
    ("armed", 1), ("braked", 1), ("piston_target", 6), ("wheel_torque", 6),
    ("servo_ref", 6), ("arm_q", 6), ("arm_qd", 6), ("speeds", 6),
    ("load", 6), ("slip", 6), ("angle", 6), ("readings", 1), ("chassis", 1),
    ("work", 1), ("max_speed", 1), ("q", 14), ("qd", 14), ("tau", 14), ("arm_torque", 6), ("wheel_force", 6),
    ("centre", 18), ("axle", 18), ("n_points", 1), ("point_wheel", MAX_POINTS), ("point_xyz", 3 * MAX_POINTS),
    ("seconds", 1), ("error", 1),
)
#: ``armed``: the plugin works at every physics step while it is not 0 (1); this value also starts a control
#: period (the plugin sets it to 1 at the period's first step)
NEW_PERIOD = 2.0
#: ``error``: what failed in the plugin (0: nothing); it stops working on the block until Python clears it
ERRORS = {1.0: "a PyBullet command returned no status", 2.0: "reading a joint state failed",
          3.0: "reading a wheel's link state failed"}


def _layout_text() -> str:
    return "".join(f"{name}:{size}," for name, size in LAYOUT)


class Block:
    """One vehicle's block of doubles, with a numpy view per field (``block.servo_ref[:] = ...``)."""

    def __init__(self) -> None:
        self.data = np.zeros(sum(size for _, size in LAYOUT))
        offset = 0
        for name, size in LAYOUT:
            setattr(self, name, self.data[offset : offset + size])
            offset += size

    @property
    def address(self) -> int:
        return self.data.ctypes.data


def mode() -> str:
    """The sub-step loop asked for by :data:`MODE_ENV` (checked)."""
    value = os.environ.get(MODE_ENV, "auto").strip().lower() or "auto"
    if value not in MODES:
        raise ConfigError(f"{MODE_ENV} must be one of {', '.join(MODES)}, got {value!r}")
    return value


def cache_dir() -> Path:
    """Where the built plugin is kept (:data:`CACHE_ENV`)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "xt28"


#: the compiler's flags: shared, position-independent, only the plugin's entry points exported; no fused
#: multiply-adds and no sin/cos merged into sincos, so that each operation rounds as Python's float operations and
#: its math module's functions do
FLAGS = ("-O2", "-shared", "-fPIC", "-fvisibility=hidden", "-ffp-contract=off", "-fno-builtin-sin",
         "-fno-builtin-cos")


def _compiler() -> list[str] | None:
    if os.environ.get("CC"):
        return shlex.split(os.environ["CC"])
    found = shutil.which("cc") or shutil.which("gcc")
    return [found] if found else None


def _library_name(compiler: list[str]) -> str:
    """The built file's name: a hash of what makes it (source, PyBullet's API version, compiler, flags, machine)."""
    recipe = "\n".join([str(p.getAPIVersion()), platform.machine(), *compiler, *FLAGS]).encode()
    return f"substeps-{hashlib.sha256(SOURCE.read_bytes() + recipe).hexdigest()[:16]}.so"


#: builds of other versions (sources, PyBullet, compiler) kept beside a new one, the most recently used first (a
#: process that finds its build in the cache marks it used): a few checkouts of different versions share one cache;
#: older ones are removed when a new build is written
KEEP_BUILDS = 4
_BUILD_NAME = re.compile(r"substeps-[0-9a-f]{16}\.so")


def build(folder: Path | None = None) -> Path:
    """The plugin, compiled into ``folder`` (default :func:`cache_dir`) unless it is there already (then marked used);
    a new build removes the folder's builds beyond the :data:`KEEP_BUILDS` most recently used (a process whose build
    was removed builds it again when it next loads it, :func:`attach`).

    Raises RuntimeError naming the compiler and its output when there is no compiler or it fails."""
    compiler = _compiler()
    if not compiler:
        raise RuntimeError("no C compiler (cc or gcc on PATH, or $CC) to build the sub-step plugin")
    folder = cache_dir() if folder is None else Path(folder)
    target = folder / _library_name(compiler)
    if target.exists():
        try:
            os.utime(target)  # (used now: the prune keeps the most recently used)
        except OSError:  # (a cache this user cannot write, as the image's)
            pass
        return target
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=target.stem + ".", suffix=".so", dir=folder)  # (then renamed: atomic)
    os.close(fd)
    command = [*compiler, *FLAGS, f"-DXT28_API_VERSION={p.getAPIVersion()}", "-o", tmp, str(SOURCE), "-ldl", "-lm"]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            raise RuntimeError(f"building the sub-step plugin failed ({' '.join(command)}):\n{done.stderr[-2000:]}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    _prune(folder, target)
    return target


def _prune(folder: Path, new: Path) -> None:
    """Remove the builds in ``folder`` beyond the :data:`KEEP_BUILDS` most recently used besides ``new`` (by their
    modification time, which a cache hit renews; only finished builds: another process's build in progress is a
    temporary file of another name)."""
    others = []
    for path in folder.iterdir():
        if path != new and _BUILD_NAME.fullmatch(path.name):
            try:
                others.append((path.stat().st_mtime_ns, path))
            except OSError:  # (removed meanwhile)
                continue
    for _, path in sorted(others, reverse=True)[KEEP_BUILDS:]:
        try:
            path.unlink()
        except OSError:
            pass


_library: Path | None = None
_unavailable: str | None = None
#: per physics client: the block its plugin steps now, kept alive here while the plugin points at it (a vehicle
#: removed from its world may be collected before the next one is built)
_attached: dict[int, Block] = {}


def library() -> Path | None:
    """The built plugin, or None where this process runs the Python loop (:func:`mode`; under ``auto`` a
    failed build is said once on stderr and the Python loop runs)."""
    global _library
    chosen = mode()
    if chosen == "python":
        return None
    if _library is None and _unavailable is None:
        try:
            _library = build()
        except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
            _give_up(str(exc))
    if _library is None and chosen == "native":
        raise RuntimeError(f"{MODE_ENV}=native, but the sub-step plugin is not available: {_unavailable}")
    return _library


def _give_up(why: str) -> None:
    """From now on this process runs the Python loop (said once, under ``auto``)."""
    global _library, _unavailable
    _library, _unavailable = None, why
    if mode() == "auto":
        print(f"[xt28_sim] the Python sub-step loop runs: {why}", file=sys.stderr)


def start(cid: int, block: Block) -> bool:
    """Point client ``cid``'s plugin at ``block`` (:func:`attach`); False where the Python loop runs: under
    ``python``, where the plugin is not available, or, under ``auto``, where PyBullet does not load it (this
    process then runs the Python loop from here on); under ``native`` that raises."""
    try:
        return attach(cid, block)
    except RuntimeError as exc:
        if mode() != "auto":
            raise
        _give_up(str(exc))
        return False


def _signed(v: int) -> int:
    return v - (1 << 32) if v >= 1 << 31 else v


def attach(cid: int, block: Block) -> bool:
    """Point client ``cid``'s plugin at ``block`` (PyBullet loads a plugin once a client: a second load of the
    same file gives its id); False where the Python loop runs (the plugin is not available, or the client's
    physics server is not in this process).  The plugin runs once a ``stepSimulation`` (``numSubSteps`` 0, as
    :func:`xt28_sim.world.configure` sets it)."""
    path = library()
    if path is None:
        return False
    if p.getConnectionInfo(physicsClientId=cid).get("connectionMethod") not in (p.DIRECT, p.GUI):
        return False  # (the block's address means something only to a physics server in this process)
    if not path.exists():  # (removed from the cache since: a build of another version pruned it)
        path = _build_again(path)
        if path is None:
            return False
    plugin = p.loadPlugin(str(path), POSTFIX, physicsClientId=cid)
    if plugin < 0 or p.executePluginCommand(plugin, p.__file__, [0], physicsClientId=cid) != 0:
        raise RuntimeError(f"PyBullet did not load the sub-step plugin {path} (client {cid})")
    ints = [1, _signed(block.address & 0xFFFFFFFF), _signed(block.address >> 32)]
    if p.executePluginCommand(plugin, _layout_text(), ints, physicsClientId=cid) != 0:
        raise RuntimeError("the sub-step plugin refused the vehicle's block (its field list differs from LAYOUT)")
    _attached[cid] = block
    return True


def _build_again(removed: Path) -> Path | None:
    """This process's plugin built again after ``removed`` left the cache; None where it cannot be (said once under
    ``auto``, raised under ``native``: as when it first could not be built)."""
    global _library
    try:
        _library = build(removed.parent)
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        _give_up(f"the sub-step plugin {removed} was removed from its cache and could not be built again: {exc}")
    return library()


def attached(cid: int, block: Block) -> bool:
    """Whether client ``cid``'s plugin steps ``block`` now."""
    return _attached.get(cid) is block


def main() -> None:
    """``python -m xt28_sim.native``: build the plugin now (an image's build step) and say where it is."""
    print(build())


if __name__ == "__main__":
    main()
