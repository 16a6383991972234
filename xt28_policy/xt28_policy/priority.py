"""What a process's niceness is worth against other work on a Linux machine with autogroups.

With ``kernel.sched_autogroup_enabled`` 1 (the default of several distributions), for processes in the root CPU
cgroup, the scheduler shares the CPUs between *sessions* (a terminal, a ``setsid`` job, a service) as groups, each
weighted by its autogroup's niceness (``/proc/PID/autogroup``, 0 unless set); a process's own niceness counts only
against the other processes of its session (man 7 sched, "The autogroup feature").  So ``nice -n 19 xt28-train
...`` in one terminal still takes its full share against a test suite started in another terminal (the README's
training section has what that cost the suite).

* :func:`give_way`, called by ``xt28-train``: a process at a positive niceness that leads its own session
  (started with ``setsid``, or as a service) sets its autogroup to the same niceness, since that group holds
  only it and its children; in a session it does not lead it only says how (setting it there would lower the
  whole session, the user's shell included).
* :func:`others`: the processes whose time /proc/stat counts as "nice" or that give way to this one, each with
  whether it does (``tests/wait_until_quiet.py`` counts the time of those that do as idle, of the others as busy).

Where the process is in a CPU cgroup other than the root (containers, systemd slices with the cpu controller),
the kernel ignores autogroups, and so does this module: there a niceness counts within the cgroup.
"""

from __future__ import annotations

import errno
import os
import time
from pathlib import Path

_ENABLED = Path("/proc/sys/kernel/sched_autogroup_enabled")
_CGROUP2 = Path("/sys/fs/cgroup")
#: the kernel takes one autogroup write per 100 ms machine-wide from users without CAP_SYS_ADMIN (EAGAIN otherwise)
_WRITE_TRIES, _WRITE_WAIT_S = 6, 0.11


def autogroups_on() -> bool:
    """The kernel shares the CPUs between sessions' autogroups (Linux with ``sched_autogroup_enabled`` 1)."""
    try:
        return _ENABLED.read_text().strip() == "1"
    except OSError:
        return False


def _in_cpu_cgroup(pid: int | str) -> bool:
    """Process ``pid`` is in a CPU cgroup other than the root, where the kernel ignores its autogroup."""
    try:
        lines = Path(f"/proc/{pid}/cgroup").read_bytes().decode(errors="replace").splitlines()
    except OSError:
        return False
    return in_cpu_cgroup(lines, _CGROUP2)


def in_cpu_cgroup(cgroup_lines: list[str], cgroup2_root: Path) -> bool:
    """Whether the lines of a /proc/PID/cgroup place the process in a CPU cgroup other than the root, with the
    unified (v2) hierarchy mounted at ``cgroup2_root``."""
    unified = None
    for line in cgroup_lines:
        _, controllers, path = line.split(":", 2)
        if "cpu" in controllers.split(","):  # cgroup v1: the cpu controller's own hierarchy decides
            return path != "/"
        if controllers == "":
            unified = path
    if unified is None:
        return False
    # cgroup v2: the root group has no cpu.weight; in a cgroup namespace (a container) the root seen is the
    # container's own group, which has one where the cpu controller is on
    first = unified.strip("/").split("/")[0]
    return (cgroup2_root / "cpu.weight").exists() or (bool(first) and (cgroup2_root / first / "cpu.weight").exists())


def autogroup(pid: int | str = "self") -> tuple[str, int] | None:
    """(name, niceness) of the autogroup that weighs process ``pid`` against other sessions (e.g.
    ``("/autogroup-20", 0)``), or None where none does: autogroups off, not Linux, the process in the root
    autogroup (its own niceness then counts against every group) or in a CPU cgroup, or gone."""
    return _autogroup(pid) if autogroups_on() else None


def _autogroup(pid: int | str) -> tuple[str, int] | None:
    """:func:`autogroup` where the kernel has autogroups on (checked once by the caller)."""
    if _in_cpu_cgroup(pid):
        return None
    try:
        name, _, nice = Path(f"/proc/{pid}/autogroup").read_text().split()
        return name, int(nice)
    except (OSError, ValueError):  # (the root autogroup reads empty)
        return None


