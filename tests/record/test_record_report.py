"""xt28-report on a recorded synthetic run: the numbers come from the messages (hand-worked values)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from record_helpers import DT_NS, NS, write_synthetic_run

from xt28_msgs_py import conventions
from xt28_msgs_py.run_log import load_run
from xt28_policy.recording_report import main, mechanical_energy_j, summarise

STEPS = 121
SPAN_S = (STEPS - 1) * DT_NS * 1e-9  # 10 s of sim time at 12 Hz


@pytest.fixture(scope="module")
def run_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("report") / "run.mcap"
    write_synthetic_run(path, steps=STEPS, chunk_size=8192)
    return path


def test_summary_numbers_are_the_messages(run_file: Path):
    s = summarise(load_run(run_file))
    assert s["finished"] and s["namespace"] == NS
    assert s["messages"][f"{NS}/{conventions.TOPIC_ODOM}"] == STEPS
    assert s["sim_duration_s"] == pytest.approx(SPAN_S)
    assert s["distance_m"] == pytest.approx(1.0 * SPAN_S)  # 1 m/s along x
    assert s["speed_mps"]["mean"] == pytest.approx(1.0) and s["speed_mps"]["max"] == pytest.approx(1.0)
    assert s["roll_deg"]["max"] == pytest.approx(math.degrees(0.05))
    assert s["pitch_deg"]["max"] == pytest.approx(0.0, abs=1e-9)
    assert s["slip"]["mean"] == pytest.approx(0.1) and s["slip"]["p95"] == pytest.approx(0.1)
    assert set(s["slip"]["per_wheel_mean"]) == set(conventions.WHEEL_NAMES)
    assert s["wheel_load"]["min"] == pytest.approx(1 / 6) and s["wheel_load"]["max"] == pytest.approx(1 / 6)
    # 14 joints x 1 rad/s x 100 N m = 1.4 kW for 10 s = 14 kJ over 10 m
    assert s["energy"]["work_kj"] == pytest.approx(1.4 * SPAN_S)
    assert s["energy"]["mean_power_kw"] == pytest.approx(1.4)
    assert s["energy"]["kj_per_m"] == pytest.approx(1.4)
    assert s["commands"] == {"count": STEPS, "brake_requests": len(range(0, STEPS, 4))}
    assert s["waypoints"]["reached"] == 2 and s["waypoints"]["missed"] == 0 and s["waypoints"]["waypoints"] == 3
    assert not s["waypoints"]["complete"] and len(s["waypoints"]["events"]) == 2
    assert s["normalised_return"] == pytest.approx(0.42)


def test_energy_counts_only_positive_power():
    t = np.array([0.0, 1.0, 2.0])
    qd = np.array([[1.0, -1.0], [1.0, -1.0], [1.0, -1.0]])
    tau = np.array([[10.0, 10.0], [10.0, 10.0], [30.0, 10.0]])  # joint 2 brakes: no work counted
    assert mechanical_energy_j(t, qd, tau) == pytest.approx(0.5 * (10 + 10) + 0.5 * (10 + 30))


def test_cli_prints_the_summary_and_writes_figure_and_json(run_file: Path, tmp_path: Path, capsys):
    png, js = tmp_path / "fig.png", tmp_path / "summary.json"
    assert main([str(run_file), "--terrain", "forest_route", "-o", str(png), "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "2 reached, 0 missed of 3" in out and "normalised return 0.420" in out
    assert "14.0 kJ, mean 1.40 kW, 1.40 kJ/m" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert json.loads(js.read_text())["distance_m"] == pytest.approx(SPAN_S)


def test_unfinished_recording_is_reported_up_to_its_last_chunk(run_file: Path, tmp_path: Path, capsys):
    cut = tmp_path / "cut.mcap"
    data = run_file.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert main([str(cut), "-o", str(tmp_path / "cut.png")]) == 0
    out = capsys.readouterr().out
    assert "(unfinished: complete chunks only)" in out
    assert 0 < summarise(load_run(cut))["messages"][f"{NS}/{conventions.TOPIC_ODOM}"] < STEPS


def test_cli_names_a_bad_terrain_and_a_missing_file(run_file: Path, tmp_path: Path, capsys):
    assert main([str(run_file), "--terrain", "no_such_forest", "-o", str(tmp_path / "x.png")]) == 2
    assert "terrain 'no_such_forest' is neither a shipped terrain" in capsys.readouterr().err
    assert main([str(tmp_path / "missing.mcap")]) == 2
    assert "no such recording" in capsys.readouterr().err
