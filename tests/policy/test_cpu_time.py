"""The CPU time of a session's processes (``xt28_policy.cpu_time``): a child's counts while it runs and after it has
ended and been waited for, once; time a process sleeps or is stopped does not."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import psutil

from xt28_policy.cpu_time import tree_cpu_s

#: the kernel's CPU-time resolution, and then some (its ticks are 10 ms)
TICK = 0.02
#: a child that burns ~0.4 s of CPU, says so, and then sleeps
BUSY_THEN_SLEEP = ("import time\nend = time.process_time() + 0.4\nwhile time.process_time() < end: pass\n"
                   "print('busy done', flush=True)\ntime.sleep(60)\n")


def test_a_child_counts_while_it_runs_and_once_it_was_waited_for():
    before = tree_cpu_s()
    child = subprocess.Popen([sys.executable, "-c", BUSY_THEN_SLEEP], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "busy done"
        own = sum(psutil.Process(child.pid).cpu_times()[:2])
        assert own >= 0.4
        running = tree_cpu_s() - before
        assert own - TICK <= running < own + 0.5  # (this process's own few reads beside it)
        child.send_signal(signal.SIGSTOP)  # stopped (as a paused training is) and asleep: no CPU time goes on
        time.sleep(0.5)
        assert tree_cpu_s() - before < running + 0.1
    finally:
        child.kill()
        child.wait()
    waited = tree_cpu_s() - before
    assert own - TICK <= waited < running + 0.2  # (the kernel moved its time to this process's children's: once)
