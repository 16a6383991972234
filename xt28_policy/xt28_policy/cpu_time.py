"""The CPU time a training session costs: its own process and every process under it.

That is the trainer, its env workers (SubprocVecEnv's processes), the evaluation and demonstration workers and an
embedded Ray's processes (the raylet starts its actors under the trainer), whether still running or ended and
waited for (the kernel adds a child's time to its parent's when the parent waits for it).  Unlike the training's
wall time it does not count time the processes were stopped (SIGSTOP) or waited for the CPU, so that it is the
figure to set against the paper's 108 CPU-hours.  The actors of a Ray cluster that a session connects to
(``--ray ADDRESS``) run elsewhere: their time is not counted.
"""

from __future__ import annotations


def tree_cpu_s() -> float:
    """CPU seconds (user + system, all threads) of this process and every process under it so far."""
    import psutil

    def own_and_waited(process: psutil.Process) -> float:
        t = process.cpu_times()
        return t.user + t.system + t.children_user + t.children_system

    total = own_and_waited(psutil.Process())  # (first: a child waited for after this is missed, never counted twice)
    for child in psutil.Process().children(recursive=True):
        try:
            total += own_and_waited(child)
        except psutil.Error:  # (ended meanwhile)
            continue
    return total
