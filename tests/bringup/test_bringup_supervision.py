"""Bring-up under signals, crashes and a lost supervisor: the recording is finished, no node is left behind, and
the bring-up says which node ended how (the runs of the route itself: test_bringup.py)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from bringup_helpers import ROUTE, counts_mcap, finished, long_drive_on_a_plane
from rosbags.highlevel import AnyReader

from xt28_msgs_py import conventions
from xt28_msgs_py.layout import diagnostic_values
from xt28_waypoints.route import routes_dir


def _start(tmp_path: Path, *args: str, own_group: bool = False):
    """xt28-bringup of a long drive on a plane as a process (``own_group``: leading a process group of its own, as
    a shell's foreground job does)."""
    import subprocess
    import sys

    terrain, route = long_drive_on_a_plane(tmp_path)
    log = open(tmp_path / "bringup.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "xt28_policy.bringup", "--policy", "classical", "--terrain",
                             str(terrain), "--route", str(route), "--out", str(tmp_path / "run.mcap"), *args],
                            stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            process_group=0 if own_group else None)
    return proc, tmp_path / "bringup.log"


def _wait_for(predicate, timeout_s: float, what) -> None:
    import time

    end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < end, f"timed out waiting for {what() if callable(what) else what}"
        time.sleep(0.2)


def _cmdlines(pids) -> list[str]:
    """The command lines of ``pids`` (for a failure's message)."""
    found = []
    for pid in pids:
        try:
            found.append(f"{pid}: " + Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")[-120:])
        except FileNotFoundError:
            pass
    return found


def _recording(tmp_path: Path, kb: int = 300):
    """A predicate: the recording has grown past ``kb`` kB (the nodes are up and the vehicle drives)."""
    path = tmp_path / "run.mcap"
    return lambda: path.is_file() and path.stat().st_size > kb * 1024


def _children(pid: int) -> list[int]:
    return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.parametrize(("signame", "processes"), [("SIGTERM", False), ("SIGTERM", True), ("SIGINT", False),
                                                   ("SIGINT", True)])
def test_sigterm_and_sigint_finish_the_recording(tmp_path, domain, signame, processes):
    import signal

    signum = getattr(signal, signame)
    proc, log = _start(tmp_path, *(["--processes"] if processes else []))
    try:
        _wait_for(_recording(tmp_path), 120, "the recording to grow")
        proc.send_signal(signum)
        assert proc.wait(timeout=60) == 128 + signum
    finally:
        proc.kill()
    assert f"stopped by {signame}; recording finished" in log.read_text()
    assert finished(tmp_path / "run.mcap") and counts_mcap(tmp_path / "run.mcap")["/xt28/cmd"] > 10


def test_ctrl_c_in_a_terminal_finishes_the_recording(tmp_path, domain):
    """A terminal's Ctrl-C is SIGINT to the whole foreground process group: the --processes bring-up gets it, its four
    nodes (each in a process group of its own) do not, so the bring-up stops them in order, each once: every node exits
    cleanly (before, in the group, each got the Ctrl-C and then the bring-up's SIGINT in its clean-up, and died of
    it: exit status -2, four warnings), the recording is finished, no node left behind."""
    import signal

    proc, log = _start(tmp_path, "--processes", own_group=True)
    children: list[int] = []
    try:
        _wait_for(_recording(tmp_path), 120, "the recording to grow")
        children = _children(proc.pid)
        # (process groups of their own, in the bring-up's session: its autogroup)
        assert len(children) == 4 and all(os.getpgid(c) == c != proc.pid for c in children)
        assert all(os.getsid(c) == os.getsid(proc.pid) for c in children)
        if not any(os.environ.get(name) for name in conventions.FASTDDS_PROFILE_ENVS):  # (the nodes' discovery)
            assert all(f"FASTRTPS_DEFAULT_PROFILES_FILE={conventions.FASTDDS_PROFILE}"
                       in Path(f"/proc/{c}/environ").read_bytes().decode().split("\0") for c in children)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=60) == 128 + signal.SIGINT
        _wait_for(lambda: not any(_alive(c) for c in children), 30, "the four nodes to exit")
    finally:
        proc.kill()
        for c in children:
            if _alive(c):
                os.kill(c, signal.SIGKILL)
    text = log.read_text()
    assert "stopped by SIGINT; recording finished" in text
    assert "warning: node '" not in text, text[-2000:]  # (each node exited with 0: no unclean stop)
    assert finished(tmp_path / "run.mcap") and counts_mcap(tmp_path / "run.mcap")["/xt28/cmd"] > 10


