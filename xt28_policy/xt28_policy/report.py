"""Metrics CSV, learning-curve PNG and publishing a run's best policy into a folder (the shipped artefacts).

Published files (``xt28_policy/data/policy/`` for the shipped policy)::

    policy.pt, policy.json     the best exported actor (weights + metadata, see export.py)
    metrics.csv                every evaluation of the run
    learning_curve.png         success rate and normalised return over training steps
    evaluation.json, .md       the best policy's evaluation (per episode in the JSON)
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import textwrap
from pathlib import Path

METRICS_FIELDS = (
    "lesson", "timesteps", "lesson_timesteps", "train_wall_s", "train_cpu_s", "steps_per_s", "success_rate",
    "normalised_return_mean", "normalised_return_std", "mean_steps", "reasons", "train_success_rate",
    "train_normalised_return_mean", "train_episode_return_mean", "is_best",
)


def append_metrics(path: Path, row: dict) -> None:
    """Append one evaluation row to ``metrics.csv`` (header written when new).  A file written by an earlier
    version, without some of today's columns, is first rewritten with today's header, its rows as they were and
    the new columns empty (``train_cpu_s`` came in the thirty-third session)."""
    fields = METRICS_FIELDS
    if path.is_file():
        with open(path, newline="") as f:
            header = next(csv.reader(f), None)
        if header is not None:  # (columns no longer written stay, after today's)
            fields += tuple(k for k in header if k not in METRICS_FIELDS)
            if tuple(header) != fields:  # (a row's values beyond its header, under csv's key None, have no column)
                _rewrite(path, [{k: v for k, v in r.items() if k is not None} for r in read_metrics(path)], fields)
    new = not path.is_file()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore", restval="")
        if new:
            w.writeheader()
        w.writerow(row)


def _rewrite(path: Path, rows: list[dict], fields: tuple[str, ...]) -> None:
    from xt28_sim.files import write_atomically

    def write(f) -> None:
        w = csv.DictWriter(f, fieldnames=fields, restval="")
        w.writeheader()
        w.writerows(rows)

    write_atomically(path, write, binary=False)


#: the columns of metrics.csv that measure the machine (wall and CPU time, the rate), not the run: two runs of the
#: same seeds agree in every other column (resumed = uninterrupted, Ray actors = subprocesses)
WALL_FIELDS = ("train_wall_s", "train_cpu_s", "steps_per_s")


def read_metrics(path: Path, wall: bool = True) -> list[dict]:
    """The rows of a ``metrics.csv`` ([] when there is none); without ``wall`` the :data:`WALL_FIELDS` left out."""
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return rows if wall else [{k: v for k, v in r.items() if k not in WALL_FIELDS} for r in rows]


def plot_learning_curve(metrics_csv: Path, png: Path) -> None:
    """Evaluation success rate and normalised return (mean ± std) against training steps, lessons shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = read_metrics(metrics_csv)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    if rows:
        t = np.array([float(r["timesteps"]) for r in rows]) / 1e6
        succ = np.array([float(r["success_rate"]) for r in rows])
        mean = np.array([float(r["normalised_return_mean"]) for r in rows])
        std = np.array([float(r["normalised_return_std"]) for r in rows])
        ax1.plot(t, 100 * succ, "o-", ms=3)
        ax2.plot(t, mean, "o-", ms=3, label="evaluation (20 episodes, deterministic)")
        ax2.fill_between(t, mean - std, mean + std, alpha=0.25)
        train = [(float(r["timesteps"]) / 1e6, float(r["train_normalised_return_mean"])) for r in rows
                 if r.get("train_normalised_return_mean") not in ("", "nan", None)]
        if train:
            ax2.plot(*zip(*train, strict=True), ".", ms=3, alpha=0.6, label="training episodes (stochastic)")
        lessons = [int(r["lesson"]) for r in rows]
        for k in range(1, len(rows)):
            if lessons[k] != lessons[k - 1]:
                for ax in (ax1, ax2):
                    ax.axvline(t[k], color="grey", lw=0.8, ls="--")
        ax2.legend(loc="lower right", fontsize=8)
    _save_curves(fig, ax1, ax2, "Xt28 PPO: evaluation on a held-out terrain", png)


