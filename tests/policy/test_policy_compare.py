"""``python -m xt28_policy.report RUN...``: training runs' evaluation curves in one PNG and a table of them."""

from __future__ import annotations

import json

from xt28_policy.report import METRICS_FIELDS, WALL_FIELDS, append_metrics, main, read_metrics


def _run(folder, run_json: dict, evaluations: list[tuple[int, float, float, int]]):
    """A run folder with run.json and one metrics row per (steps, success, return, is_best)."""
    folder.mkdir()
    (folder / "run.json").write_text(json.dumps(run_json))
    for steps, success, ret, best in evaluations:
        row = dict.fromkeys(METRICS_FIELDS, "")
        row.update(lesson=1, timesteps=steps, lesson_timesteps=steps, train_wall_s=steps / 100, success_rate=success,
                   normalised_return_mean=ret, normalised_return_std=0.05, is_best=best)
        append_metrics(folder / "metrics.csv", row)
    return folder


def test_runs_are_compared_in_one_plot_and_a_table(tmp_path, capsys):
    paper = _run(tmp_path / "paper", {"ppo": {}, "run": {}, "init": None},
                 [(25_600, 0.0, 0.01, 1), (51_200, 0.35, 0.2, 1), (76_800, 0.15, 0.19, 0)])
    warm = _run(tmp_path / "warm", {"ppo": {"critic_warmup_steps": 50_000, "normalise_returns": True,
                                            "gamma": 0.995, "gae_lambda": 0.95, "use_sde": True,
                                            "sde_sample_freq": 8},
                                    "run": {"action_delay_steps": 1, "reward_k_d_m": 15.0}, "init": "classical"},
                [(0, 0.85, 0.79, 1), (25_600, 0.8, 0.78, 0)])
    png = tmp_path / "curves.png"
    assert main([str(paper), str(warm), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out.splitlines()
    assert out[2] == "| paper (the paper) | 76,800 | 0.21 h | 35 %, 0.200 (51,200) | 15 %, 0.190 |"
    assert out[3] == ("| warm (init classical, normalised returns, critic warm-up 50 k, gSDE every 8 steps, "
                      "gamma 0.995, action delay 1, heading scale 15 m) "
                      "| 25,600 | "
                      "0.07 h | 85 %, 0.790 (0) | 80 %, 0.780 |")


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
    assert set(rows[0]) - set(runs_own[0]) == {"train_wall_s", "steps_per_s"}
    assert read_metrics(tmp_path / "none.csv") == []
