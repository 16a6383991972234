"""Evaluation: deterministic episodes on the held-out terrain, the summary and the files of xt28-evaluate."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from xt28_policy.envs import MAX_TRAIN_ENVS, eval_terrain_seed
from xt28_policy.errors import ExportError, PolicyConfigError
from xt28_policy.evaluate import Episode, LessonResult, evaluate_spec, format_table, main


def _result() -> LessonResult:
    eps = (Episode(0, "target_reached", 0.6, 200, True), Episode(1, "time_limit", 0.2, 400, False),
           Episode(2, "time_limit", 0.1, 400, False), Episode(3, "roll_limit", -0.1, 50, False))
    return LessonResult(1, 10_001, eps)


def test_summary_hand_worked():
    r = _result()
    assert r.success_rate == 0.25
    assert r.return_mean == pytest.approx(0.2)
    assert r.return_std == pytest.approx(np.std([0.6, 0.2, 0.1, -0.1]))
    assert r.reasons == {"time_limit": 2, "target_reached": 1, "roll_limit": 1}
    assert "| 1 | 4 | 25 % | 0.200 ±" in format_table("x", [r])


def test_misses_are_summarised_at_their_closest_by_medians():
    eps = (Episode(0, "target_reached", 0.8, 200, True, 0.1, 0.05, -2.0, 0.5),
           Episode(1, "passed_target", 0.4, 250, False, 0.6, -0.6, 20.0, 1.0),
           Episode(2, "passed_target", 0.4, 250, False, 0.2, 0.1, -12.0, 0.8),
           Episode(3, "time_limit", 0.1, 400, False, 3.0, 0.3, 5.0, 0.0))
    r = LessonResult(1, 10_001, eps)
    assert r.misses == dict(n=3, distance_m=0.6, line_offset_m=0.3, heading_error_deg=12.0, speed_mps=0.8)
    assert "0.60 m away, 0.30 m off the line, 12.0° off its heading, at 0.80 m/s" in format_table("x", [r])
    assert LessonResult(1, 10_001, eps[:1]).misses == {"n": 0}
    # an episode without a closest approach (none measured) counts in no median and is null in the JSON
    unmeasured = LessonResult(1, 10_001, (*eps, Episode(4, "time_limit", 0.0, 400, False)))
    assert unmeasured.misses == r.misses
    assert json.loads(json.dumps(unmeasured.summary(), allow_nan=False))["episodes"][4]["closest_m"] is None
    assert format_table("x", [LessonResult(1, 10_001, eps[:1])]).splitlines()[-1].endswith("| none |")


def test_an_episodes_closest_approach_is_where_the_env_judged_it():
    """The closest approach of a real episode agrees with how it ended: a reached target was within the env's
    0.3 m; a target driven past was passed off its line or heading (else the env would have judged it reached)."""
    from xt28_sim.reward import TARGET_DISTANCE_M, TARGET_HEADING_RAD

    for e in evaluate_spec("classical", 1, n_episodes=2).episodes:
        assert np.isfinite([e.closest_m, e.closest_line_offset_m, e.closest_heading_error_deg,
                            e.closest_speed_mps]).all()
        assert abs(e.closest_line_offset_m) <= e.closest_m + 1e-9
        if e.success:
            assert e.closest_m < TARGET_DISTANCE_M
        elif e.reason == "passed_target":
            assert e.closest_m >= TARGET_DISTANCE_M or abs(e.closest_heading_error_deg) >= np.degrees(
                TARGET_HEADING_RAD) - 1e-9


def test_eval_terrain_is_kept_apart():
    assert eval_terrain_seed(1) == 10_001 and eval_terrain_seed(4) == 10_004
    assert eval_terrain_seed(1) >= MAX_TRAIN_ENVS
    with pytest.raises(PolicyConfigError, match="eval terrain seed base"):
        eval_terrain_seed(1, base=5)


def test_classical_episode_is_deterministic():
    a, b = (evaluate_spec("classical", 1, n_episodes=1) for _ in range(2))
    assert a.episodes == b.episodes and a.terrain_seed == 10_001


@pytest.mark.parametrize(("actor", "expected"), [("classical", "False"), ("shipped", "1")])
def test_an_evaluation_worker_imports_torch_only_for_a_network_and_runs_it_on_one_thread(actor, expected):
    """The controller's episodes go without torch (~1.5 CPU-s a process where it is not preloaded: a Ray task's
    worker, ``--workers 1``); a network's worker imports it with the actor and runs it on one thread."""
    import subprocess
    import sys

    probe = ("import sys; from xt28_policy.actor import pack_actor; from xt28_policy.evaluate import _worker; "
             f"_worker(pack_actor({actor!r}), 1, 0, []); torch = sys.modules.get('torch'); "
             "print(torch.get_num_threads() if torch else False)")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.split("\n")[-2] == expected, out.stdout + out.stderr