def set_autogroup_nice(pid: int | str, nice: int) -> None:
    """Set the niceness of process ``pid``'s autogroup (its whole session's), retrying while the kernel's
    machine-wide rate limit answers EAGAIN; raises OSError otherwise (e.g. EPERM for a value below 0 without
    CAP_SYS_NICE, or for another user's process)."""
    for attempt in range(_WRITE_TRIES):
        try:
            Path(f"/proc/{pid}/autogroup").write_text(str(int(nice)))
            return
        except OSError as e:
            if e.errno != errno.EAGAIN or attempt == _WRITE_TRIES - 1:
                raise
            time.sleep(_WRITE_WAIT_S)


def give_way() -> str | None:
    """Make this process's positive niceness count against other sessions' work as well, where that touches
    nothing else: a line saying what was done or what would do it, or None when nothing is needed (niceness
    0 or below, no autogroup in effect, or the autogroup already as nice)."""
    nice = os.nice(0)
    group = autogroup()
    if nice <= 0 or group is None or group[1] >= nice:
        return None
    pid = os.getpid()
    if os.getsid(0) == pid:  # a session of its own: its autogroup holds this process and its children only
        try:
            set_autogroup_nice("self", nice)
        except OSError as e:
            return (f"nice {nice} counts only within this session: its autogroup stays at nice {group[1]} "
                    f"({e.strerror or e})")
        return (f"nice {nice}: this session's autogroup set to nice {nice} too, so that the run gives way to "
                "other sessions' work (Linux weighs each session's processes together against the others')")
    return (f"note: nice {nice} counts only against this session's processes; against other sessions' work this "
            f"run weighs as its autogroup, nice {group[1]} (Linux autogroups). To make it give way: start it "
            f"with setsid, or `echo {nice} > /proc/{pid}/autogroup` (which lowers this whole session)")


def _stat(pid: int) -> list[bytes] | None:
    """The fields of /proc/PID/stat after the command name (the state first), or None when it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()  # (a name is any bytes)
    except OSError:
        return None


def cpu_ticks(pid: int) -> tuple[int, int] | None:
    """(user, system) CPU time of process ``pid`` in clock ticks (fields 14 and 15 of /proc/PID/stat; /proc/stat
    counts a niced process's user time as "nice", its system time as "system"), or None when it is gone."""
    fields = _stat(pid)
    return None if fields is None else (int(fields[11]), int(fields[12]))


def _standing(pid: int | str, nice: int, on: bool) -> tuple[str, int]:
    """What weighs process ``pid`` (niceness ``nice``) against other groups (``on``: the kernel has autogroups on):
    its autogroup (name, niceness), or ("", its own niceness) where no autogroup does (every such process shares
    the root group)."""
    group = _autogroup(pid) if on else None
    return group if group is not None else ("", nice)


def others(me: int | str = "self") -> dict[int, tuple[bool, bool]]:
    """The processes other than ``me`` at a positive niceness or giving way to ``me``: per pid (niced: /proc/stat
    counts its user time as "nice", gives way: it weighs less than ``me``).  In one group (an autogroup, or the
    root group) a positive niceness gives way; between groups the groups' niceness decides, so a process niced in
    another session whose autogroup is not does not give way, and one at nice 0 in a niced autogroup does."""
    on = autogroups_on()
    me_pid = os.getpid() if me == "self" else int(me)
    own = _stat(me_pid)
    mine = _standing(me_pid, int(own[16]) if own is not None else 0, on)
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == me_pid:
            continue
        pid = int(entry.name)
        fields = _stat(pid)
        if fields is None:
            continue
        nice = int(fields[16])
        group = _standing(pid, nice, on)
        gives_way = nice > 0 if group[0] == mine[0] else group[1] > mine[1]
        if nice > 0 or gives_way:
            found[pid] = (nice > 0, gives_way)
    return found
