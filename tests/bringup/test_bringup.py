"""Bring-up: the four nodes drive a short route in one executor and as separate processes, recording it all."""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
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
    monkeypatch.setenv("ROS_DOMAIN_ID", str(100 + (abs(hash(request.node.name)) % 100)))
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.environ.get("AMENT_PREFIX_PATH", "") or str(Path(os.sys.prefix)))


def test_in_process_bringup_completes_the_route_and_records_it(tmp_path, domain):
    result = run_in_process(_config(tmp_path, "inproc"), progress=lambda _: None)
    assert result["complete"] and result["events"] == ["reached 0", "reached 1"]
    _check_recording(tmp_path / "inproc.mcap")


def test_separate_processes_on_loopback_complete_the_route(tmp_path, domain):
    result = run_processes(_config(tmp_path, "procs"), progress=lambda _: None)
    assert result["complete"], {n: (tmp_path / f"procs.{n}.log").read_text()[-500:] for n in result["returncodes"]}
    assert all(rc == 0 for rc in result["returncodes"].values()), result["returncodes"]
    _check_recording(tmp_path / "procs.mcap")


def test_bad_route_file_fails_clearly(tmp_path, capsys, domain):
    bad = tmp_path / "bad.yaml"
    bad.write_text("waypoints:\n  - {x: 1.0, heading_deg: 0}\n")
    assert main(["--route", str(bad), "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "'y'" in err
    assert not (tmp_path / "x.mcap").exists()
