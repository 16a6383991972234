"""The experiment suite in --quick mode: every experiment runs, writes its table and figures, numbers from episodes.

One module-scoped quick run of all six experiments with the classical controller
(one worker, tiny episode counts, short episodes) feeds most tests; the
determinism test reruns the cheapest experiment twice, once with two workers.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from xt28_policy.experiments import cli
from xt28_policy.experiments.report import generate
from xt28_policy.experiments.runner import EXPERIMENTS

FIGURES = {
    "bump": ["bump_snapshots.png", "bump_slip.png"],
    "slopes": ["slopes_topview.png"],
    "boulders": ["boulders_paths.png"],
    "rough": ["rough_paths.png"],
    "route": ["route.png"],
    "domain": ["domain_return.png", "domain_reward_terms.png"],
}


def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _summary(root: Path, name: str) -> dict:
    return json.loads((root / name / "classical" / "summary.json").read_text())


def _metric(summary: dict, key: str) -> str:
    return next(m["value"] for m in summary["metrics"] if m["key"] == key)


@pytest.fixture(scope="module")
def quick_all(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("results")
    rc = cli.main(["all", "--actor", "classical", "--quick", "--workers", "1", "--seed", "0", "--out", str(out)])
    assert rc == 0
    return out


def test_every_experiment_writes_its_table_figures_and_summary(quick_all):
    for name in EXPERIMENTS:
        folder = quick_all / name / "classical"
        s = _summary(quick_all, name)
        assert s["quick"] and s["seed"] == 0 and s["metrics"], name
        assert (folder / "table.md").read_text().count("\n|") >= 2, name
        for fig in FIGURES[name]:
            assert (folder / fig).stat().st_size > 1000, (name, fig)
        assert s["command"].startswith(f"xt28-experiments run {name} --actor classical")
    suite = json.loads((quick_all / "suite.json").read_text())
    assert suite["wall_s"] > 0
    assert suite["command"] == "xt28-experiments all --actor classical --quick --workers 1 --seed 0"


def test_the_suite_file_names_a_terrain_and_ray_given():
    a = cli._parser().parse_args(["all", "--quick", "--terrain", "rough", "--ray", "--workers", "2"])
    assert cli.suite_command(a, "x.pt") == "xt28-experiments all --quick --workers 2 --seed 0 --terrain rough --ray"
    a = cli._parser().parse_args(["all", "--actor", "x.pt", "--ray", "auto", "--workers", "3"])
    assert cli.suite_command(a, "x.pt") == "xt28-experiments all --actor x.pt --workers 3 --seed 0 --ray auto"


@pytest.mark.parametrize("name", ["boulders", "rough"])
def test_success_and_reasons_are_counted_from_the_episodes(quick_all, name):
    rows = _read_csv(quick_all / name / "classical" / "episodes.csv")
    assert len(rows) == 2
    n_ok = sum(r["reason"] == "target_reached" for r in rows)
    assert _metric(_summary(quick_all, name), "success").endswith(f"({n_ok}/2)")
    for reason in {r["reason"] for r in rows}:
        assert f"{reason} {sum(r['reason'] == reason for r in rows)}" in _metric(_summary(quick_all, name), "reasons")


def test_slopes_cover_both_planes_with_equally_spaced_headings(quick_all):
    rows = _read_csv(quick_all / "slopes" / "classical" / "episodes.csv")
    assert sorted({r["case"] for r in rows}) == ["18deg", "27deg"]
    headings = sorted({round(float(r["start_heading"]), 4) for r in rows})
    assert headings == [0.0, 3.1416]  # 2 pi k / 2
    for r in rows:  # targets 20 m from the start
        d = ((float(r["target_x"]) - float(r["start_x"])) ** 2 + (float(r["target_y"]) - float(r["start_y"])) ** 2)
        assert abs(d**0.5 - 20.0) < 1e-2


def test_route_legs_and_domain_cases_come_from_what_ran(quick_all):
    legs = _read_csv(quick_all / "route" / "classical" / "legs.csv")
    reached = sum(int(r["reached"]) for r in legs)
    assert _metric(_summary(quick_all, "route"), "reached") == f"{reached} / 2"
    cases = _read_csv(quick_all / "domain" / "classical" / "cases.csv")
    assert [(float(c["mu"]), float(c["load_kg"])) for c in cases] == [(0.3, 0.0), (0.7, 0.0), (0.3, 1e4), (0.7, 1e4)]
    episodes = _read_csv(quick_all / "domain" / "classical" / "episodes.csv")
    for c in cases:
        label = f"mu{float(c['mu']):.1f}_load{float(c['load_kg']):.0f}"
        rets = [float(e["normalised_return"]) for e in episodes if e["case"] == label]
        assert abs(sum(rets) / len(rets) - float(c["return_mean"])) < 1e-3


def test_bump_slip_per_wheel_table(quick_all):
    rows = _read_csv(quick_all / "bump" / "classical" / "slip_per_wheel.csv")
    assert len(rows) == 6
    top = max(float(r["slip_max_pct"]) for r in rows)
    assert abs(float(_metric(_summary(quick_all, "bump"), "slip_max").rstrip(" %")) - top) < 0.01


def test_report_puts_paper_policy_and_baseline_side_by_side(quick_all, tmp_path):
    out = generate(quick_all, tmp_path / "RESULTS.md")
    text = out.read_text()
    for name, exp in EXPERIMENTS.items():
        assert exp.title in text, name
    assert "| metric | paper | trained policy | classical baseline |" in text
    assert "92.5 %" in text and "0.60 ± 0.12" in text  # paper values
    assert "xt28-experiments run slopes --actor classical --seed 0 --quick" in text
    assert "/slopes/classical/slopes_topview.png)" in text
    assert str(quick_all) not in text and str(Path.cwd()) not in text  # no absolute paths of this machine


def test_same_seed_same_table_any_workers(quick_all, tmp_path):
    """The suite's slopes with one worker (``quick_all``) and this run alone with two: the same table."""
    assert cli.main(["run", "slopes", "--actor", "classical", "--quick", "--workers", "2", "--seed", "0",
                     "--out", str(tmp_path)]) == 0

    def table(out: Path) -> tuple[str, str]:
        folder = out / "slopes" / "classical"
        return (folder / "table.md").read_text(), (folder / "episodes.csv").read_text()

    assert table(tmp_path) == table(quick_all)


