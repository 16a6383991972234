"""Writing a file atomically: a crash leaves the old file or the new one, never half of one."""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import IO


def user_file_mode() -> int:
    """The mode ``open()`` gives a new file under the process's umask (e.g. 0o644 under umask 022), read from
    ``/proc/self/status`` (Linux 4.7 on); elsewhere by setting the umask and back, which a file another thread makes
    in between would get."""
    try:
        with open("/proc/self/status") as f:
            mask = next(int(line.split()[1], 8) for line in f if line.startswith("Umask:"))
    except (OSError, StopIteration, ValueError, IndexError):
        mask = os.umask(0)
        os.umask(mask)
    return 0o666 & ~mask


def write_atomically(path: str | Path, write: Callable[[IO], None], binary: bool = True) -> Path:
    """Call ``write(f)`` on a temporary file beside ``path``, then move it over ``path`` in one step.

    The temporary file is made as ``open()`` makes a file (mode 0o666 less the process's umask, applied by the
    kernel; ``tempfile.mkstemp`` would leave it 0600); the folder is created if needed.  On any error the temporary
    file is removed and the error raised.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(100):
        tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:  # (another writer's temporary: draw another name)
            continue
    else:
        raise FileExistsError(f"no free temporary name beside '{path}' in 100 draws")
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
