"""Bring-up: the four nodes drive a short route in one executor and as separate processes, recording it all."""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from ros_domains import ros_domain
from rosbags.highlevel import AnyReader

from xt28_policy.bringup import BringupConfig, main, run_in_process, run_processes
from xt28_waypoints.route import routes_dir

ROUTE = routes_dir() / "lesson1_straight.yaml"
STATE_TOPICS = ["/clock", "/xt28/joint_states", "/xt28/imu", "/xt28/odom", "/xt28/wheel_contact", "/xt28/elevation"]


def _config(tmp_path: Path, name: str) -> BringupConfig:
    return BringupConfig(route=ROUTE, terrain="", lesson=1, policy="classical", out=tmp_path / f"{name}.mcap",
                         max_sim_s=90.0)


def _counts_rosbags(path: Path) -> Counter:
    counts: Counter = Counter()
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)  # every message decodes
            counts[connection.topic] += 1
    return counts


def _counts_mcap(path: Path) -> Counter:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return Counter({summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()})


def _check_recording(path: Path) -> Counter:
    counts = _counts_rosbags(path)
    assert counts == _counts_mcap(path)  # an independent reader reads every message the file says it holds
    # every state goes out on all six streams; the recorder may join (best-effort discovery) after the
    # very first one went out on some of them, never later
    states = [counts[t] for t in STATE_TOPICS]
    assert max(states) - min(states) <= 1 and min(states) > 200  # (the route takes 250-550 steps)
    assert counts["/xt28/cmd"] > 200 and counts["/xt28/target"] >= 2 and counts["/xt28/route/progress"] >= 2
    return counts


@pytest.fixture
def domain(monkeypatch, request):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain(100 + abs(hash(request.node.name)) % 100)))
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.environ.get("AMENT_PREFIX_PATH", "") or str(Path(os.sys.prefix)))


@pytest.fixture(scope="module")
def route_runs(tmp_path_factory):
    """The route driven once in one process and twice as separate processes: {mode: [(result, mcap), ...]}."""
    runs: dict[str, list] = {"inproc": [], "procs": []}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("AMENT_PREFIX_PATH", os.environ.get("AMENT_PREFIX_PATH", "") or str(Path(os.sys.prefix)))
        for i, (mode, run) in enumerate((("procs", run_processes), ("inproc", run_in_process),
                                         ("procs", run_processes))):
            mp.setenv("ROS_DOMAIN_ID", str(ros_domain(os.getpid() + i)))
            cfg = _config(tmp_path_factory.mktemp(f"{mode}{i}"), mode)
            runs[mode].append((run(cfg, progress=lambda _: None), cfg.out))
    return runs


def _sim_time_streams(path: Path) -> dict[str, list]:
    """What a recording holds in sim time: per topic the raw messages, a message sent again (the lockstep
    heartbeat re-publishes a state that got no command) once; the route's events as (stamp, values) (their
    status name holds the node's name, which differs between the two ways of running).  Left out: the status
    topics and the periodic route progress (sent on wall-time or sim-time timers, with the values of the moment)."""
    streams: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for c, _, raw in reader.messages():
            if c.topic.endswith("/status"):
                continue
            item = bytes(raw)
            if c.topic.endswith("/route/progress"):
                msg = reader.deserialize(raw, c.msgtype)
                values = {kv.key: kv.value for kv in msg.status[0].values}
                if not values["event"]:
                    continue
                item = (_ns(msg.header.stamp), values)
            stream = streams.setdefault(c.topic, [])
            if not stream or stream[-1] != item:
                stream.append(item)
    return streams


@pytest.mark.parametrize("mode", ["inproc", "procs"])
def test_the_bringup_completes_the_route_and_records_it(route_runs, mode):
    for result, mcap in route_runs[mode]:
        _check_completed_route(result, mcap, mode)


def _check_completed_route(result: dict, mcap: Path, mode: str) -> None:
    logs = {n: mcap.with_suffix(f".{n}.log").read_text()[-500:] for n in result.get("returncodes", {})}
    assert result["complete"], logs
    assert all(rc == 0 for rc in result.get("returncodes", {}).values()), result["returncodes"]
    _check_recording(mcap)
    if mode == "inproc":
        assert result["events"] == ["reached 0", "reached 1"]
    # the recording ends with the route: no state after the one that completed it, and no command for it
    with AnyReader([mcap]) as reader:
        progress = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                    if c.topic == "/xt28/route/progress"]
        states = [reader.deserialize(raw, c.msgtype).header.stamp for c, _, raw in reader.messages()
                  if c.topic == "/xt28/joint_states"]
        cmd_type = next(c.msgtype for c in reader.connections if c.topic == "/xt28/cmd")
        # (a command the policy sent again, answering a state the heartbeat sent again, counted once)
        commands = [reader.deserialize(raw, cmd_type).header.stamp for raw in _sim_time_streams(mcap)["/xt28/cmd"]]
        # the recording holds the waypoint node's start-up target (stamp 0) first, whatever the start-up timing
        first_target = next(reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                            if c.topic == "/xt28/target")
    done = next(m for m in progress if {kv.key: kv.value for kv in m.status[0].values}.get("complete") == "true")
    assert states[-1] == done.header.stamp and commands[-1] != done.header.stamp
    # and it begins with the run: the first state and the command that answered it
    assert commands[0] == states[0] and len(set(map(_ns, commands))) == len(commands)
    assert _ns(first_target.header.stamp) == 0, (mcap, first_target.header.stamp)