def test_cli_writes_json_csv_md(tmp_path, capsys):
    assert main(["classical", "--lessons", "1", "--episodes", "1", "--out", str(tmp_path)]) == 0
    assert "| lesson |" in capsys.readouterr().out
    summary = json.loads((tmp_path / "evaluation.json").read_text())["lessons"][0]
    assert summary["lesson"] == 1 and summary["n_episodes"] == 1 and len(summary["episodes"]) == 1
    rows = list(csv.DictReader(open(tmp_path / "evaluation.csv")))
    assert rows[0]["seed"] == "0" and rows[0]["reason"] == summary["episodes"][0]["reason"]
    assert float(rows[0]["closest_m"]) == pytest.approx(summary["episodes"][0]["closest_m"], abs=1e-4)
    assert summary["misses_at_closest"]["n"] == sum(not e["success"] for e in summary["episodes"])
    assert (tmp_path / "evaluation.md").read_text().startswith("Actor: classical")


def test_a_configured_classical_controller_is_an_actor_spec(tmp_path, monkeypatch):
    """``classical:FILE.json`` loads the controller with those fields of its configuration (the rest default);
    a missing, malformed or oversized file, or an unknown field, is one error naming the file."""
    from xt28_policy.actor import load_actor
    from xt28_policy.classical import ClassicalConfig
    cfg = tmp_path / "tuned.json"
    cfg.write_text(json.dumps({"cruise_speed_mps": 0.5, "avoid_range_m": [1.0, 7.25]}))
    actor = load_actor(f"classical:{cfg}")
    assert actor.config == ClassicalConfig(cruise_speed_mps=0.5, avoid_range_m=(1.0, 7.25))
    assert actor.name.endswith("configured by tuned.json")
    assert evaluate_spec(f"classical:{cfg}", 1, n_episodes=1).episodes != evaluate_spec("classical", 1, 1).episodes
    # a relative file is resolved where the spec is given, so that workers started elsewhere find it
    from xt28_policy.actor import resolve_spec

    monkeypatch.chdir(tmp_path)
    assert resolve_spec("classical:tuned.json") == f"classical:{cfg.resolve()}"
    assert resolve_spec("classical") == "classical" and resolve_spec("shipped") == "shipped"
    for text, expected in (("{\"cruise_speed\": 1}", "unknown ClassicalConfig field 'cruise_speed'"),
                           ("[1, 2", "is not valid JSON"), ("[1, 2]", "must be an object of ClassicalConfig"),
                           (" " * 70_000, "expected at most 65536")):
        cfg.write_text(text)
        with pytest.raises(ExportError, match="tuned.json") as info:
            load_actor(f"classical:{cfg}")
        assert expected in str(info.value)
    with pytest.raises(ExportError, match="nope.json' not found"):
        load_actor(f"classical:{tmp_path / 'nope.json'}")


