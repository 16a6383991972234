"""The curriculum's bookkeeping: run-directory layout, the JSON state that resume reads, checkpoints.

Run directory::

    run.json                    lessons, steps per lesson, n_envs, PPOConfig, RunConfig, init (fixed at creation)
    init.json                   the behaviour-cloning warm start, when the run began with one
    state.json                  current lesson, its first timestep, training wall time so far, best per lesson
    metrics.csv                 one row per evaluation (all lessons)
    tb/                         TensorBoard events (SB3 logger + evaluations)
    logs/session_<k>/           SB3 progress.csv of each session (a resumed run starts a new one)
    lesson<L>/checkpoints/      ckpt_<timesteps>.zip, the latest few
    lesson<L>/best.zip          best policy of the lesson by (success rate, normalised return)
    lesson<L>/best_policy.pt    its export (+ .json), and best.json: its evaluation
    lesson<L>/final.zip         the policy at the end of the lesson's budget
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from xt28_policy.errors import CheckpointError, require

_CKPT = re.compile(r"ckpt_(\d+)\.zip$")


@dataclass(frozen=True)
class CurriculumState:
    """Where a run stands; rewritten at every checkpoint and evaluation.

    Attributes:
        lessons: the lessons to run, in order.
        steps_per_lesson: budget of each lesson [control steps].
        index: position in ``lessons`` of the current lesson (== len(lessons) when finished).
        lesson_start_timesteps: SB3 ``num_timesteps`` when the current lesson began.
        train_wall_s: training wall time of all sessions up to the last save [s].
        last_eval_timesteps: ``num_timesteps`` of the last evaluation of the current lesson.
        best: per lesson (str key), the best evaluation so far: timesteps, success_rate, normalised_return_mean.
    """

    lessons: tuple[int, ...]
    steps_per_lesson: int
    index: int = 0
    lesson_start_timesteps: int = 0
    train_wall_s: float = 0.0
    last_eval_timesteps: int = 0
    best: dict = field(default_factory=dict)

    @property
    def finished(self) -> bool:
        return self.index >= len(self.lessons)

    @property
    def lesson(self) -> int:
        require(not self.finished, CheckpointError, f"the run has finished all lessons {self.lessons}")
        return self.lessons[self.index]

    @property
    def lesson_end_timesteps(self) -> int:
        return self.lesson_start_timesteps + self.steps_per_lesson

    def next_lesson(self, timesteps: int) -> CurriculumState:
        return replace(self, index=self.index + 1, lesson_start_timesteps=timesteps, last_eval_timesteps=timesteps)

    def with_(self, **changes) -> CurriculumState:
        return replace(self, **changes)


def lesson_dir(run_dir: Path, lesson: int) -> Path:
    return Path(run_dir) / f"lesson{lesson}"


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)


def save_state(run_dir: Path, state: CurriculumState) -> None:
    d = asdict(state)
    d["lessons"] = list(state.lessons)
    _write_json(Path(run_dir) / "state.json", d)


def load_state(run_dir: Path) -> CurriculumState:
    """The state of a run directory.

    Raises:
        CheckpointError: no ``state.json`` there (not a run directory, or never started).
    """
    path = Path(run_dir) / "state.json"
    require(path.is_file(), CheckpointError,
            f"'{path}' not found: '{run_dir}' is not a training run directory (start one with xt28-train --run-dir)")
    d = json.loads(path.read_text())
    d["lessons"] = tuple(d["lessons"])
    return CurriculumState(**d)


def save_run_info(run_dir: Path, info: dict) -> None:
    _write_json(Path(run_dir) / "run.json", info)


def load_run_info(run_dir: Path) -> dict:
    path = Path(run_dir) / "run.json"
    require(path.is_file(), CheckpointError, f"'{path}' not found: '{run_dir}' is not a training run directory")
    return json.loads(path.read_text())


def save_init(run_dir: Path, info: dict) -> None:
    """Record the warm start the run's first network came from (see :mod:`xt28_policy.imitation`)."""
    _write_json(Path(run_dir) / "init.json", info)


def load_init(run_dir: Path) -> dict | None:
    """The run's warm start record, None when its first network was random."""
    path = Path(run_dir) / "init.json"
    return json.loads(path.read_text()) if path.is_file() else None


def checkpoint_path(run_dir: Path, lesson: int, timesteps: int) -> Path:
    return lesson_dir(run_dir, lesson) / "checkpoints" / f"ckpt_{timesteps:010d}.zip"


def checkpoint_timesteps(path: Path) -> int:
    """The ``num_timesteps`` in a checkpoint's name (``ckpt_<timesteps>.zip``)."""
    m = _CKPT.search(Path(path).name)
    require(m is not None, CheckpointError, f"'{path}' is not named like a checkpoint, ckpt_<timesteps>.zip")
    return int(m.group(1))


def checkpoints(run_dir: Path, lesson: int) -> list[tuple[int, Path]]:
    """(timesteps, path) of a lesson's periodic checkpoints, oldest first."""
    folder = lesson_dir(run_dir, lesson) / "checkpoints"
    found = [(int(m.group(1)), p) for p in folder.glob("ckpt_*.zip") if (m := _CKPT.search(p.name))]
    return sorted(found)


def latest_checkpoint(run_dir: Path, lesson: int) -> Path | None:
    found = checkpoints(run_dir, lesson)
    return found[-1][1] if found else None


def prune_checkpoints(run_dir: Path, lesson: int, keep: int) -> None:
    """Delete all but the ``keep`` latest periodic checkpoints of a lesson."""
    for _, path in checkpoints(run_dir, lesson)[:-keep]:
        path.unlink(missing_ok=True)


def start_policy(run_dir: Path, state: CurriculumState) -> Path | None:
    """The policy the current lesson starts from: the previous lesson's best (else final), None for the first."""
    if state.index == 0:
        return None
    prev = lesson_dir(run_dir, state.lessons[state.index - 1])
    for name in ("best.zip", "final.zip"):
        if (prev / name).is_file():
            return prev / name
    raise CheckpointError(f"lesson {state.lessons[state.index - 1]} left neither best.zip nor final.zip in '{prev}'")


def score(summary: dict) -> tuple[float, float]:
    """Ranking of evaluations: success rate first, then mean normalised return."""
    return float(summary["success_rate"]), float(summary["normalised_return_mean"])
