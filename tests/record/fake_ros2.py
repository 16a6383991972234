"""``ros2 run PACKAGE EXECUTABLE [ARGS]`` as ros2cli does it, for hosts without ros2cli.

Finds ``<prefix>/lib/PACKAGE/EXECUTABLE`` on AMENT_PREFIX_PATH, runs it as a child and waits;
like ros2cli it forwards no signal (a Ctrl-C reaches the child through the process group)
and exits with the child's status.
"""

from __future__ import annotations

import os
import subprocess
import sys

from ws_helpers import ros2_run_path


def main() -> None:
    _, verb, package, executable, *args = sys.argv
    if verb != "run":
        sys.exit(f"fake ros2: only 'run' is emulated, got '{verb}'")
    path = ros2_run_path(dict(os.environ), package, executable)
    if path is None:
        sys.exit(f"No executable found: {package} {executable}")
    proc = subprocess.Popen([str(path), *args])
    while proc.returncode is None:
        try:
            proc.communicate()
        except KeyboardInterrupt:
            pass  # the child got the SIGINT too and shuts down: keep waiting
    sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
