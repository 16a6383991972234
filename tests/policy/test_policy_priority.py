"""A niced run gives way to other sessions' work where Linux's autogroups would weigh it at nice 0: ``xt28-train``
in a session of its own nices its autogroup; in a terminal's session it says how; the processes that do not give
way are found (``tests/wait_until_quiet.py`` counts their time as busy)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from xt28_policy import priority

needs_autogroups = pytest.mark.skipif(priority.autogroup() is None,
                                      reason="no autogroup weighs this process (sched_autogroup_enabled 0, the root "
                                             "autogroup, or a CPU cgroup)")

_PROBE = ("from xt28_policy import priority; print(priority.give_way()); "
          "print(open('/proc/self/autogroup').read().strip())")


def _run(args: list[str], new_session: bool) -> list[str]:
    r = subprocess.run(["nice", "-n", "19", *args], capture_output=True, text=True, timeout=120,
                       start_new_session=new_session)
    return [*r.stdout.strip().splitlines(), f"exit {r.returncode}", *r.stderr.strip().splitlines()[-1:]]


@needs_autogroups
def test_a_niced_process_leading_its_own_session_nices_its_autogroup():
    said, group, *_ = _run([sys.executable, "-c", _PROBE], new_session=True)
    assert said.startswith("nice 19: this session's autogroup set to nice 19 too"), said
    assert group.endswith(" nice 19"), group


@needs_autogroups
def test_in_a_terminals_session_it_says_how_and_leaves_the_session_alone():
    mine = priority.autogroup()
    said, group, *_ = _run([sys.executable, "-c", _PROBE], new_session=False)
    assert said.startswith("note: nice 19 counts only against this session's processes") and "setsid" in said, said
    assert group == f"{mine[0]} nice {mine[1]}" and priority.autogroup() == mine


def test_nothing_to_do_at_niceness_zero_or_without_autogroups(monkeypatch, tmp_path):
    monkeypatch.setattr(os, "nice", lambda _: 0)
    assert priority.give_way() is None
    monkeypatch.setattr(os, "nice", lambda _: 19)
    monkeypatch.setattr(priority, "_ENABLED", tmp_path / "no_such_file")  # (not Linux, or autogroups off)
    assert not priority.autogroups_on() and priority.autogroup() is None
    assert priority.give_way() is None  # without autogroups a niceness counts against every process
    assert all(gives_way == niced for niced, gives_way in priority.others().values())  # (one group: the root)


@needs_autogroups
def test_niced_processes_of_another_session_do_not_give_way_until_their_autogroup_is_niced():
    sleeper = [sys.executable, "-c", "import time; time.sleep(60)"]
    apart = subprocess.Popen(["nice", "-n", "19", *sleeper], start_new_session=True)
    beside = subprocess.Popen(["nice", "-n", "19", *sleeper])
    try:
        found = {}
        for _ in range(100):  # (until both run their python at nice 19)
            found = priority.others()
            if apart.pid in found and beside.pid in found:
                break
            subprocess.run(["sleep", "0.05"])
        assert found.get(apart.pid) == (True, False) and found.get(beside.pid) == (True, True), found
        assert priority.cpu_ticks(apart.pid) is not None and priority.cpu_ticks(2**22 + 1) is None
        priority.set_autogroup_nice(apart.pid, 19)
        assert priority.others()[apart.pid] == (True, True)
        # a process at nice 0 in a niced session gives way too (its time is no "nice" time to /proc/stat)
        plain = subprocess.Popen(sleeper, start_new_session=True)
        try:
            priority.set_autogroup_nice(plain.pid, 5)
            assert priority.others().get(plain.pid) == (False, True)
        finally:
            plain.kill()
            plain.wait()
    finally:
        for proc in (apart, beside):
            proc.kill()
            proc.wait()


@needs_autogroups
def test_xt28_train_in_a_session_of_its_own_nices_its_autogroup(tmp_path):
    lines = _run([sys.executable, "-m", "xt28_policy.train", "--run-dir", str(tmp_path / "none"), "--resume",
                  "--no-progress-bar"], new_session=True)
    assert lines[0].startswith("[train] nice 19: this session's autogroup set to nice 19 too"), lines
    assert "exit 1" in lines and lines[-1].startswith("xt28-train: error:"), lines  # (no run there to resume)


def test_autogroups_count_in_the_root_cpu_cgroup_only(tmp_path):
    v1 = ["12:pids:/user.slice", "4:cpu,cpuacct:{}", "0::/"]
    assert not priority.in_cpu_cgroup([v.format("/") for v in v1], tmp_path)
    assert priority.in_cpu_cgroup([v.format("/docker/0123abcd") for v in v1], tmp_path)  # (v1 decides on v2's root)
    assert not priority.in_cpu_cgroup(["0::/user.slice/session-2.scope"], tmp_path)  # no cpu controller below root
    (tmp_path / "user.slice").mkdir()
    (tmp_path / "user.slice" / "cpu.weight").write_text("100\n")
    assert priority.in_cpu_cgroup(["0::/user.slice/session-2.scope"], tmp_path)
    assert not priority.in_cpu_cgroup(["0::/"], tmp_path)
    (tmp_path / "cpu.weight").write_text("100\n")  # a container's namespaced view: its own group is its root
    assert priority.in_cpu_cgroup(["0::/"], tmp_path)
    assert not priority.in_cpu_cgroup(["1:name=systemd:/"], tmp_path)  # (no cpu hierarchy at all)