def test_a_packed_actor_loads_where_its_files_are_not(tmp_path):
    """What the episodes' workers get (``pack_actor``): the spec with its files' contents, so that a worker on
    another machine of a cluster loads the same actor though the files are not there."""
    import shutil

    from xt28_policy.actor import SHIPPED_POLICY, load_actor, load_packed, pack_actor

    shutil.copy(SHIPPED_POLICY, tmp_path / "mine.pt")
    shutil.copy(SHIPPED_POLICY.with_suffix(".json"), tmp_path / "mine.json")
    cfg = tmp_path / "tuned.json"
    cfg.write_text(json.dumps({"cruise_speed_mps": 0.5}))
    obs = np.zeros((2, 634), np.float32)
    obs[:, 34:] = 0.5
    obs[:, 0:2] = [[0.5, 0.1], [0.2, -0.3]]
    for spec in (str(tmp_path / "mine.pt"), f"classical:{cfg}"):
        original = load_actor(spec)
        packed = pack_actor(spec)
        moved = tmp_path / "gone"
        moved.mkdir(exist_ok=True)
        for p in (tmp_path / "mine.pt", tmp_path / "mine.json", cfg):
            if p.exists():
                p.rename(moved / p.name)
        actor = load_packed(packed)  # (the files it was packed from are gone)
        assert actor.name == original.name and np.array_equal(actor(obs), original(obs))
        assert load_packed(packed) is actor  # (once per process)
        for p in moved.iterdir():
            p.rename(tmp_path / p.name)
    assert pack_actor("classical").files == ()
    assert load_packed(pack_actor("classical")).name == load_actor("classical").name
    assert pack_actor("shipped").digest == pack_actor(SHIPPED_POLICY).digest  # (the same files)
    with pytest.raises(ExportError, match="nope.json' not found"):
        pack_actor(f"classical:{tmp_path / 'nope.json'}")


def test_a_residual_networks_episodes_in_worker_processes_are_those_it_drives_in_the_trainer(small_model):
    """``network_episodes`` (the training's evaluation split over processes, ``xt28-train --eval-workers``) of a
    residual run's network: the same episodes, bit for bit, as SB3's deterministic action added to the
    controller's in this process (a plain run's: the all-deviations run of test_policy_deviations.py); and with
    one chunk, run in this process, torch's generator and threads are left as they were."""
    import torch

    from xt28_policy.actor import CLASSICAL
    from xt28_policy.classical import ClassicalConfig, config_dict
    from xt28_policy.config import PPOConfig
    from xt28_policy.envs import ResidualOnClassical, make_env
    from xt28_policy.evaluate import network_episodes, run_episodes
    from xt28_policy.export import NETWORK_KEYS, actor_state_dict

    network = {k: getattr(PPOConfig(), k) for k in NETWORK_KEYS}
    state = actor_state_dict(small_model.policy.state_dict())
    ts, seeds, slower = eval_terrain_seed(1), [0, 1], ClassicalConfig(cruise_speed_mps=0.5)
    residual = {"residual": CLASSICAL, "residual_channels": ["pistons", "wheels"], "residual_on": "actions",
                "classical_config": config_dict(slower)}
    env = ResidualOnClassical(make_env(1, ts, eval_patch=True, max_steps=30), ("pistons", "wheels"), "actions",
                              slower)
    try:
        here = run_episodes(lambda obs: small_model.predict(obs, deterministic=True)[0], env, seeds)
    finally:
        env.close()
    assert network_episodes(network, state, 1, ts, seeds, workers=2, max_steps=30, residual=residual) == here
    torch.set_num_threads(2)
    rng = torch.random.get_rng_state()
    assert network_episodes(network, state, 1, ts, seeds[:1], workers=2, max_steps=30, residual=residual) == here[:1]
    assert torch.get_num_threads() == 2 and torch.equal(torch.random.get_rng_state(), rng)
    torch.set_num_threads(1)
    assert [e.steps for e in here] == [30, 30]
