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
from pathlib import Path

METRICS_FIELDS = (
    "lesson", "timesteps", "lesson_timesteps", "train_wall_s", "steps_per_s", "success_rate",
    "normalised_return_mean", "normalised_return_std", "mean_steps", "reasons", "train_success_rate",
    "train_normalised_return_mean", "train_episode_return_mean", "is_best",
)


def append_metrics(path: Path, row: dict) -> None:
    """Append one evaluation row to ``metrics.csv`` (header written when new)."""
    new = not path.is_file()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=METRICS_FIELDS, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow(row)


def read_metrics(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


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
    ax1.set_ylabel("success [%]")
    ax1.set_ylim(-3, 103)
    ax2.set_ylabel("normalised return")
    ax2.set_xlabel("training steps [M]")
    ax1.set_title("Xt28 PPO: evaluation on a held-out terrain")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = png.with_name(f".{png.stem}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, png)


def _copy(src: Path, dst: Path) -> None:
    tmp = dst.with_name(f".{dst.name}.tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def publish(run_dir: Path, dest: Path, lesson: int | None = None) -> Path:
    """Copy the best policy of ``lesson`` (default: the latest lesson that has one) and the run's metrics to ``dest``.

    Returns the published ``policy.pt``.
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
    dest.mkdir(parents=True, exist_ok=True)
    # weights first, then the metadata naming them: a reader sees an old or a new pair, never a mix
    _copy(best / "best_policy.pt", dest / "policy.pt")
    meta = json.loads((best / "best_policy.json").read_text())
    meta["weights"] = "policy.pt"
    tmp = dest / ".policy.json.tmp"
    tmp.write_text(json.dumps(meta, indent=1) + "\n")
    os.replace(tmp, dest / "policy.json")
    if (run_dir / "metrics.csv").is_file():
        _copy(run_dir / "metrics.csv", dest / "metrics.csv")
        plot_learning_curve(dest / "metrics.csv", dest / "learning_curve.png")
    evaluation = json.loads((best / "best.json").read_text())
    tmp = dest / ".evaluation.json.tmp"
    tmp.write_text(json.dumps(evaluation, indent=1) + "\n")
    os.replace(tmp, dest / "evaluation.json")
    (dest / "evaluation.md").write_text(_evaluation_md(meta, evaluation))
    return dest / "policy.pt"


def init_line(meta: dict) -> str:
    """Where an exported policy's first network came from, in words (its metadata's ``init``)."""
    init = meta.get("init") or {"kind": "random"}
    via = (f"the exported policy {Path(init['exported']).name} (lesson {init.get('exported_lesson')}, "
           f"{init.get('exported_timesteps')} PPO steps), itself from " if init.get("exported") else "")
    if init.get("kind") != "behaviour_cloning":
        return f"{via}a randomly initialised network (the paper's start)"
    return (f"{via}a warm start: behaviour cloning of the {init.get('teacher')} controller on {init.get('steps')} "
            f"labelled steps ({init.get('episodes')} episodes, DAgger rounds included; "
            f"{float(init.get('wall_s', 0)) / 60:.1f} min), then PPO")


def _evaluation_md(meta: dict, ev: dict) -> str:
    reasons = ", ".join(f"{k} {v}" for k, v in ev.get("reasons", {}).items())
    return (
        "# Shipped Xt28 PPO policy\n\n"
        f"- lesson {meta.get('lesson')}, {meta.get('num_timesteps')} PPO training steps, "
        f"{float(meta.get('train_wall_s', 0)) / 3600:.2f} h training wall time, {meta.get('n_envs')} envs, "
        f"{meta.get('cores', '?')} CPU cores\n"
        f"- started from {init_line(meta)}\n"
        f"- evaluation: lesson {ev.get('lesson')}, terrain seed {ev.get('terrain_seed')} (not used in training), "
        f"{ev.get('n_episodes')} deterministic episodes (seeds 0..{int(ev.get('n_episodes', 1)) - 1})\n\n"
        "| success | normalised return | mean steps | episode ends |\n|---|---|---|---|\n"
        f"| {100 * float(ev['success_rate']):.0f} % | {float(ev['normalised_return_mean']):.3f} ± "
        f"{float(ev['normalised_return_std']):.3f} | {float(ev.get('mean_steps', 0)):.0f} | {reasons} |\n"
    )
