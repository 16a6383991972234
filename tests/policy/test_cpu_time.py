"""The CPU time of a session's processes (``xt28_policy.cpu_time``): a child's counts while it runs and after it has
ended, once, whether its parent waited for it or left it to the kernel (as Ray's raylet does); time a process is
stopped does not count."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import psutil

from xt28_policy.cpu_time import TreeCpuMeter

#: the kernel's CPU-time resolution, and then some (its ticks are 10 ms, user and system time each truncated)
TICK = 0.03
#: a child that burns ~0.4 s of CPU, says so, and then goes on burning it
BUSY = ("import time\nend = time.process_time() + 0.4\nwhile time.process_time() < end: pass\n"
        "print('busy done', flush=True)\nwhile True: pass\n")
#: a child that ignores SIGCHLD (its ended children are reaped by the kernel) and starts BUSY under it
UNWAITING_PARENT = (
    "import signal, subprocess, sys, time\nsignal.signal(signal.SIGCHLD, signal.SIG_IGN)\n"
    f"child = subprocess.Popen([sys.executable, '-c', {BUSY!r}], stdout=sys.stdout)\n"
    "print(child.pid, flush=True)\ntime.sleep(60)\n")


def _own_s(pid: int) -> float:
    return sum(psutil.Process(pid).cpu_times()[:2])


def test_a_child_counts_while_it_runs_and_once_it_was_waited_for_not_while_stopped():
    meter = TreeCpuMeter()
    before = meter.read()
    child = subprocess.Popen([sys.executable, "-c", BUSY], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "busy done"
        child.send_signal(signal.SIGSTOP)  # (as a paused training is)
        time.sleep(0.2)
        own = _own_s(child.pid)
        assert own >= 0.4 - TICK
        running = meter.read() - before
        assert own - TICK <= running < own + 0.5  # (this process's own few readings beside it)
        time.sleep(0.5)
        assert _own_s(child.pid) - own < TICK and meter.read() - before < running + 0.1  # stopped: no time goes on
    finally:
        child.kill()
        child.wait()
    waited = meter.read() - before
    assert own - TICK <= waited < running + 0.2  # (the kernel moved its time to this process's children's: once)


def test_a_child_left_to_the_kernel_keeps_counting_after_it_ended():
    meter = TreeCpuMeter()
    before = meter.read()
    parent = subprocess.Popen([sys.executable, "-c", UNWAITING_PARENT], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(parent.stdout.readline())
        assert parent.stdout.readline().strip() == "busy done"
        psutil.Process(pid).send_signal(signal.SIGSTOP)
        time.sleep(0.2)
        own = _own_s(pid)
        running = meter.read() - before
        assert own - TICK <= running
        child = psutil.Process(pid)
        child.kill()  # (reaped by the kernel at once: its time reaches no parent's)
        child.wait(timeout=10)  # (psutil polls for a process not its own child)
        ended = meter.read() - before
        assert own - TICK <= ended < running + 0.2, (own, running, ended)
    finally:
        parent.kill()
        parent.wait()