def _ns(stamp) -> int:
    return stamp.sec * 10**9 + stamp.nanosec


@pytest.mark.parametrize("other", ["procs", "inproc"])
def test_the_same_seed_gives_the_same_recording(route_runs, other):
    """Two runs as separate processes, and a run in one process against the first of them: the same messages
    in sim time, bit for bit (lockstep), the route's events the same at the same stamps."""
    first = route_runs["procs"][0][1]
    second = route_runs["procs"][1][1] if other == "procs" else route_runs["inproc"][0][1]
    a, b = _sim_time_streams(first), _sim_time_streams(second)
    assert sorted(a) == sorted(b)
    for topic in a:
        same = next((i for i, (x, y) in enumerate(zip(a[topic], b[topic], strict=False)) if x != y), None)
        assert same is None and len(a[topic]) == len(b[topic]), (topic, same, len(a[topic]), len(b[topic]))
    assert len(a["/xt28/cmd"]) > 200 and len(a["/xt28/route/progress"]) == 2


def test_bad_route_file_fails_clearly(tmp_path, capsys, domain):
    bad = tmp_path / "bad.yaml"
    bad.write_text("waypoints:\n  - {x: 1.0, heading_deg: 0}\n")
    assert main(["--route", str(bad), "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "'y'" in err
    assert not (tmp_path / "x.mcap").exists()


# ------------------------------------------------------------------ signals and supervision
def _start(tmp_path: Path, *args: str, own_group: bool = False):
    """xt28-bringup on the forest route as a process (``own_group``: leading a process group of its own, as a
    shell's foreground job does)."""
    import subprocess
    import sys

    log = open(tmp_path / "bringup.log", "w")
    # the default forest route: minutes of driving, so that the run is stopped while it drives
    proc = subprocess.Popen([sys.executable, "-m", "xt28_policy.bringup", "--policy", "classical",
                             "--out", str(tmp_path / "run.mcap"), *args],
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


def _finished(path: Path) -> bool:
    """An MCAP with its summary and footer (what an unfinished file lacks)."""
    with open(path, "rb") as f:
        return make_reader(f).get_summary() is not None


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
    assert _finished(tmp_path / "run.mcap") and _counts_mcap(tmp_path / "run.mcap")["/xt28/cmd"] > 10


def test_ctrl_c_in_a_terminal_finishes_the_recording(tmp_path, domain):
    """A terminal's Ctrl-C is SIGINT to the whole foreground process group: the --processes bring-up and its four
    nodes get it at once, and the recording is finished all the same, no node left behind."""
    import signal

    proc, log = _start(tmp_path, "--processes", own_group=True)
    children: list[int] = []
    try:
        _wait_for(_recording(tmp_path), 120, "the recording to grow")
        children = _children(proc.pid)
        assert len(children) == 4 and all(os.getpgid(c) == proc.pid for c in children)  # (one group)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=60) == 128 + signal.SIGINT
        _wait_for(lambda: not any(_alive(c) for c in children), 30, "the four nodes to exit")
    finally:
        proc.kill()
        for c in children:
            if _alive(c):
                os.kill(c, signal.SIGKILL)
    assert "stopped by SIGINT; recording finished" in log.read_text()
    assert _finished(tmp_path / "run.mcap") and _counts_mcap(tmp_path / "run.mcap")["/xt28/cmd"] > 10


def test_nodes_die_with_a_killed_bringup_and_the_recording_is_finished(tmp_path, domain):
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
    assert _finished(tmp_path / "run.mcap")  # the recorder got SIGTERM from the kernel and finished its file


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


def test_a_node_whose_supervisor_is_gone_ends_even_if_it_hangs_after_its_clean_up(tmp_path):
    """Once the supervisor is gone the kernel's limit stands: a node process that hangs after ``run_node`` has
    returned (in its interpreter's teardown, say) is still ended, CLEANUP_LIMIT_S on (1 s here)."""
    import subprocess
    import sys

    from xt28_msgs_py.layout import PARENT_PID_ENV

    code = ("import time, rclpy.node; from xt28_msgs_py import spin; spin.CLEANUP_LIMIT_S = 1; "
            "spin.run_node(lambda: rclpy.node.Node('orphan'), args=[], prog='orphan'); print('returned', flush=True); "
            "time.sleep(60)")
    # (the shell, its supervisor, lives on 3 s: the node is spinning when it goes)
    script = f'{PARENT_PID_ENV}=$$ "{sys.executable}" -c "{code}" > "{tmp_path}/orphan.log" 2>&1 & echo $!; sleep 3'
    pid = int(subprocess.run(["sh", "-c", script], capture_output=True, text=True, timeout=30, check=True).stdout)
    try:
        _wait_for(lambda: not _alive(pid), 30, "the orphaned node to be ended")
    finally:
        if _alive(pid):
            os.kill(pid, 9)
    assert "returned" in (tmp_path / "orphan.log").read_text()  # (its spin ended, then the hang was cut short)


def test_a_node_whose_clean_up_hangs_is_ended_by_the_kernel(tmp_path):
    """A node ending on SIGTERM whose clean-up hangs in C with the GIL held (as rclpy's destroy_node was seen to,
    its supervisor gone: no Python thread can act) is ended by SIGALRM, CLEANUP_LIMIT_S later (1 s here)."""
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
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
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
        assert proc.wait(timeout=20) == -signal.SIGALRM
        assert time.monotonic() - t0 < 5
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
    assert _finished(tmp_path / "run.mcap")
    with AnyReader([tmp_path / "run.mcap"]) as reader:
        status = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                  if c.topic == "/xt28/sim/status"]
    values = {kv.key: kv.value for kv in status[-1].status[0].values}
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
    assert _finished(out)
    with AnyReader([out]) as reader:
        status = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                  if c.topic == "/xt28/sim/status"]
    values = {kv.key: kv.value for kv in status[-1].status[0].values}
    assert values["watchdog"] == "True" and values["braked"] == "True"  # braked by the watchdog, and recorded


@pytest.mark.parametrize(("processes", "introspection"), [(False, False), (True, False), (False, True)])
def test_max_sim_s_is_simulated_time_in_both_modes(tmp_path, domain, processes, introspection):
    """--max-sim-s 5 ends the run after exactly 5 s of simulated time, however fast the machine is (one process
    also with the nodes' introspection services kept)."""
    cfg = BringupConfig(route=ROUTE, terrain="", lesson=1, policy="classical", out=tmp_path / "run.mcap",
                        max_sim_s=5.0, introspection=introspection)
    result = (run_processes if processes else run_in_process)(cfg, progress=lambda _: None)
    assert not result["complete"]
    with AnyReader([tmp_path / "run.mcap"]) as reader:
        clocks = [reader.deserialize(raw, c.msgtype).clock for c, _, raw in reader.messages() if c.topic == "/clock"]
        status = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                  if c.topic == "/xt28/sim/status"]
    last = clocks[-1].sec + clocks[-1].nanosec * 1e-9
    first_state_s = 1 / 12  # (the reset leaves sim time at one control period)
    assert last == pytest.approx(first_state_s + 5.0, abs=1e-6)
    assert {kv.key: kv.value for kv in status[-1].status[0].values}["time_up"] == "True"


