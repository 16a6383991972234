"""Ray on one machine with no traffic off it: a command run in a private network namespace with only loopback.

Ray binds the machine's primary network address, never a loopback one, where a
network interface exists.  In a new network namespace (``unshare -n``, which
needs root or CAP_SYS_ADMIN) with only ``lo`` up it binds 127.0.0.1, so a test
or a benchmark that starts Ray on this machine sends nothing off it.  The test
suite (``tests/cluster``), ``benchmarks/bench_ray.py``, ``bench_ray_actor.py`` and ``bench_train.py --vec-env ray``
run their Ray parts so (the scripts through :func:`rerun_here_in_private_network`; with a ``--here`` that keeps them
where they are: :func:`add_here_option`, :func:`rerun_unless_here`).

    if loopback.available():
        subprocess.run(loopback.command([sys.executable, "script.py"]), env={**os.environ, **loopback.ray_env(tmp)})
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from collections.abc import Callable

#: brings loopback up in the new namespace, then runs the command given after it in place of the shell
_SCRIPT = 'ip link set lo up && exec "$@"'


def only_loopback() -> bool:
    """This process sees no network interface but loopback (``if_nameindex`` lists the namespace's own)."""
    return [name for _, name in socket.if_nameindex()] == ["lo"]


def available() -> bool:
    """``unshare -n`` and ``ip`` exist and this user may create a network namespace."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    return subprocess.run(["unshare", "-n", "sh", "-c", "ip link set lo up"], capture_output=True).returncode == 0


def command(args: list[str]) -> list[str]:
    """``args`` as a command that runs in a new network namespace with only loopback up."""
    return ["unshare", "-n", "sh", "-c", _SCRIPT, "sh", *args]


def ray_env(ray_tmp: str) -> dict[str, str]:
    """Environment for a Ray run there: its files under ``ray_tmp`` (short: Ray's socket paths), no usage report."""
    return {"XT28_RAY_TMPDIR": ray_tmp, "RAY_USAGE_STATS_ENABLED": "0"}


#: set in the environment of a script re-run by :func:`rerun_here_in_private_network` (it never moves twice)
_MOVED_ENV = "XT28_BENCH_NETNS"


def rerun_here_in_private_network(error: Callable[[str], None], unavailable: str) -> int | None:
    """For a script that starts Ray: None when this process sees only loopback (go on here); else the exit status
    of this script (``sys.argv``) re-run in a private network namespace, Ray's files in a temporary folder.
    ``error(message)`` (an argparse parser's ``error``) is called when that cannot be done: ``unavailable`` says
    what the user can do instead."""
    if only_loopback():
        return None
    if os.environ.get(_MOVED_ENV):  # already moved once: never again
        error("the private network namespace still has interfaces besides loopback")
    if not available():
        error(unavailable)
    with tempfile.TemporaryDirectory(prefix="xt28ray", dir="/tmp") as tmp:  # (short: Ray's socket paths)
        env = {**os.environ, **ray_env(tmp), _MOVED_ENV: "1"}
        return subprocess.call(command([sys.executable, *sys.argv]), env=env)


def add_here_option(parser: argparse.ArgumentParser) -> None:
    """A script's ``--here``: run Ray where the script is, letting it bind the machine's address (see
    :func:`rerun_unless_here`)."""
    parser.add_argument("--here", action="store_true", help="do not move into a private network namespace")


def rerun_unless_here(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int | None:
    """For a script with :func:`add_here_option`: None to go on in this process (``--here``, or only loopback seen);
    else the exit status of the script re-run in a private network (:func:`rerun_here_in_private_network`)."""
    if args.here:
        return None
    return rerun_here_in_private_network(
        parser.error, "needs unshare -n (root) and ip, or --here to let Ray bind the machine's address")
