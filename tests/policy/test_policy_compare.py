"""``python -m xt28_policy.report RUN...``: training runs' evaluation curves in one PNG and a table of them."""

from __future__ import annotations

import json

from xt28_policy.report import METRICS_FIELDS, WALL_FIELDS, append_metrics, main, read_metrics


def _run(folder, run_json: dict, evaluations: list[tuple[int, float, float, int]], cpu_from: int | None = None):
    """A run folder with run.json and one metrics row per (steps, success, return, is_best); with ``cpu_from`` a
    state.json saying where its CPU time began, and 1.5 CPU-s per step in the rows (else none counted)."""
    folder.mkdir()
    (folder / "run.json").write_text(json.dumps(run_json))
    if cpu_from is not None:
        (folder / "state.json").write_text(json.dumps({"cpu_from_timesteps": cpu_from}))
    for steps, success, ret, best in evaluations:
        row = dict.fromkeys(METRICS_FIELDS, "")
        row.update(lesson=1, timesteps=steps, lesson_timesteps=steps, train_wall_s=steps / 100, success_rate=success,
                   normalised_return_mean=ret, normalised_return_std=0.05, is_best=best,
                   train_cpu_s="" if cpu_from is None else 1.5 * (steps - cpu_from))
        append_metrics(folder / "metrics.csv", row)
    return folder


def test_runs_are_compared_in_one_plot_and_a_table(tmp_path, capsys):
    paper = _run(tmp_path / "paper", {"ppo": {}, "run": {}, "init": None},
                 [(25_600, 0.0, 0.01, 1), (51_200, 0.35, 0.2, 1), (76_800, 0.15, 0.19, 0)])
    warm = _run(tmp_path / "warm", {"ppo": {"critic_warmup_steps": 50_000, "normalise_returns": True,
                                            "gamma": 0.995, "gae_lambda": 0.95, "use_sde": True,
                                            "sde_sample_freq": 8},
                                    "run": {"action_delay_steps": 1, "reward_k_d_m": 15.0}, "init": "classical"},
                [(0, 0.85, 0.79, 1), (25_600, 0.8, 0.78, 0)], cpu_from=0)
    later = _run(tmp_path / "later", {"run": {"wheel_actions": "speed"}}, [(48_000, 0.1, 0.3, 1)], cpu_from=24_000)
    png = tmp_path / "curves.png"
    assert main([str(paper), str(warm), str(later), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| run | steps | training wall time | CPU time | best evaluation (at step) | last evaluation |"
    assert out[2] == "| paper (the paper) | 76,800 | 0.21 h | not counted | 35 %, 0.200 (51,200) | 15 %, 0.190 |"
    assert out[3] == ("| warm (init classical, normalised returns, critic warm-up 50 k, gSDE every 8 steps, "
                      "gamma 0.995, action delay 1, heading scale 15 m) "
                      "| 25,600 | "
                      "0.07 h | 10.67 CPU-h | 85 %, 0.790 (0) | 80 %, 0.780 |")
    assert out[4] == ("| later (wheel speed commands) | 48,000 | 0.13 h | 10.00 CPU-h from step 24,000 "
                      "| 10 %, 0.300 (48,000) | 10 %, 0.300 |")


def test_a_folder_without_evaluations_is_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty"), "--out", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("compare: error: ") and "empty" in err and "\n" not in err


def test_metrics_without_the_machines_columns_are_the_runs_own(tmp_path):
    run = _run(tmp_path / "run", {}, [(25_600, 0.1, 0.2, 1), (51_200, 0.3, 0.4, 1)])
    rows, runs_own = read_metrics(run / "metrics.csv"), read_metrics(run / "metrics.csv", wall=False)
    assert [r["train_wall_s"] for r in rows] == ["256.0", "512.0"]
    assert runs_own == [{k: v for k, v in r.items() if k not in WALL_FIELDS} for r in rows]
    assert set(rows[0]) - set(runs_own[0]) == {"train_wall_s", "train_cpu_s", "steps_per_s"}
    assert read_metrics(tmp_path / "none.csv") == []


def test_metrics_of_an_earlier_version_take_the_new_columns(tmp_path):
    """A metrics.csv written before ``train_cpu_s`` (a run resumed by today's version): its header is rewritten
    with today's columns, its rows keep their values with the new column empty, and the new row has it."""
    import csv

    old_fields = [k for k in METRICS_FIELDS if k != "train_cpu_s"] + ["retired"]
    path = tmp_path / "metrics.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=old_fields)
        w.writeheader()
        w.writerow({**dict.fromkeys(old_fields, "x"), "timesteps": "25600", "retired": "kept"})
    with open(path, "a") as f:  # (a row with a value more than its header has: kept without it)
        f.write(",".join(["z"] * (len(old_fields) + 1)) + "\r\n")
    append_metrics(path, {**dict.fromkeys(METRICS_FIELDS, "y"), "timesteps": "51200", "train_cpu_s": "12.5"})
    header = path.read_text().splitlines()[0].split(",")
    assert header == [*METRICS_FIELDS, "retired"]
    old, odd, new = read_metrics(path)
    assert (old["timesteps"], old["train_cpu_s"], old["retired"], old["lesson"]) == ("25600", "", "kept", "x")
    assert odd["lesson"] == "z" and odd["train_cpu_s"] == "" and None not in odd
    assert (new["timesteps"], new["train_cpu_s"], new["retired"], new["lesson"]) == ("51200", "12.5", "", "y")
    inode = path.stat().st_ino
    append_metrics(path, {**dict.fromkeys(METRICS_FIELDS, "w"), "train_cpu_s": "13.0"})  # rewritten once only
    assert path.stat().st_ino == inode and [r["lesson"] for r in read_metrics(path)] == ["x", "z", "y", "w"]


def test_a_broken_state_of_a_run_is_one_line_naming_it(tmp_path, capsys):
    run = _run(tmp_path / "run", {}, [(25_600, 0.1, 0.2, 1)], cpu_from=0)
    (run / "state.json").write_text("{")
    assert main([str(run), "--out", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("compare: error: ") and f"'{run / 'state.json'}' is not a run's state" in err, err
