"""Bring-up: the four nodes drive a short route in one executor and as separate processes, recording it all."""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import pytest
from bringup_helpers import ROUTE, counts_mcap, long_drive_on_a_plane
from ros_domains import ros_domain
from rosbags.highlevel import AnyReader

from xt28_msgs_py.layout import diagnostic_values
from xt28_policy.bringup import BringupConfig, main, run_in_process, run_processes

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


def _check_recording(path: Path) -> Counter:
    counts = _counts_rosbags(path)
    assert counts == counts_mcap(path)  # an independent reader reads every message the file says it holds
    # every state goes out on all six streams; the recorder may join (best-effort discovery) after the
    # very first one went out on some of them, never later
    states = [counts[t] for t in STATE_TOPICS]
    assert max(states) - min(states) <= 1 and min(states) > 200  # (the route takes 250-550 steps)
    assert counts["/xt28/cmd"] > 200 and counts["/xt28/target"] >= 2 and counts["/xt28/route/progress"] >= 2
    return counts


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
                values = diagnostic_values(msg)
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
    unclean = {n: (rc, mcap.with_suffix(f".{n}.log").read_text()[-3000:])  # (a hung clean-up's stacks in its log)
               for n, rc in result.get("returncodes", {}).items() if rc != 0}
    assert not unclean, (result["returncodes"], result.get("killed"), unclean)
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
    done = next(m for m in progress if diagnostic_values(m).get("complete") == "true")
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


def test_the_node_processes_start_with_malloc_on_huge_pages(tmp_path, monkeypatch):
    """--processes: each node's environment has glibc's malloc on huge pages added (xt28_sim.malloc), the rest kept."""
    from xt28_policy.bringup import _NodeProcesses

    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    monkeypatch.setenv("XT28_SOMETHING_OF_THE_CALLERS", "kept")
    env = _NodeProcesses(_config(tmp_path, "env"))._env
    assert env["GLIBC_TUNABLES"] == "glibc.malloc.hugetlb=1" and env["XT28_SOMETHING_OF_THE_CALLERS"] == "kept"


def test_bad_route_file_fails_clearly(tmp_path, capsys, domain):
    bad = tmp_path / "bad.yaml"
    bad.write_text("waypoints:\n  - {x: 1.0, heading_deg: 0}\n")
    assert main(["--route", str(bad), "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "'y'" in err
    assert not (tmp_path / "x.mcap").exists()


# ------------------------------------------------------------------ signals and supervision


@pytest.mark.parametrize(("processes", "introspection"), [(False, False), (True, False), (False, True)])
def test_max_sim_s_is_simulated_time_in_both_modes(tmp_path, domain, processes, introspection):
    """--max-sim-s 5 ends the run after exactly 5 s of simulated time, however fast the machine is (one process
    also with the nodes' introspection services kept)."""
    terrain, route = long_drive_on_a_plane(tmp_path)
    cfg = BringupConfig(route=route, terrain=str(terrain), policy="classical", out=tmp_path / "run.mcap",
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
    assert diagnostic_values(status[-1])["time_up"] == "True"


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


@pytest.mark.parametrize("processes", [False, True])
def test_an_output_that_cannot_be_written_is_refused_before_any_node(tmp_path, capsys, domain, processes):
    (tmp_path / "taken.mcap").mkdir()
    blocked = tmp_path / "file"
    blocked.write_text("a file, not a folder")
    for out, says in ((tmp_path / "taken.mcap", "is a folder"), (blocked / "run.mcap", "its folder cannot be made")):
        assert main(["--out", str(out), "--policy", "classical", *(["--processes"] if processes else [])]) == 2
        line = capsys.readouterr().err.strip()
        assert line.startswith("xt28-bringup: error: --out") and str(out) in line and says in line and "\n" not in line
