"""The curriculum's bookkeeping: run-directory layout, the curriculum state, legacy checkpoints.

Run directory::

    run_state.pt                the run's whole state, replaced at every checkpoint: what --resume reads
                                (:mod:`xt28_policy.run_state`)
    run.json                    lessons, steps per lesson, n_envs, PPOConfig, RunConfig, init (fixed at creation)
    init.json                   the behaviour-cloning warm start, when the run began with one
    state.json                  current lesson, its first timestep, training wall and CPU time so far, best per
                                lesson (a readable copy of what run_state.pt holds)
    metrics.csv                 one row per evaluation (all lessons)
    learning_curve.png          its plot (``xt28_policy.report.plot_learning_curve``)
    tb/                         TensorBoard events (SB3 logger + evaluations)
    logs/session_<k>/           SB3 progress.csv of each session (a resumed run starts a new one)
    lesson<L>/best_policy.pt    the lesson's best policy by (success rate, normalised return), exported
                                (+ .json), and best.json: its evaluation

Runs from before ``run_state.pt`` kept SB3 checkpoints in ``lesson<L>/checkpoints/ckpt_<timesteps>.zip``;
``--resume`` still starts from the latest of those once (the episodes in progress then start anew).
"""

from __future__ import annotations

import json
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
        train_cpu_s: CPU time of all sessions' processes up to the last save [s] (:mod:`xt28_policy.cpu_time`),
            counted from step ``cpu_from_timesteps``.
        cpu_from_timesteps: where ``train_cpu_s`` began: 0, the whole run; a run from before CPU time was counted
            starts counting at the step its next session begins (None until then).
        last_eval_timesteps: ``num_timesteps`` of the last evaluation of the current lesson.
        best: per lesson (str key), the best evaluation so far: timesteps, success_rate, normalised_return_mean.
    """

    lessons: tuple[int, ...]
    steps_per_lesson: int
    index: int = 0
    lesson_start_timesteps: int = 0
    train_wall_s: float = 0.0
    last_eval_timesteps: int = 0
    train_cpu_s: float = 0.0
    cpu_from_timesteps: int | None = 0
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
    from xt28_sim.files import write_atomically

    write_atomically(path, lambda f: f.write(json.dumps(data, indent=1) + "\n"), binary=False)


def state_dict(state: CurriculumState) -> dict:
    """The state as plain JSON types (what state.json and run_state.pt hold)."""
    d = asdict(state)
    d["lessons"] = list(state.lessons)
    return d


def state_from_dict(d: dict) -> CurriculumState:
    """The state of :func:`state_dict` (a run's from before CPU time was counted: ``cpu_from_timesteps`` None)."""
    counted = {} if "train_cpu_s" in d else {"cpu_from_timesteps": None}
    return CurriculumState(**{**d, **counted, "lessons": tuple(d["lessons"]), "best": dict(d.get("best") or {})})


def save_state(run_dir: Path, state: CurriculumState) -> None:
    _write_json(Path(run_dir) / "state.json", state_dict(state))


def load_state(run_dir: Path) -> CurriculumState:
    """The state of a run directory.

    Raises:
        CheckpointError: no ``state.json`` there (not a run directory, or never started).
    """
    path = Path(run_dir) / "state.json"
    require(path.is_file(), CheckpointError,
            f"'{path}' not found: '{run_dir}' is not a training run directory (start one with xt28-train --run-dir)")
    return state_from_dict(json.loads(path.read_text()))


def save_run_info(run_dir: Path, info: dict) -> None:
    _write_json(Path(run_dir) / "run.json", info)


def load_run_info(run_dir: Path) -> dict:
    path = Path(run_dir) / "run.json"
    require(path.is_file(), CheckpointError, f"'{path}' not found: '{run_dir}' is not a training run directory")
    return json.loads(path.read_text())


def run_controller(info: dict, run_dir: Path | str = "the run"):
    """The :class:`~xt28_policy.classical.ClassicalConfig` a residual run corrects, as its record ``info`` (its
    ``run.json``, and the copy in ``run_state.pt``) holds it under "classical_config" (written when the run is
    created), or None for a plain run.  So a run resumed after a change of the controller's defaults goes on
    correcting the controller it started on.  Raises CheckpointError naming the run and the field for a
    malformed record."""
    from xt28_policy.classical import config_from_dict as classical_from_dict

    if not info.get("run", {}).get("residual"):
        return None
    recorded = info.get("classical_config")
    require(recorded is not None, CheckpointError,
            f"'{run_dir}': a residual run's record (run.json) must name its controller under \"classical_config\"")
    try:
        return classical_from_dict(recorded, f"'{run_dir}': the run's record (run.json), field 'classical_config'")
    except ValueError as e:
        raise CheckpointError(str(e)) from None


def record_controller(info: dict, config=None) -> dict:
    """``info`` with ``config`` (a ClassicalConfig; None: today's defaults) recorded under "classical_config" if it
    is a residual run's."""
    from xt28_policy.classical import ClassicalConfig, config_dict

    if not info["run"]["residual"]:
        return info
    return {**info, "classical_config": config_dict(config or ClassicalConfig())}


def recorded_controller(run_dir: Path) -> tuple[dict | None, str]:
    """For a residual run whose state names no controller (from before they were recorded): the one its folder
    names, and where: ``run.json``'s "classical_config", else that of its latest lesson's best policy (the
    controller that policy was evaluated on); (None, "") when neither does."""
    run_json = Path(run_dir) / "run.json"
    if run_json.is_file():
        recorded = json.loads(run_json.read_text()).get("classical_config")
        if recorded is not None:
            return recorded, str(run_json)
    for best in sorted(Path(run_dir).glob("lesson*/best_policy.json"), reverse=True):
        recorded = json.loads(best.read_text()).get("classical_config")
        if recorded is not None:
            return recorded, str(best)
    return None, ""


def save_init(run_dir: Path, info: dict) -> None:
    """Record the warm start the run's first network came from (see :mod:`xt28_policy.imitation`)."""
    _write_json(Path(run_dir) / "init.json", info)


def load_init(run_dir: Path) -> dict | None:
    """The run's warm start record, None when its first network was random."""
    path = Path(run_dir) / "init.json"
    return json.loads(path.read_text()) if path.is_file() else None


def checkpoint_timesteps(path: Path) -> int:
    """The ``num_timesteps`` in a checkpoint's name (``ckpt_<timesteps>.zip``)."""
    m = _CKPT.search(Path(path).name)
    require(m is not None, CheckpointError, f"'{path}' is not named like a checkpoint, ckpt_<timesteps>.zip")
    return int(m.group(1))


def checkpoints(run_dir: Path, lesson: int) -> list[tuple[int, Path]]:
    """(timesteps, path) of a lesson's legacy SB3 checkpoints (runs from before run_state.pt), oldest first."""
    folder = lesson_dir(run_dir, lesson) / "checkpoints"
    found = [(int(m.group(1)), p) for p in folder.glob("ckpt_*.zip") if (m := _CKPT.search(p.name))]
    return sorted(found)


def latest_checkpoint(run_dir: Path, lesson: int) -> Path | None:
    found = checkpoints(run_dir, lesson)
    return found[-1][1] if found else None


def score(summary: dict) -> tuple[float, float]:
    """Ranking of evaluations: success rate first, then mean normalised return."""
    return float(summary["success_rate"]), float(summary["normalised_return_mean"])