def test_nodes_die_with_a_killed_bringup_and_the_recording_isfinished(tmp_path, domain):
    proc, _ = _start(tmp_path, "--processes")
    children: list[int] = []
    try:
        _wait_for(_recording(tmp_path), 120, "the recording to grow")
        children = _children(proc.pid)
        assert len(children) == 4
        proc.kill()  # SIGKILL: no chance to clean up
        proc.wait(timeout=10)
        _wait_for(lambda: not any(_alive(c) for c in children), 30,
                  lambda: f"the four nodes to exit; alive: {_cmdlines(c for c in children if _alive(c))}")
    finally:
        proc.kill()
        for c in children:  # (a failure leaves no orphan to slow the rest of the suite)
            if _alive(c):
                os.kill(c, 9)
    assert finished(tmp_path / "run.mcap")  # the recorder got SIGTERM from the kernel and finished its file


def test_a_node_ends_itself_once_its_supervisor_is_gone(tmp_path, domain):
    """Two waypoint nodes whose parent, a shell, exits at once (so no parent-death signal is asked for): the one
    told its supervisor's pid (XT28_PARENT_PID, as xt28-bringup --processes sets it) ends by itself; the other,
    orphaned, keeps spinning until it is killed."""
    import subprocess
    import sys

    from xt28_msgs_py.layout import PARENT_PID_ENV

    route = routes_dir() / "forest_route.yaml"
    node = f'"{sys.executable}" -m xt28_waypoints.waypoint_node --ros-args -p route_file:="{route}"'
    script = (f'{PARENT_PID_ENV}=$$ {node} > "{tmp_path}/watched.log" 2>&1 & echo $!; '
              f'{node} > "{tmp_path}/orphan.log" 2>&1 & echo $!')
    env = {k: v for k, v in os.environ.items() if k != PARENT_PID_ENV}
    watched, orphan = map(int, subprocess.run(["sh", "-c", script], capture_output=True, text=True, env=env,
                                              timeout=30, check=True).stdout.split())
    try:
        _wait_for(lambda: not _alive(watched), 30, "the watched node to end")
        assert _alive(orphan)  # (the node does not end by itself: the watch ended the other)
    finally:
        for pid in (watched, orphan):
            if _alive(pid):
                os.kill(pid, 9)


