"""What a process's niceness is worth against other work on a Linux machine with autogroups.

With ``kernel.sched_autogroup_enabled`` (the default of most distributions) the scheduler shares the CPUs
between *sessions* (a terminal, a ``setsid`` job, a service) as groups, each weighted by its autogroup's
niceness (``/proc/PID/autogroup``, 0 unless set); a process's own niceness counts only against the other
processes of its session.  So ``nice -n 19 xt28-train ...`` in one terminal still takes its full share against
a test suite started in another terminal (the README's "Long runs" has what it cost the suite).

* :func:`give_way`, called by ``xt28-train``: a process at a positive niceness that leads its own session
  (started with ``setsid``, or as a service) sets its autogroup to the same niceness, since that group holds
  only it and its children; in a terminal's session it only says how (setting it there would lower the whole
  session, the user's shell included).
* :func:`niced`: the processes at a positive niceness, and whether each gives way to this one
  (``tests/wait_until_quiet.py`` counts the time of those that do not as busy).
"""

from __future__ import annotations

import os
from pathlib import Path

_ENABLED = Path("/proc/sys/kernel/sched_autogroup_enabled")


def autogroups_on() -> bool:
    """The kernel shares the CPUs between sessions' autogroups (Linux with ``sched_autogroup_enabled`` 1)."""
    try:
        return _ENABLED.read_text().strip() == "1"
    except OSError:
        return False


def autogroup(pid: int | str = "self") -> tuple[str, int] | None:
    """(name, niceness) of the autogroup of process ``pid`` (e.g. ``("/autogroup-20", 0)``), or None where
    there is none to read (autogroups off, not Linux, the process gone)."""
    if not autogroups_on():
        return None
    try:
        name, _, nice = Path(f"/proc/{pid}/autogroup").read_text().split()
        return name, int(nice)
    except (OSError, ValueError):
        return None


def give_way() -> str | None:
    """Make this process's positive niceness count against other sessions' work as well, where that touches
    nothing else: a line saying what was done or what would do it, or None when nothing is needed (niceness
    0 or below, no autogroups, or the autogroup already as nice)."""
    nice = os.nice(0)
    group = autogroup()
    if nice <= 0 or group is None or group[1] >= nice:
        return None
    pid = os.getpid()
    if os.getsid(0) == pid:  # a session of its own: its autogroup holds this process and its children only
        try:
            Path("/proc/self/autogroup").write_text(str(nice))
        except OSError as e:
            return (f"nice {nice} counts only within this session: its autogroup stays at nice {group[1]} "
                    f"({e.strerror or e})")
        return (f"nice {nice}: this session's autogroup set to nice {nice} too, so that the run gives way to "
                "other sessions' work (Linux weighs each session's processes together against the others')")
    return (f"note: nice {nice} counts only against this terminal's session; against other sessions' work this "
            f"run weighs as its autogroup, nice {group[1]} (Linux autogroups). To make it give way: start it "
            f"with setsid, or `echo {nice} > /proc/{pid}/autogroup` (which lowers this whole session)")


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name (the state first), or None when it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _niceness(pid: int) -> int | None:
    """Process ``pid``'s niceness (field 19 of /proc/PID/stat), or None when it is gone."""
    fields = _stat(pid)
    return None if fields is None else int(fields[16])


def cpu_ticks(pid: int) -> tuple[int, int] | None:
    """(user, system) CPU time of process ``pid`` in clock ticks (fields 14 and 15 of /proc/PID/stat; /proc/stat
    counts a niced process's user time as "nice", its system time as "system"), or None when it is gone."""
    fields = _stat(pid)
    return None if fields is None else (int(fields[11]), int(fields[12]))


def niced(me: int | str = "self") -> dict[int, bool]:
    """The processes at a positive niceness, each with whether it gives way to process ``me``: False for one in
    another autogroup whose niceness is not above ``me``'s autogroup's (its own niceness counts only within its
    session, so it shares the CPUs with ``me`` on equal or better terms)."""
    mine = autogroup(me)
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        pid = int(entry.name)
        nice = _niceness(pid)
        if nice is None or nice <= 0:
            continue
        group = autogroup(pid) if mine is not None else None
        found[pid] = group is None or group[0] == mine[0] or group[1] > mine[1]
    return found
