"""Ray on one machine with no traffic off it: a command run in a private network namespace with only loopback.

Ray binds the machine's primary network address, never a loopback one, where a
network interface exists.  In a new network namespace (``unshare -n``, which
needs root or CAP_SYS_ADMIN) with only ``lo`` up it binds 127.0.0.1, so a test
or a benchmark that starts Ray on this machine sends nothing off it.  The test
suite (``tests/cluster``) and ``benchmarks/bench_ray.py`` run their Ray parts so.

    if loopback.available():
        subprocess.run(loopback.command([sys.executable, "script.py"]), env={**os.environ, **loopback.ray_env(tmp)})
"""

from __future__ import annotations

import shutil
import socket
import subprocess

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