@pytest.mark.parametrize("stop", ["shutdown", "sigint", None], ids=["shut-down-follows", "sigint-follows", "none"])
def test_an_error_of_spin_while_rclpy_shuts_down_is_a_clean_stop(stop):
    """A take that fails while rclpy's signal thread is still shutting the context down (``rclpy.ok()`` true when the
    error arrives; seen once: a policy node stopped by SIGINT under the suite's load exited 1 with pybind11's
    "Unable to convert call argument") ends the node as a stop, status 0, also where the Ctrl-C itself reaches Python
    while it waits; without a shutdown the error is the node's own and raised once SHUTDOWN_RACE_S (1 s here) has
    passed."""
    import subprocess
    import sys

    then = {"shutdown": "rclpy.shutdown", "sigint": "lambda: os.kill(os.getpid(), signal.SIGINT)", None: None}[stop]
    code = ("import os, signal, threading, rclpy, rclpy.node; from xt28_msgs_py import spin\n"
            f"spin.SHUTDOWN_RACE_S = {5.0 if stop else 1.0}\n"
            "def spin_failing(node):\n"
            f"    if {then is not None}: threading.Timer(0.2, {then}).start()\n"
            "    raise RuntimeError('Unable to convert call argument')\n"
            "rclpy.spin = spin_failing\n"
            "spin.run_node(lambda: rclpy.node.Node('racing'), args=[], prog='racing'); print('returned', flush=True)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    if stop:
        assert (r.returncode, r.stdout.strip()) == (0, "returned"), r.stderr[-2000:]
    else:
        assert r.returncode == 1 and "RuntimeError: Unable to convert call argument" in r.stderr, r.stderr[-2000:]
        assert "returned" not in r.stdout


def test_a_node_whose_supervisor_is_gone_ends_even_if_it_hangs_after_its_clean_up(tmp_path):
    """Once the supervisor is gone the kernel's limit stands: a node process that hangs after ``run_node`` has
    returned (in its interpreter's teardown, say) is still ended, CLEANUP_LIMIT_S on (3 s here)."""
    import subprocess
    import sys

    from xt28_msgs_py.layout import PARENT_PID_ENV

    code = ("import time, rclpy.node; from xt28_msgs_py import spin; spin.CLEANUP_LIMIT_S = 3; "
            "make = lambda: (n := rclpy.node.Node('orphan'), n.create_timer(0.2, lambda: print('spinning', "
            "flush=True)))[0]; spin.run_node(make, args=[], prog='orphan'); print('returned', flush=True); "
            "time.sleep(60)")
    # (the shell, its supervisor, lives on until the node spins, however slowly a loaded machine started it; its
    # clean-up then has 3 s, the loaded machine's margin)
    log = tmp_path / "orphan.log"
    script = (f'{PARENT_PID_ENV}=$$ "{sys.executable}" -c "{code}" > "{log}" 2>&1 & echo $!; '
              f'until grep -q spinning "{log}"; do sleep 0.1; done')
    pid = int(subprocess.run(["sh", "-c", script], capture_output=True, text=True, timeout=30, check=True).stdout)
    try:
        _wait_for(lambda: not _alive(pid), 30, "the orphaned node to be ended")
    finally:
        if _alive(pid):
            os.kill(pid, 9)
    assert "returned" in log.read_text()  # (its spin ended, then the hang was cut short)


def test_a_node_whose_clean_up_hangs_is_ended_saying_where(tmp_path):
    """A node ending on SIGTERM whose clean-up hangs in C with the GIL held (as rclpy's destroy_node was seen to,
    its supervisor gone: no Python thread can act) is ended CLEANUP_LIMIT_S later (1 s here) with status 1, its
    stacks on stderr (the node's log) naming where it hung."""
    import queue
    import signal
    import subprocess
    import sys
    import threading
    import time

    code = """
import re
import rclpy.node
from xt28_msgs_py import spin
spin.CLEANUP_LIMIT_S = 1
def hang(node):  # catastrophic backtracking: minutes inside the regex engine, which holds the GIL
    print("cleaning up", flush=True)
    re.match(r"(a+)+$", "a" * 40 + "b")
def make():
    node = rclpy.node.Node("stuck_cleanup")
    print("up", flush=True)
    return node
spin.run_node(make, args=[], prog="stuck", on_exit=hang)
"""
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line.strip()) for line in proc.stdout], daemon=True).start()
    try:
        assert lines.get(timeout=60) == "up"  # (rclpy's signal handlers in place)
        end = time.monotonic() + 30
        while True:  # SIGTERM until the node ends its spin (rclpy was seen to miss one: so does xt28's watch)
            proc.send_signal(signal.SIGTERM)
            try:
                assert lines.get(timeout=2.0) == "cleaning up"
                break
            except queue.Empty:
                assert time.monotonic() < end, "SIGTERM did not end the node's spin"
        t0 = time.monotonic()
        assert proc.wait(timeout=20) == 1
        assert time.monotonic() - t0 < 5
        stacks = proc.stderr.read()
        assert "Timeout" in stacks and " in hang\n" in stacks and " in run_node\n" in stacks, stacks
    finally:
        proc.kill()


@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_a_crashed_node_ends_the_bringup_with_its_name_and_the_vehicle_braked(tmp_path, domain, mode):
    """--processes: a SIGKILLed policy ends the run with its name and status 1, and the vehicle is braked by the
    watchdog first, recorded (in lockstep the simulator runs on without commands once none has come for
    policy_lost_s)."""
    import signal

    proc, log = _start(tmp_path, "--processes", "--mode", mode)
    try:
        _wait_for(_recording(tmp_path), 120, "the recording to grow")
        children = _children(proc.pid)
        policy = next(c for c in children if "policy" in Path(f"/proc/{c}/cmdline").read_text())
        os.kill(policy, signal.SIGKILL)
        assert proc.wait(timeout=60) == 1
    finally:
        proc.kill()
    text = log.read_text()
    assert "node 'policy' exited with code -9 before the route was complete" in text, text[-2000:]
    assert finished(tmp_path / "run.mcap")
    with AnyReader([tmp_path / "run.mcap"]) as reader:
        status = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                  if c.topic == "/xt28/sim/status"]
    values = diagnostic_values(status[-1])
    assert values["watchdog"] == "True" and values["braked"] == "True"  # braked by the watchdog, and recorded


