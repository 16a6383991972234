"""The CPU time a training session costs: its own process and every process under it.

That is the trainer, its env workers (SubprocVecEnv's processes), the evaluation and demonstration workers and an
embedded Ray's processes (the raylet starts its actors under the trainer), whether still running or ended.  An
ended process counts by what the kernel adds to its parent's time when the parent waits for it, or, under a parent
that leaves its children to the kernel (Ray's raylet ignores SIGCHLD), by its time when a reading last saw it.
Unlike the training's wall time it does not count time the processes were stopped (SIGSTOP) or waited for a core,
so that it is the figure to set against the paper's 108 CPU-hours.  The actors of a Ray cluster that a session
connects to (``--ray ADDRESS``) run elsewhere: their time is not counted.
"""

from __future__ import annotations

import signal

#: SIGCHLD's bit in /proc/PID/status's SigIgn mask (signal n is bit n - 1)
_SIGCHLD_BIT = 1 << (signal.SIGCHLD - 1)


def _ignores_sigchld(pid: int) -> bool:
    """Whether process ``pid`` ignores SIGCHLD (its ended children are reaped by the kernel, their time lost to it);
    False where it cannot be read (it has ended too)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigIgn:"):
                    return bool(int(line.split()[1], 16) & _SIGCHLD_BIT)
    except (OSError, ValueError):
        pass
    return False


class TreeCpuMeter:
    """Readings of the CPU seconds (user + system, all threads) of this process and every process under it."""

    def __init__(self):
        #: per process under this one seen by a reading, (pid, start time): (its own CPU seconds then, its parent)
        self._seen: dict[tuple[int, float], tuple[float, int]] = {}
        #: the last-seen time of processes that ended under a parent that does not wait for its children
        self._unwaited_s = 0.0

    def read(self) -> float:
        """CPU seconds so far of this process and of every process that ran under it since the first reading."""
        import psutil

        def own_and_waited(times) -> float:
            return times.user + times.system + times.children_user + times.children_system

        me = psutil.Process()
        total = own_and_waited(me.cpu_times())  # (first: a child waited for after this is missed, never counted twice)
        alive: dict[tuple[int, float], tuple[float, int]] = {}
        for child in me.children(recursive=True):
            try:
                with child.oneshot():
                    times, key, parent = child.cpu_times(), (child.pid, child.create_time()), child.ppid()
            except psutil.Error:  # (ended meanwhile)
                continue
            total += own_and_waited(times)
            alive[key] = (times.user + times.system, parent)
        for key, (own_s, parent) in self._seen.items():
            if key not in alive and _ignores_sigchld(parent):
                self._unwaited_s += own_s
        self._seen = alive
        return total + self._unwaited_s
