"""``docs/RESULTS.md`` from the experiments' ``summary.json`` files: paper vs policy vs classical, with figures."""

from __future__ import annotations

import json
import os
from pathlib import Path

from xt28_policy.experiments.common import ExperimentError
from xt28_policy.experiments.runner import DEFAULT_OUT, EXPERIMENTS, find_policy

DEFAULT_REPORT = Path("docs/RESULTS.md")
TAGS = ("policy", "classical")
SUITE_FILE = "suite.json"
CAVEATS = (
    "Wheel loads, slip and slip angle are means over each control period's five physics sub-steps; slip is "
    "measured along the slope (axle x contact normal) and is 0 for a wheel in the air.  The wheels are rigid "
    "spheres on a rigid, triangulated height field, as in the paper.  Three frames on two articulation joints "
    "roll without sliding sideways only when the joints swing at related rates (the rear following the front, "
    "as the classical controller steers; `docs/design_notes.md`): swung alike, they drag the middle axle "
    "sideways at the friction limit, its wheels spinning free.  A residual policy's corrections of the "
    "controller's articulation are integrated by it and can hold the frames in an S, with the same effect "
    "(`docs/design_notes.md`, \"A residual on incremental targets\"): the shipped one corrects the wheel "
    "torques only.",
    "The suspension is hydro-pneumatic (`xt28_sim.constants`): the pistons follow their commands through gas "
    "springs, so that every wheel stays loaded on rough ground when the suspension yields to it, as the "
    "classical controller's does; held at fixed lengths the stiff cylinders still lift wheels off rough ground.",
    "The shipped policy (where it began: the line above; its training in its policy.json) is the best of its "
    "run's evaluations on its lesson's held-out terrain, so its figure on that lesson is a selected one.",
    "Each episode's numbers depend on its seed, start and target only (the vehicle body is built anew at "
    "every reset); they do not depend on `--workers`.",
    "The setup choices the paper leaves open (start/target sets, boulder layout, route, bump width) are listed "
    "under each experiment and in the docstrings of `xt28_policy.experiments`.",
    "Procedural boulders: at 4 of the 40 targets the vehicle can stand at no pose within the 0.3 m / 9 deg "
    "criterion clear of the boulders, its joints bent as they may be (`python scripts/boulder_approaches.py`): "
    "36 of 40, the paper's 90 %, is this layout's ceiling for any controller.",
)


def load_summaries(results: Path) -> dict[str, dict[str, dict]]:
    """``{experiment: {tag: summary}}`` of what lies under ``results``."""
    out: dict[str, dict[str, dict]] = {}
    for name in EXPERIMENTS:
        for tag in TAGS:
            path = results / name / tag / "summary.json"
            if path.is_file():
                out.setdefault(name, {})[tag] = json.loads(path.read_text())
    return out


def cell(text: str) -> str:
    """``text`` safe inside a markdown table cell (``|`` escaped)."""
    return str(text).replace("|", "\\|")


def _missing(tag: str) -> str:
    if tag == "policy":
        return "not run" if find_policy() is not None else "not trained yet"
    return "not run"


def _section(name: str, runs: dict[str, dict], rel: str) -> list[str]:
    exp = EXPERIMENTS[name]
    lines = [f"## {exp.title} (paper Sec. {exp.section})", ""]
    any_run = next(iter(runs.values()))
    if any_run.get("notes"):
        lines += [f"Setup: {any_run['notes']}", ""]
    rows: dict[str, dict] = {}
    for tag in TAGS:
        for m in runs.get(tag, {}).get("metrics", []):
            row = rows.setdefault(m["key"], {"label": m["label"], "paper": m["paper"]})
            row[tag] = m["value"]
    lines += ["| metric | paper | trained policy | classical baseline |", "|---|---|---|---|"]
    for row in rows.values():
        cells = [row.get(tag, _missing(tag) if tag not in runs else "—") for tag in TAGS]
        lines.append(f"| {cell(row['label'])} | {cell(row['paper'])} | {cell(cells[0])} | {cell(cells[1])} |")
    lines.append("")
    for tag in TAGS:
        s = runs.get(tag)
        if s is None:
            continue
        mode = " (quick mode: few episodes, short episodes)" if s.get("quick") else ""
        steps = f", {s['actor']['num_timesteps']:,} training steps" if s["actor"].get("num_timesteps") else ""
        lines.append(f"- {tag}: `{s['actor']['name']}`{steps}; {s['n_episodes']} episodes in {s['wall_s']:.0f} s "
                     f"({s['workers']} workers){mode}; produced by `{s['command']}`")
    lines.append("")
    for tag in TAGS:
        for fig in runs.get(tag, {}).get("figures", []):
            lines.append(f"![{name} {tag}: {fig}]({rel}/{name}/{tag}/{fig})")
    lines.append("")
    return lines


def _policy_line(policy: Path | None) -> str:
    """The shipped policy in words: file, lesson, PPO steps and where its network started."""
    if policy is None:
        return "not trained yet"
    from xt28_policy.report import init_line

    try:
        meta = json.loads(policy.with_suffix(".json").read_text())
    except (OSError, ValueError):
        return f"`{policy.name}` in xt28_policy/data/policy"
    return (f"`{policy.name}` in xt28_policy/data/policy: lesson {meta.get('lesson')}, "
            f"{int(meta.get('num_timesteps') or 0):,} PPO steps, started from {init_line(meta)}")


def generate(results: Path = DEFAULT_OUT, out: Path = DEFAULT_REPORT) -> Path:
    """Write the report ``out`` from the summaries under ``results``.

    Raises:
        ExperimentError: nothing has been run yet under ``results``.
    """
    summaries = load_summaries(Path(results))
    if not summaries:
        raise ExperimentError(f"no experiment results under '{results}'; run `xt28-experiments all` first "
                              "(or pass --results DIR)")
    out = Path(out)
    rel = Path(os.path.relpath(Path(results).resolve(), out.parent.resolve())).as_posix()
    policy = find_policy()
    lines = [
        "# Results: the paper's experiments, reproduced",
        "",
        "Generated by `xt28-experiments report` from `summary.json` files written by `xt28-experiments run/all`;",
        "do not edit by hand.  Paper: Wiberg et al., \"Control of rough terrain vehicles using deep reinforcement",
        "learning\" (Sec. VI).  Success = `target_reached` (0.3 m, 9°), counted from the",
        "episode-end reasons; returns are undiscounted and normalised by the maximum return, mean ± std over episodes.",
        "",
        f"Trained policy: {_policy_line(policy)}.",
        "Classical baseline: `xt28_policy.classical` (pure pursuit along the target line, speed P with slope",
        "feed-forward, traction control, roll levelling, obstacle avoidance from the height map; see its docstring).",
        "",
    ]
    lines += ["Caveats:", *[f"- {c}" for c in CAVEATS], ""]
    suite = Path(results) / SUITE_FILE
    if suite.is_file():
        s = json.loads(suite.read_text())
        per = ", ".join(f"`{k}` {v / 60:.1f} min" for k, v in s.get("wall_s_per_actor", {}).items())
        lines += [f"Full suite (`{s['command']}`): {s['wall_s'] / 60:.1f} min wall time on {s['cpus']} CPU cores, "
                  f"{s['workers']} workers ({per}; {s['note']}).", ""]
    for name in EXPERIMENTS:
        if name in summaries:
            lines += _section(name, summaries[name], rel)
        else:
            lines += [f"## {EXPERIMENTS[name].title}", "", "not run yet", ""]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines).rstrip() + "\n")
    return out