def test_a_node_that_raises_in_one_process_ends_the_run_named_and_the_vehicle_braked(tmp_path, domain, monkeypatch,
                                                                                      capsys):
    """One process: a node's callback that raises ends the run with the node's name and status 1, the simulator
    runs on until its watchdog has braked the vehicle, and the recording is finished with it."""
    from xt28_policy import bringup, policy_node

    calls = {"n": 0}
    original = policy_node.PolicyNode._on_input

    def failing(self, key, msg):
        calls["n"] += 1
        if calls["n"] > 60:
            raise RuntimeError("an injected fault")
        return original(self, key, msg)

    monkeypatch.setattr(policy_node.PolicyNode, "_on_input", failing)
    out = tmp_path / "crash.mcap"
    assert bringup.main(["--route", str(ROUTE), "--terrain", "", "--policy", "classical", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "error: node 'xt28_policy' raised RuntimeError: an injected fault before the route was complete" in err, err
    assert finished(out)
    with AnyReader([out]) as reader:
        status = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                  if c.topic == "/xt28/sim/status"]
    values = diagnostic_values(status[-1])
    assert values["watchdog"] == "True" and values["braked"] == "True"  # braked by the watchdog, and recorded


@pytest.mark.parametrize("processes", [True, False])
def test_a_full_disk_ends_the_bringup_naming_the_recorder_and_what_it_wrote_is_recoverable(tmp_path, domain,
                                                                                          processes):
    """The recording's disk fills up mid-run (here: a file-size limit of 300 kB on the bring-up's processes, whose
    writes beyond it fail as on a full disk): the recorder ends with one line naming the file and why, the
    bring-up names the recorder and that line, says the recording is unfinished and exits 1, and
    xt28-mcap-recover makes what was written readable."""
    import resource
    import subprocess
    import sys

    from xt28_msgs_py.recovery import main as recover

    def small_disk() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))

    with open(tmp_path / "bringup.log", "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "xt28_policy.bringup", *(["--processes"] if processes else []),
                                 "--policy", "classical", "--out", str(tmp_path / "run.mcap")], stdout=log,
                                stderr=subprocess.STDOUT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"}, preexec_fn=small_disk)
        try:
            assert proc.wait(timeout=120) == 1
        finally:
            proc.kill()
    text = (tmp_path / "bringup.log").read_text()
    error = next(line for line in text.splitlines() if line.startswith("xt28-bringup: error:"))
    said = "node 'recorder' exited with code 2 (" if processes else "node 'xt28_recorder' raised RecordingError"
    assert said in error and "File too large" in error, text[-3000:]
    assert f"{tmp_path / 'run.mcap'} is unfinished" in error and error.count("xt28-mcap-recover") == 1  # (said once)
    assert recover([str(tmp_path / "run.mcap"), "-o", str(tmp_path / "recovered.mcap")]) == 0
    assert sum(counts_mcap(tmp_path / "recovered.mcap").values()) > 100