def test_a_configured_classical_controller_runs_as_the_default_one_does(quick_all, tmp_path, capsys):
    """``--actor classical:FILE.json``: the controller with some fields of its configuration from a file, in its
    own results folder, named so in the summary (against the suite's default one, ``quick_all``); a file that is
    no configuration is refused, naming the field."""
    slow = tmp_path / "slow.json"
    slow.write_text(json.dumps({"cruise_speed_mps": 0.4}))
    assert cli.main(["run", "slopes", "--actor", f"classical:{slow}", "--quick", "--workers", "1", "--seed", "0",
                     "--out", str(tmp_path / "r")]) == 0
    folders = {"classical": quick_all / "slopes" / "classical", "classical_slow": tmp_path / "r" / "slopes" /
               "classical_slow"}
    runs = {tag: json.loads((folder / "summary.json").read_text()) for tag, folder in folders.items()}
    configured = runs["classical_slow"]
    assert configured["actor"]["name"].endswith("configured by slow.json")
    assert "--actor classical:" in configured["command"] and configured["command"].split()[4].endswith("slow.json")
    speeds = {tag: (folder / "episodes.csv").read_text() for tag, folder in folders.items()}
    assert speeds["classical"] != speeds["classical_slow"]  # (it drove otherwise)
    slow.write_text(json.dumps({"cruise_speed_mps": "fast"}))
    capsys.readouterr()
    assert cli.main(["run", "slopes", "--actor", f"classical:{slow}", "--quick", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "slow.json" in err and "cruise_speed_mps" in err
    assert cli.main(["run", "slopes", "--actor", f"classical:{tmp_path / 'none.json'}", "--quick",
                     "--out", str(tmp_path / "r")]) == 2
    assert "none.json' not found" in capsys.readouterr().err


def test_unknown_experiment_exits_non_zero_naming_it():
    proc = subprocess.run([sys.executable, "-m", "xt28_policy.experiments.cli", "run", "nope", "--quick"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "unknown experiment 'nope'" in proc.stderr and "slopes" in proc.stderr


def test_policy_file_of_the_wrong_format_is_refused(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    bad.with_suffix(".json").write_text(json.dumps({"format": "something-else"}))
    rc = cli.main(["run", "slopes", "--actor", str(bad), "--quick", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "bad.json" in err and "xt28-actor" in err


def test_missing_actor_file_is_refused(tmp_path, capsys):
    rc = cli.main(["run", "slopes", "--actor", str(tmp_path / "none.pt"), "--quick", "--out", str(tmp_path / "r")])
    assert rc == 2
    assert "none.pt" in capsys.readouterr().err


def test_missing_terrain_is_refused(tmp_path, capsys):
    rc = cli.main(["run", "rough", "--actor", "classical", "--quick", "--terrain", "no_such_patch",
                   "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "no_such_patch" in err


def test_a_terrain_for_an_experiment_that_drives_on_its_own_is_refused(tmp_path, capsys):
    """``--terrain`` replaces the scanned experiments' terrain; for one that drives on its own it is an error, not
    an option dropped without a word."""
    rc = cli.main(["run", "slopes", "--actor", "classical", "--quick", "--terrain", "rough",
                   "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and ("--terrain rough: --terrain replaces the terrain of rough, route, domain only; 'slopes' "
                        "drives on its own") in err
    assert not (tmp_path / "r").exists()


def test_report_without_results_is_refused(tmp_path, capsys):
    assert cli.main(["report", "--results", str(tmp_path / "empty"), "--out", str(tmp_path / "R.md")]) == 2
    assert "empty" in capsys.readouterr().err