def _save_curves(fig, ax1, ax2, title: str, png: Path, bottom: float = 0.0) -> None:
    """Label the success (top) and return (bottom) axes over training steps; write the PNG atomically
    (``bottom``: the share of the figure's height kept free below the axes, for a legend there)."""
    import matplotlib.pyplot as plt

    ax1.set_ylabel("success [%]")
    ax1.set_ylim(-3, 103)
    ax2.set_ylabel("normalised return")
    ax2.set_xlabel("training steps [M]")
    ax1.set_title(title)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout(rect=(0.0, bottom, 1.0, 1.0))
    tmp = png.with_name(f".{png.stem}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, png)


def _run_label(run_dir: Path) -> str:
    """A run's name and how it deviates from the paper (from its run.json)."""
    info = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").is_file() else {}
    ppo, run = info.get("ppo", {}), info.get("run", {})
    parts = []
    if info.get("init"):
        parts.append(f"init {Path(str(info['init'])).name}")
    for key, text in (("normalise_returns", "normalised returns"),
                      ("normalise_observations", "normalised observations")):
        if ppo.get(key):
            parts.append(text)
    if ppo.get("critic_warmup_steps"):
        parts.append(f"critic warm-up {ppo['critic_warmup_steps'] // 1000} k")
    if ppo.get("log_std_init"):
        parts.append(f"log sigma {ppo['log_std_init']:g}")
    if ppo.get("use_sde"):
        every = ppo.get("sde_sample_freq", -1)
        parts.append("gSDE" + (f" every {every} steps" if every > 0 else ""))
    from xt28_policy.config import PPOConfig

    paper = PPOConfig()
    for key, text in (("gamma", "gamma"), ("gae_lambda", "GAE lambda")):
        if ppo.get(key) is not None and ppo[key] != getattr(paper, key):
            parts.append(f"{text} {ppo[key]:g}")
    if ppo.get("target_kl"):
        parts.append(f"target KL {ppo['target_kl']:g}")
    for key, text in (("action_rate_penalty", "action-rate penalty"), ("action_delay_steps", "action delay"),
                      ("domain_randomisation", "domain randomisation")):
        if run.get(key):
            parts.append(text if run[key] is True else f"{text} {run[key]:g}")
    from xt28_sim.reward import K_D_M, K_TAR_FRACTION

    if run.get("reward_k_d_m") not in (None, K_D_M):
        parts.append(f"heading scale {run['reward_k_d_m']:g} m")
    if run.get("reward_target_bonus") not in (None, K_TAR_FRACTION):
        parts.append(f"target bonus {100 * run['reward_target_bonus']:g} %")
    from xt28_policy.config import PAPER_TARGET_TOLERANCE_DEG

    tolerance = run.get("train_target_tolerance")
    if tolerance is not None and tuple(tolerance) != PAPER_TARGET_TOLERANCE_DEG:
        over = run.get("train_target_tolerance_steps") or 0
        parts.append(f"target within {tolerance[0]:g} m, {tolerance[1]:g} deg"
                     + (f" to the paper's over {over / 1000:g} k steps" if over else ""))
    if run.get("wheel_actions") == "speed":
        parts.append("wheel speed commands")
    return f"{run_dir.name} ({', '.join(parts) or 'the paper'})"


def cpu_text(run_dir: Path, rows: list[dict]) -> str:
    """A run's CPU time in words, from its last metrics row (``train_cpu_s``) and where its state says the count
    began: "1.23 CPU-h", "0.40 CPU-h from step 552,960" (a run from before CPU time was counted), or "not counted"."""
    cpu = rows[-1].get("train_cpu_s") if rows else None
    if not cpu:
        return "not counted"
    try:
        cpu_s = float(cpu)
    except ValueError:
        raise ValueError(f"'{Path(run_dir) / 'metrics.csv'}': train_cpu_s {cpu!r} in its last row is no "
                         "number") from None
    state = Path(run_dir) / "state.json"
    try:
        since = json.loads(state.read_text()).get("cpu_from_timesteps") if state.is_file() else None
    except (json.JSONDecodeError, AttributeError) as e:
        raise ValueError(f"'{state}' is not a run's state ({e})") from None
    return _cpu_hours(cpu_s, since, "CPU-h")


def _cpu_hours(cpu_s: float, since: int | None, unit: str) -> str:
    """"1.23 CPU-h", with " from step N" where the run began counting at N (a run from before CPU time was counted)."""
    return f"{cpu_s / 3600:.2f} {unit}" + (f" from step {since:,}" if since else "")


def compare_runs(run_dirs: list[Path], png: Path) -> list[dict]:
    """One plot of the runs' evaluation curves (success, normalised return) over training steps, and a summary
    per run: steps, training wall time, best and last evaluation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # the legend goes below the plots, a line or two per run (the labels name each run's deviations)
    labels = [_run_label(d) for d in run_dirs]
    legend_in = 0.17 * sum(len(textwrap.wrap(label, 120)) for label in labels) + 0.3
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5.5 + legend_in), sharex=True)
    summary = []
    for run_dir in run_dirs:
        rows = read_metrics(run_dir / "metrics.csv")
        if not rows:
            raise FileNotFoundError(f"'{run_dir}' has no metrics.csv with evaluations (is it a run folder?)")
        label = labels[len(summary)]
        t = [float(r["timesteps"]) / 1e6 for r in rows]
        succ = [100 * float(r["success_rate"]) for r in rows]
        ret = [float(r["normalised_return_mean"]) for r in rows]
        (line,) = ax1.plot(t, succ, "o-", ms=2.5, lw=1.2, label=textwrap.fill(label, 120))
        ax2.plot(t, ret, "o-", ms=2.5, lw=1.2, color=line.get_color())
        best = [r for r in rows if r.get("is_best") == "1"][-1:] or rows[-1:]  # the run's own choice
        best = best[0]
        summary.append(dict(run=label, steps=int(rows[-1]["timesteps"]),
                            train_wall_h=float(rows[-1]["train_wall_s"]) / 3600, cpu=cpu_text(run_dir, rows),
                            best_steps=int(best["timesteps"]),
                            best_success=float(best["success_rate"]),
                            best_return=float(best["normalised_return_mean"]),
                            last_success=float(rows[-1]["success_rate"]),
                            last_return=float(rows[-1]["normalised_return_mean"])))
    ax1.axhline(90, color="grey", lw=0.8, ls=":")
    fig.legend(*ax1.get_legend_handles_labels(), loc="lower left", fontsize=7, frameon=False)
    _save_curves(fig, ax1, ax2, "Xt28 PPO runs: deterministic evaluation on the held-out terrain (20 episodes)", png,
                 bottom=legend_in / (5.5 + legend_in))
    return summary


def main(argv: list[str] | None = None) -> int:
    """``python -m xt28_policy.report RUN_DIR... --out PNG``: the runs' learning curves in one plot, a table."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m xt28_policy.report",
                                description="compare training runs: their evaluation curves in one PNG and a table")
    p.add_argument("runs", type=Path, nargs="+", help="run folders (with metrics.csv and run.json)")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    a = p.parse_args(argv)
    try:
        summary = compare_runs(a.runs, a.out)
    except (OSError, ValueError, KeyError) as e:
        print(f"compare: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    print("| run | steps | training wall time | CPU time | best evaluation (at step) | last evaluation |")
    print("|---|---|---|---|---|---|")
    for s in summary:
        print(f"| {s['run']} | {s['steps']:,} | {s['train_wall_h']:.2f} h | {s['cpu']} | "
              f"{100 * s['best_success']:.0f} %, "
              f"{s['best_return']:.3f} ({s['best_steps']:,}) | {100 * s['last_success']:.0f} %, "
              f"{s['last_return']:.3f} |")
    print(f"wrote {a.out}")
    return 0


def _copy(src: Path, dst: Path) -> None:
    tmp = dst.with_name(f".{dst.name}.tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def publish(run_dir: Path, dest: Path, lesson: int | None = None,
            residual_channels: tuple[str, ...] | None = None) -> Path:
    """Copy the best policy of ``lesson`` (default: the latest lesson that has one) and the run's metrics to ``dest``.

    ``residual_channels``: publish a residual policy correcting only these action groups (of those it was trained
    to correct; metadata ``residual_channels``, the trained ones in ``residual_channels_trained``); its
    evaluation is then run again on the run's evaluation terrain and episodes, so that evaluation.json is the
    published actor's.  Returns the published ``policy.pt``.
    """
    from xt28_policy.curriculum import lesson_dir, load_state
    from xt28_policy.errors import CheckpointError

    run_dir, dest = Path(run_dir), Path(dest)
    state = load_state(run_dir)
    candidates = [lesson] if lesson is not None else list(reversed(state.lessons))
    best = next((lesson_dir(run_dir, L) for L in candidates if (lesson_dir(run_dir, L) / "best_policy.pt").is_file()),
                None)
    if best is None:
        raise CheckpointError(f"no lesson of '{run_dir}' has an evaluated best policy yet (lesson<L>/best_policy.pt); "
                              "wait for the first evaluation")
    meta = json.loads((best / "best_policy.json").read_text())
    meta["weights"] = "policy.pt"
    evaluation = json.loads((best / "best.json").read_text())
    dest.mkdir(parents=True, exist_ok=True)
    if residual_channels is not None:  # checked and evaluated before anything in dest changes
        meta, evaluation = _fewer_channels(best, meta, evaluation, tuple(residual_channels), dest)
    # weights first, then the metadata naming them (a reader in between fails on the weights' hash, loudly)
    _copy(best / "best_policy.pt", dest / "policy.pt")
    tmp = dest / ".policy.json.tmp"
    tmp.write_text(json.dumps(meta, indent=1) + "\n")
    os.replace(tmp, dest / "policy.json")
    if (run_dir / "metrics.csv").is_file():
        _copy(run_dir / "metrics.csv", dest / "metrics.csv")
        curve = run_dir / "learning_curve.png"  # (training redraws it at each evaluation, just before a publish)
        if curve.is_file() and curve.stat().st_mtime >= (run_dir / "metrics.csv").stat().st_mtime:
            _copy(curve, dest / "learning_curve.png")
        else:  # a run from before that, or one whose curve is older than its metrics
            plot_learning_curve(dest / "metrics.csv", dest / "learning_curve.png")
    tmp = dest / ".evaluation.json.tmp"
    tmp.write_text(json.dumps(evaluation, indent=1) + "\n")
    os.replace(tmp, dest / "evaluation.json")
    (dest / "evaluation.md").write_text(_evaluation_md(meta, evaluation))
    return dest / "policy.pt"


def _fewer_channels(best: Path, meta: dict, evaluation: dict, channels: tuple[str, ...],
                    dest: Path) -> tuple[dict, dict]:
    """(metadata, evaluation) of ``best``'s residual policy published correcting only ``channels``: checked
    against the groups it was trained on, then evaluated again (in a staging folder beside ``dest``) on the
    run's evaluation terrain and episodes."""
    import tempfile

    from xt28_policy.actor import CLASSICAL
    from xt28_policy.classical import RESIDUAL_CHANNELS, ClassicalConfig, config_dict, is_channel_selection
    from xt28_policy.errors import CheckpointError, require
    from xt28_policy.evaluate import evaluate_spec

    trained = tuple(meta.get("residual_channels") or RESIDUAL_CHANNELS)
    require(meta.get("residual") == CLASSICAL and is_channel_selection(channels) and set(channels) <= set(trained),
            CheckpointError,
            f"'{best / 'best_policy.json'}' was trained to correct {list(trained) if meta.get('residual') else []}"
            f" (residual: {meta.get('residual')!r}); cannot publish it correcting {list(channels)}")
    # evaluated below on today's controller, unless the export names the one it was trained on
    meta = {**meta, "residual_channels_trained": list(trained), "residual_channels": list(channels),
            "classical_config": meta.get("classical_config") or config_dict(ClassicalConfig())}
    with tempfile.TemporaryDirectory(prefix=".publish-", dir=dest) as staging:
        shutil.copyfile(best / "best_policy.pt", Path(staging) / "policy.pt")
        (Path(staging) / "policy.json").write_text(json.dumps(meta, indent=1) + "\n")
        lesson = int(evaluation["lesson"])
        result = evaluate_spec(str(Path(staging) / "policy.pt"), lesson, int(evaluation["n_episodes"]),
                               seed_base=int(evaluation["terrain_seed"]) - lesson)
    evaluation = {**{k: evaluation[k] for k in ("timesteps", "lesson_timesteps") if k in evaluation},
                  **result.summary()}
    meta["evaluation_trained"] = meta.get("evaluation")  # (the run's, correcting the groups it was trained on)
    meta["evaluation"] = {k: v for k, v in evaluation.items() if k != "episodes"}
    return meta, evaluation


def init_line(meta: dict) -> str:
    """Where an exported policy's first network came from, in words (its metadata's ``init``)."""
    init = meta.get("init") or {"kind": "random"}
    via = (f"the exported policy {Path(init['exported']).name} (lesson {init.get('exported_lesson')}, "
           f"{init.get('exported_timesteps')} PPO steps), itself from " if init.get("exported") else "")
    from xt28_policy.actor import CLASSICAL

    if meta.get("residual") == CLASSICAL:
        channels = meta.get("residual_channels")
        from xt28_policy.classical import RESIDUAL_CHANNELS

        trained = meta.get("residual_channels_trained")
        on = (f", on the {' and '.join(channels)} only" if channels and set(channels) != set(RESIDUAL_CHANNELS)
              else "")
        if trained and channels and set(trained) != set(channels):
            on = f", trained on the {', '.join(trained)}, published on the {' and '.join(channels)} only"
        if meta.get("residual_on") == "setpoints":
            on += ", its setpoints corrected rather than its actions"
        return (f"{via}a randomly initialised network with its action head at zero, its action added to the "
                f"classical controller's{on} (residual RL, our deviation: at the start it drives as the "
                f"controller)")
    if init.get("kind") != "behaviour_cloning":
        speed = (", its wheel actions speed commands (our deviation, xt28_policy.wheel_speed)"
                 if meta.get("wheel_actions") == "speed" else "")
        return f"{via}a randomly initialised network (the paper's start){speed}"
    return (f"{via}a warm start: behaviour cloning of the {init.get('teacher')} controller on {init.get('steps')} "
            f"labelled steps ({init.get('episodes')} episodes, DAgger rounds included; "
            f"{float(init.get('wall_s', 0)) / 60:.1f} min), then PPO")


def _cpu_words(meta: dict) -> str:
    """", 1.23 CPU-hours" (" from step N" where the run began counting later) from an export's metadata; "" where
    it has none (an export from before CPU time was counted)."""
    if meta.get("train_cpu_s") is None:
        return ""
    return ", " + _cpu_hours(float(meta["train_cpu_s"]), meta.get("cpu_from_timesteps"), "CPU-hours")


def _evaluation_md(meta: dict, ev: dict) -> str:
    reasons = ", ".join(f"{k} {v}" for k, v in ev.get("reasons", {}).items())
    return (
        "# Shipped Xt28 PPO policy\n\n"
        f"- lesson {meta.get('lesson')}, {meta.get('num_timesteps')} PPO training steps, "
        f"{float(meta.get('train_wall_s', 0)) / 3600:.2f} h training wall time{_cpu_words(meta)}, "
        f"{meta.get('n_envs')} envs, "
        f"{meta.get('cores', '?')} CPU cores\n"
        f"- started from {init_line(meta)}\n"
        f"- evaluation: lesson {ev.get('lesson')}, terrain seed {ev.get('terrain_seed')} (not used in training), "
        f"{ev.get('n_episodes')} deterministic episodes (seeds 0..{int(ev.get('n_episodes', 1)) - 1})\n\n"
        "| success | normalised return | mean steps | episode ends |\n|---|---|---|---|\n"
        f"| {100 * float(ev['success_rate']):.0f} % | {float(ev['normalised_return_mean']):.3f} ± "
        f"{float(ev['normalised_return_std']):.3f} | {float(ev.get('mean_steps', 0)):.0f} | {reasons} |\n"
    )


if __name__ == "__main__":
    raise SystemExit(main())