def test_a_stopped_node_that_does_not_exit_is_killed_reaped_and_named(monkeypatch, tmp_path):
    """The stop of a --processes run: a node that missed its SIGINT ends on the SIGTERM sent again after
    RESEND_S; one that ends on neither is asked for its stacks (to its log), SIGKILLed after the wait, reaped (its
    exit status -9, not None) and named, and the bring-up's warning says so; one that exits is left alone.  The
    nodes of one stop are waited for together: three that end on nothing get the stacks signal at the same time
    (waited for one after the other, each would have come a wait and a stacks wait after the one before)."""
    import signal
    import subprocess
    import sys

    from xt28_policy import bringup

    monkeypatch.setattr(bringup, "RESEND_S", 0.3)
    deaf = ("import faulthandler, signal, sys, time; faulthandler.register(signal.SIGUSR1, file=2, all_threads=True); "
            "[signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)]; print('up', flush=True); "
            "time.sleep(60)")
    missed = ("import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True); "
              "time.sleep(60)")
    # (the other takes SIGINT as Python does by default, also where it was started ignoring it: in the background)
    hears = ("import signal, time; signal.signal(signal.SIGINT, signal.default_int_handler); print('up', flush=True); "
             "time.sleep(60)")
    # (deaf too, and says when the stacks signal came: on the system's monotonic clock, the same in every process)
    timed = ("import signal, sys, time; [signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)]; "
             "signal.signal(signal.SIGUSR1, lambda *_: print('stacks', time.monotonic(), file=sys.stderr, "
             "flush=True)); "
             "print('up', flush=True); [time.sleep(60) for _ in range(2)]")
    procs = {name: subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True)
             for name, code in (("waypoints", deaf), ("policy", missed), ("sim", hears), ("recorder", timed),
                                ("extra", timed))}
    try:
        for proc in procs.values():
            assert proc.stdout.readline().strip() == "up"  # (its handlers in place)
        killed: list[str] = []
        bringup._stop(procs, ["waypoints", "policy", "sim", "recorder", "extra"], set(), 2.0, killed)
        assert killed == ["waypoints", "recorder", "extra"]
        assert all(procs[name].returncode == -signal.SIGKILL for name in killed)
        assert procs["policy"].returncode == -signal.SIGTERM and procs["sim"].returncode != 0
        stacks = procs["waypoints"].stderr.read()
        assert "Current thread" in stacks and "<module>" in stacks, stacks  # (what it was doing, in its log)
        came = [float(procs[name].stderr.read().split()[1]) for name in ("recorder", "extra")]
        assert abs(came[0] - came[1]) < 1.0, came  # (one after the other: 3 s apart)
    finally:
        for proc in procs.values():
            proc.kill()
            proc.wait()
    out = tmp_path / "run.mcap"
    out.with_suffix(".sim.log").write_text("Timeout (0:00:20)!\nThread 0x1 (most recent call first):\n")
    out.with_suffix(".recorder.log").write_text("Traceback (most recent call last):\nOSError: disk full\n")
    result = {"returncodes": {"recorder": 1, "waypoints": -9, "sim": 1, "policy": -9, "extra": -10},
              "killed": ["waypoints"], "exited": {"policy": (-9, "")}}
    assert bringup._unclean_stops(result, out) == {
        "waypoints": f"did not exit within {bringup.NODE_EXIT_WAIT_S:g} s of being stopped (SIGTERM sent again every "
                     "0.3 s) and was killed; its threads' stacks are in its log",
        "sim": f"exited with code 1 when stopped: its clean-up took over {bringup.CLEANUP_LIMIT_S} s; its threads' "
               "stacks are in its log",
        "recorder": "exited with code 1 when stopped (see its log)",
        "extra": "ended on the stacks signal: it hung outside its node's run, where no stacks are written"}


def test_a_node_writes_its_stacks_on_the_stacks_signal_and_goes_on():
    """What the bring-up asks of a node that has not ended: its threads' stacks on stderr (its log); the node
    spins on and then ends on SIGINT as usual."""
    import signal
    import subprocess
    import sys

    from xt28_msgs_py.layout import STACKS_SIGNAL

    # (it says 'spinning' from a timer: the signals below come once it spins, not while rclpy is still starting)
    code = ("import rclpy.node; from xt28_msgs_py import spin; "
            "make = lambda: (n := rclpy.node.Node('stacks'), n.create_timer(0.2, lambda: print('spinning', "
            "flush=True)))[0]; spin.run_node(make, args=[], prog='stacks'); print('ended', flush=True)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "spinning"
        proc.send_signal(STACKS_SIGNAL)
        stacks = ""
        while "in run_node" not in stacks:  # (the handler writes it at once; read it line by line)
            line = proc.stderr.readline()
            assert line, stacks
            stacks += line
        assert proc.poll() is None  # it goes on
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0 and "ended" in out, (proc.returncode, out[-500:], err[-2000:])
    finally:
        proc.kill()
        proc.wait()