def test_one_process_reads_its_route_terrain_and_actor_once(tmp_path, domain, monkeypatch, capsys):
    """xt28-bringup in one process: the route file, the terrain and the actor are each loaded once, for the checks
    before the nodes start, the nodes and the report (#16: "nothing loaded three times")."""
    from xt28_policy import actor, bringup
    from xt28_sim import terrain_spec
    from xt28_waypoints import route, waypoint_node

    calls: Counter = Counter()

    def counted(name, function):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return function(*args, **kwargs)
        return wrapper

    route_loader = counted("route", route.load_route)
    for module in (route, bringup, waypoint_node):
        monkeypatch.setattr(module, "load_route", route_loader)
    monkeypatch.setattr(terrain_spec, "_load", counted("terrain", terrain_spec._load))
    monkeypatch.setattr(terrain_spec, "_LOADED", terrain_spec.OrderedDict())  # (nothing from earlier tests)
    monkeypatch.setattr(actor, "load_actor", counted("actor", actor.load_actor))
    out = tmp_path / "once.mcap"
    assert bringup.main(["--policy", "classical", "--max-sim-s", "1", "--out", str(out)]) == 0
    assert "figure" in capsys.readouterr().out  # (the report was written, with the terrain and the route)
    assert calls == {"route": 1, "terrain": 1, "actor": 1}
