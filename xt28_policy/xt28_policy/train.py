"""``xt28-train``: PPO over the four-lesson curriculum [docs/specification.md §9], resumable; publishes its best policy.

    xt28-train --run-dir runs/lesson1 --lessons 1 --n-envs 2 --publish xt28_policy/xt28_policy/data/policy
    xt28-train --run-dir runs/lesson1 --resume            # after an interruption: continues exactly
    xt28-train --run-dir runs/lesson1 --resume --stop-after-h 2.5   # a session of 2.5 h, state saved at its end
    xt28-train --export-best runs/lesson1                 # copy its best policy + metrics into data/policy

The loop, per lesson: build the lesson's envs (one terrain each) -> start from the
run's saved state if it is in this lesson (resume), else from the previous lesson's
best policy, else a fresh network -> set the lesson's step size -> ``learn`` until
the lesson's budget, evaluating every 25 k steps and keeping the best policy -> next
lesson.  The run's whole state is one file, ``run_state.pt``, replaced at every
checkpoint and evaluation; Ctrl-C (SIGINT) or SIGTERM end a session at the next
rollout boundary with it saved.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path

from xt28_policy import curriculum, priority, run_state
from xt28_policy.config import LESSONS, PPOConfig, RunConfig, config_from_dict
from xt28_policy.config_cli import add_config_options, given
from xt28_policy.errors import CheckpointError, PolicyConfigError, require
from xt28_policy.parallel import DEFAULT_RAY_TRANSPORT, RAY_TRANSPORTS
from xt28_policy.stop import StopRequest

#: where the shipped policy lives (package data)
PACKAGE_POLICY_DIR = Path(__file__).resolve().parent / "data" / "policy"


def _load_model(path: Path, venv, lr: float):
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import ConstantSchedule

    return PPO.load(path, env=venv, device="cpu",
                    custom_objects={"learning_rate": lr, "lr_schedule": ConstantSchedule(lr)})


def _logger(run_dir: Path):
    from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat

    logs = run_dir / "logs"
    k = len(list(logs.glob("session_*"))) if logs.is_dir() else 0
    folder = logs / f"session_{k}"
    folder.mkdir(parents=True, exist_ok=True)
    return Logger(str(folder), [CSVOutputFormat(str(folder / "progress.csv")),
                                TensorBoardOutputFormat(str(run_dir / "tb"))])


@dataclass
class _Plan:
    """What a session runs: the run's configs and where it stands (mutated lesson by lesson)."""

    run_dir: Path
    info: dict  # run.json's content
    ppo: PPOConfig
    run: RunConfig
    n_envs: int
    init: str | None
    imitation: object | None
    state: curriculum.CurriculumState
    payload: dict | None = None  # the run state read at resume (its model: mid-lesson), None once used
    best_policy: dict | None = None  # the latest lesson's best policy, {"lesson", "state_dict"}

    @property
    def classical_config(self):
        """The classical controller a residual run corrects (None for a plain run): see
        :func:`xt28_policy.curriculum.run_controller`."""
        return curriculum.run_controller(self.info, self.run_dir)



@dataclass(frozen=True)
class Session:
    """How one session of a run runs: what the run is comes from its configs, these each session chooses anew.

    Attributes:
        n_envs: training environments (None: a new run's ``PPOConfig.n_envs``, a resumed run's own; a changed
            number on resume starts fresh episodes, not an exact continuation).
        subprocess: each environment in a process of its own (False: all in this process, for tests).
        ray: the environments in Ray actors (:class:`~xt28_policy.ray_vec_env.RayVecEnv`; "": Ray embedded, else
            a cluster address) instead of subprocesses: the same steps.  None: not.
        envs_per_actor: with ``ray``: environments stepped in turn by one actor (None: one actor per CPU).
        ray_transport: with ``ray``: how the learner talks to the actors ("socket", "calls", "compiled":
            :mod:`xt28_policy.ray_vec_env`).
        publish_dir: after each evaluation copy the best policy and the metrics here (None: nowhere).
        progress_bar: SB3's progress bar.
        stop: ends the session early at a rollout boundary, the state saved (SIGINT and SIGTERM do the same).
        eval_workers: local processes the evaluations' episodes are split over (1: in this process); the same
            episodes either way.
    """

    n_envs: int | None = None
    subprocess: bool = True
    ray: str | None = None
    envs_per_actor: int | None = None
    ray_transport: str = DEFAULT_RAY_TRANSPORT
    publish_dir: Path | None = None
    progress_bar: bool = True
    stop: StopRequest | None = None
    eval_workers: int = 1

    def __post_init__(self) -> None:
        w = self.eval_workers
        require(isinstance(w, int) and not isinstance(w, bool) and w >= 1, PolicyConfigError,
                f"eval_workers must be an int >= 1, got {w!r}")


#: the fields a resumed run may change (``option(..., resume=True)`` in xt28_policy.config), but n_envs, a
#: Session's: name -> the config class that holds it
RESUME_CHANGES = {f.name: cls for cls in (PPOConfig, RunConfig) for f in fields(cls)
                  if f.metadata.get("resume") and f.name != "n_envs"}


def train(run_dir: Path, ppo: PPOConfig | None = None, run: RunConfig | None = None, lessons: tuple[int, ...] = LESSONS,
          *, resume: bool = False, init: str | None = None, imitation=None, session: Session = Session(),
          changes: dict | None = None):
    """Run (or resume) the curriculum in ``run_dir``; returns the last lesson's SB3 model (None: nothing to train).

    A new run is made of ``ppo``, ``run`` and ``lessons``.  ``init="classical"`` starts the first lesson's fresh
    network from a behaviour-cloning warm start on the classical controller (:mod:`xt28_policy.imitation`,
    settings ``imitation``); the path of an exported policy (``.pt``) starts it from that policy's actor and
    critic (log sigma from ``imitation.log_std``, fresh Adam state); ``None`` from a random network.

    On resume everything comes from the run's ``run_state.pt`` (configs, curriculum position, weights, Adam,
    random generators, the episodes in progress): the run continues as if never stopped.  ``changes`` then
    names the settings that may change, by their config fields (:data:`RESUME_CHANGES`, the fields marked
    ``resume`` in :mod:`xt28_policy.config`; ``steps_per_lesson`` changes the lessons not finished).
    ``session``: how this session runs (:class:`Session`).

    Raises:
        CheckpointError: resume without a run there, or a new run where one already is.
        PolicyConfigError: ``changes`` for a new run (its configs hold them), or a field that cannot change.
    """
    run_dir = Path(run_dir)
    changes = dict(changes or {})
    unknown = sorted(set(changes) - set(RESUME_CHANGES))
    require(not unknown, PolicyConfigError,
            f"changes {unknown} cannot change on resume; these can: {', '.join(RESUME_CHANGES)} (and n_envs, a "
            "Session's)")
    require(resume or not changes, PolicyConfigError,
            f"changes {sorted(changes)} are for a resumed run; a new run takes them in its PPOConfig and RunConfig")
    if resume:
        plan = _plan_resume(run_dir, session.n_envs, changes)
    else:
        plan = _plan_new(run_dir, ppo or PPOConfig(), run or RunConfig(), lessons, session.n_envs, init, imitation)
    import torch  # (after the plan: a run directory that is not one is refused without torch's 2 s import)

    torch.set_num_threads(plan.run.torch_threads)
    stop = session.stop or StopRequest()
    model = None
    if plan.state.finished:
        lessons_done = ", ".join(str(k) for k in plan.state.lessons)
        print(f"[train] the run in {run_dir} has finished its lessons ({lessons_done}): nothing to train; its best "
              f"policies are in {run_dir}/lesson<L>/best_policy.pt (a new run can start from one with --init)",
              flush=True)
    with stop.on_signals():
        while not plan.state.finished:
            model, stopped = _run_lesson(plan, session, stop)
            if stopped:
                break
    return model


def _plan_new(run_dir: Path, ppo: PPOConfig, run: RunConfig, lessons, n_envs, init, imitation) -> _Plan:
    from xt28_policy.imitation import ImitationConfig

    require(init in (None, "classical") or str(init).endswith(".pt"), PolicyConfigError,
            f"init must be None, 'classical' or an exported policy (.pt), got {init!r}")
    require(not (run.residual and init == "classical"), PolicyConfigError,
            "init 'classical' (a clone of the classical controller) does not fit a residual run, which adds its "
            "actions to the controller's: start it from a fresh network (--init random; its action head starts "
            "at zero) or from a residual export")
    require(not (ppo.use_sde and init is not None), PolicyConfigError,
            "use_sde (gSDE) with a warm start (--init): the warm start sets a state-independent sigma "
            "(--init-log-std), which under gSDE would be the log sigma of its noise weights, several times the "
            "action sigma meant; start a gSDE run from a fresh network")
    require(not (ppo.normalise_observations and init == "classical"), PolicyConfigError,
            "normalise_observations with a warm start (--init classical): the clone is fitted to raw "
            "observations, which the scaler would begin to standardise under it; start such a run from a fresh "
            "network or from an export trained with it")
    require(not (run_dir / "state.json").exists() and not run_state.path(run_dir).exists(), CheckpointError,
            f"'{run_dir}' already holds a run; pass --resume to continue it or choose another --run-dir")
    controller = None  # (a residual run records the controller it corrects: today's, or its --init export's)
    if init not in (None, "classical"):  # (refused now, not after the envs are made, and no run folder left)
        exported = _check_init_export(Path(init), run.residual, run.residual_channels, run.residual_on,
                                      ppo.normalise_observations, run.wheel_actions)
        controller = exported.base.config if exported.base is not None else None
    lessons = tuple(lessons)
    require(len(lessons) > 0 and all(L in LESSONS for L in lessons), PolicyConfigError,
            f"lessons must be a non-empty sequence of {LESSONS}, got {lessons!r}")
    n_envs = n_envs or ppo.n_envs
    imitation = (imitation or ImitationConfig()) if init else None
    run_dir.mkdir(parents=True, exist_ok=True)
    state = curriculum.CurriculumState(lessons=lessons, steps_per_lesson=run.steps_per_lesson)
    info = curriculum.record_controller(dict(lessons=list(lessons), n_envs=n_envs, ppo=ppo.to_dict(), run=run.to_dict(),
                                             init=init, imitation=imitation.to_dict() if imitation else None,
                                             created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())), controller)
    curriculum.save_run_info(run_dir, info)
    curriculum.save_state(run_dir, state)
    return _Plan(run_dir, info, ppo, run, n_envs, init, imitation, state)


def _plan_resume(run_dir: Path, n_envs: int | None, changes: dict) -> _Plan:
    """The plan of a resumed run, with ``changes`` (:data:`RESUME_CHANGES` fields) applied: those of PPOConfig
    recorded in run.json, ``torch_threads`` for this session, ``steps_per_lesson`` in the curriculum's state."""
    from xt28_policy.imitation import ImitationConfig

    payload = run_state.load(run_dir)
    info = payload["info"] if payload else curriculum.load_run_info(run_dir)
    state = curriculum.state_from_dict(payload["curriculum"]) if payload else curriculum.load_state(run_dir)
    imitation = config_from_dict(ImitationConfig, info["imitation"]) if info.get("imitation") else None
    ppo = config_from_dict(PPOConfig, info["ppo"])
    run = config_from_dict(RunConfig, info["run"])
    changes = {k: v for k, v in changes.items() if v is not None}
    # RunConfig's for this session (run.json keeps the run's own); steps_per_lesson: the budget of the lessons not
    # finished yet, which the curriculum's state holds
    run = run.replace(**{k: v for k, v in changes.items() if RESUME_CHANGES[k] is RunConfig})
    if "steps_per_lesson" in changes:
        state = state.with_(steps_per_lesson=int(changes["steps_per_lesson"]))
    ppo_changes = {k: v for k, v in changes.items() if RESUME_CHANGES[k] is PPOConfig and v != getattr(ppo, k)}
    if ppo_changes:
        ppo = ppo.replace(**ppo_changes)
        info = {**info, "ppo": ppo.to_dict()}
        curriculum.save_run_info(run_dir, info)
    if run.residual and "classical_config" not in info:  # a run from before the controller was recorded
        recorded, where = curriculum.recorded_controller(run_dir)
        if recorded is not None:
            info = {**info, "classical_config": recorded}
            print(f"[train] the run's state named no classical controller: it corrects the one {where} names",
                  flush=True)
        else:
            info = curriculum.record_controller(info)
            print(f"[train] {run_dir} names no classical controller (a residual run from before they were "
                  f"recorded): it corrects today's defaults from now on, recorded in its run.json", flush=True)
        curriculum.save_run_info(run_dir, info)
    curriculum.run_controller(info, run_dir)  # (a malformed record fails here, before any env is made)
    best = payload.get("best_policy") if payload else None
    return _Plan(run_dir, info, ppo, run, n_envs or info["n_envs"], info.get("init"), imitation, state,
                 payload=payload if payload and payload["model"] is not None else None, best_policy=best)


def _run_lesson(plan: _Plan, session: Session, stop: StopRequest):
    """Train the current lesson of ``plan`` to its budget (or to ``stop``); returns (model, stopped early)."""
    from xt28_policy.callbacks import (
        CriticWarmupCallback,
        CurriculumCallback,
        ObservationScalerCallback,
        TargetToleranceCallback,
        TorchThreadsCallback,
    )
    from xt28_policy.model import bfloat16_warning, minibatch_note, set_learning_rate, set_update_dtype

    run_dir, ppo, run, state = plan.run_dir, plan.ppo, plan.run, plan.state
    lesson, lr, saved = state.lesson, ppo.learning_rate(state.lesson), plan.payload
    legacy = (None if saved is not None or run_state.path(run_dir).is_file()
              else curriculum.latest_checkpoint(run_dir, lesson))
    # episode seeds differ per session: seed + the step this session starts at (a saved state restores its own)
    first_step = (saved["model"]["num_timesteps"] if saved else curriculum.checkpoint_timesteps(legacy) if legacy
                  else state.lesson_start_timesteps)
    venv = _lesson_envs(plan, session, first_step)
    try:
        model, source, warm = _starting_model(plan, venv, first_step, legacy, session.subprocess)
        state = plan.state  # (a warm start adds its wall time)
        set_learning_rate(model, lr)
        set_update_dtype(model, ppo.update_dtype)
        if (slow := bfloat16_warning(ppo.update_dtype)) is not None:
            print(f"[train] warning: {slow}", flush=True)
        if (note := minibatch_note(ppo, plan.n_envs)) is not None:
            print(f"[train] note: {note}", flush=True)
        model.target_kl = ppo.target_kl
        model.set_logger(_logger(run_dir))
        print(f"[train] lesson {lesson} (lr {lr:g}, {plan.n_envs} envs) from {source} at step {model.num_timesteps}; "
              f"lesson ends at step {state.lesson_end_timesteps}", flush=True)
        best = plan.best_policy if plan.best_policy is not None and plan.best_policy["lesson"] == lesson else None
        callback = CurriculumCallback(run_dir, state, ppo, run, plan.n_envs, venv, plan.info, best,
                                      session.publish_dir, init=curriculum.load_init(run_dir),
                                      evaluate_first=warm is not None, stop=stop, eval_workers=session.eval_workers)
        remaining = state.lesson_end_timesteps - model.num_timesteps
        if remaining > 0:
            callbacks = [callback, TorchThreadsCallback(run.torch_threads)]
            if ppo.normalise_observations:  # (first: the scaling is updated before the evaluation and checkpoint)
                callbacks.insert(0, ObservationScalerCallback())
            if run.loosens_target:
                callbacks.append(TargetToleranceCallback(run, state.lesson_start_timesteps))
                print(f"[train] {_target_tolerance_note(run, model.num_timesteps - state.lesson_start_timesteps)}",
                      flush=True)
            if state.index == 0 and ppo.critic_warmup_steps > 0:
                callbacks.append(CriticWarmupCallback(state.lesson_start_timesteps + ppo.critic_warmup_steps))
            if saved is not None:
                run_state.restore_rng(saved)  # the last thing before learn: nothing may draw from them in between
            model.learn(remaining, callback=callbacks, reset_num_timesteps=False, progress_bar=session.progress_bar)
            state = callback.state
        plan.payload, plan.best_policy = None, callback.best_policy
        if legacy is not None and run_state.path(run_dir).is_file():  # replaced by run_state.pt
            shutil.rmtree(legacy.parent, ignore_errors=True)
        if callback.stopped:
            plan.state = state
            return model, True
        state = state.next_lesson(model.num_timesteps).with_(train_wall_s=callback.wall_s(),
                                                              train_cpu_s=callback.cpu_s())
        run_state.save(run_dir, run_state.between_lessons(curriculum.state_dict(state), plan.info, plan.best_policy))
        curriculum.save_state(run_dir, state)
        plan.state = state
        return model, False
    finally:
        venv.close()


def _lesson_envs(plan: _Plan, session: Session, first_step: int):
    """The current lesson's training envs (seeded from ``first_step``), with the run's wrappers."""
    from xt28_policy.envs import make_vec_env

    run = plan.run
    venv = make_vec_env(plan.state.lesson, plan.n_envs, seed=run.seed + first_step, subprocess=session.subprocess,
                        randomise=run.domain_randomisation, action_rate_penalty=run.action_rate_penalty,
                        action_delay_steps=run.action_delay_steps, ray=session.ray,
                        envs_per_actor=session.envs_per_actor, ray_transport=session.ray_transport,
                        residual=run.residual,
                        residual_channels=run.residual_channels, residual_on=run.residual_on,
                        classical_config=plan.classical_config, reward=_training_reward(run),
                        wheel_actions=run.wheel_actions)
    if plan.ppo.normalise_returns:
        from stable_baselines3.common.vec_env import VecNormalize

        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=plan.ppo.gamma)
    return venv


def _target_tolerance_note(run: RunConfig, lesson_steps: int) -> str:
    """What the training envs count as a target reached ``lesson_steps`` into the lesson, in words."""
    d, psi = run.target_tolerance(lesson_steps)
    note = f"the training envs count a target reached within {d:.2f} m and {math.degrees(psi):.1f} deg now"
    if run.train_target_tolerance_steps:
        note += (f", shrinking at every rollout's start to the paper's 0.3 m and 9 deg by the lesson's step "
                 f"{run.train_target_tolerance_steps}")
    return note + " (the evaluation counts the paper's)"


def _training_reward(run: RunConfig):
    """The training envs' reward: the paper's, with the run's heading scale and target bonus (the evaluation's
    stays the paper's)."""
    from xt28_sim.reward import PAPER

    changes = {name: float(v) for name, v in (("k_d_m", run.reward_k_d_m),
                                              ("target_bonus_fraction", run.reward_target_bonus))
               if v != getattr(PAPER, name)}
    return PAPER.replace(**changes) if changes else PAPER


def _starting_model(plan: _Plan, venv, first_step: int, legacy: Path | None, subprocess: bool = True):
    """The model the current lesson starts from, in this order: a pre-run_state checkpoint (``legacy``), the run's
    saved state, the previous lesson's best policy, the run's ``init`` (a warm start or an export), a fresh network.

    ``subprocess``: the session's (False: a warm start's demonstrations are driven in this process too).
    Returns (model, where it came from in words, the warm start's record or None).
    """
    from xt28_policy.export import NETWORK_KEYS
    from xt28_policy.imitation import warm_start
    from xt28_policy.model import make_ppo

    run_dir, ppo, run, state, saved = plan.run_dir, plan.ppo, plan.run, plan.state, plan.payload
    lesson = state.lesson
    if legacy is not None:
        model = _load_model(legacy, venv, ppo.learning_rate(lesson))
        return model, f"{legacy} (a checkpoint from before run_state.pt: episodes start anew)", None
    model = make_ppo(venv, ppo, lesson, seed=run.seed)
    venv.seed(run.seed + first_step)  # (SB3 seeded the envs with the bare seed)
    if saved is not None:
        run_state.restore_model(model, saved)
        exact = run_state.restore_envs(model, venv, saved)
        return model, f"{run_state.path(run_dir)}" + (
            "" if exact else f" (saved with {len(saved['envs'])} envs, now {plan.n_envs}: episodes start anew, "
                             "not an exact continuation)"), None
    if state.index > 0:
        previous = state.lessons[state.index - 1]
        best = plan.best_policy
        require(best is not None and best["lesson"] == previous, CheckpointError,
                f"'{run_dir}': lesson {previous} left no best policy in {run_state.FILE} to start lesson {lesson}")
        model.policy.load_state_dict(best["state_dict"])
        model.num_timesteps = state.lesson_start_timesteps  # the step count goes on
        return model, f"lesson {previous}'s best policy (fresh Adam state)", None
    if plan.init == "classical":
        network = {k: getattr(ppo, k) for k in NETWORK_KEYS}
        workers = (os.cpu_count() or 1) if subprocess else 1  # (the same demonstrations either way)
        warm = warm_start(model, lesson, plan.imitation, plan.n_envs, workers=workers, seed=run.seed,
                          network=network, wheel_actions=run.wheel_actions)
        curriculum.save_init(run_dir, warm)
        plan.state = state.with_(train_wall_s=state.train_wall_s + warm["wall_s"],
                                 train_cpu_s=state.train_cpu_s + warm["cpu_s"])
        curriculum.save_state(run_dir, plan.state)
        return model, "a behaviour-cloning warm start", warm
    if plan.init is not None:
        warm = _start_from_export(model, Path(plan.init), plan.imitation, run.residual, run.residual_channels,
                                  run.residual_on, run.wheel_actions)
        curriculum.save_init(run_dir, warm)
        return model, f"the exported policy {plan.init}", warm
    if run.residual:
        from xt28_policy.model import zero_action_head

        zero_action_head(model)
        return model, "a fresh network (its action head zeroed: the classical controller's actions at first)", None
    return model, "a fresh network", None


def _check_init_export(path: Path, residual: bool = False, channels: tuple[str, ...] | None = None,
                       on: str = "actions", scaled: bool = False, wheel_actions: str = "torque"):
    """The exported policy at ``path``, refused where its network would mean another thing in this run (checked
    when a run is planned, before any env is made, and again where it is loaded)."""
    from xt28_policy.export import load_exported

    exported = load_exported(path)
    kind = "a residual actor (its action added to the classical controller's)" if exported.base else "a plain actor"
    require((exported.base is not None) == residual, CheckpointError,
            f"'{path}' is {kind} and this run is {'' if residual else 'not '}residual (--residual): "
            f"its network would mean another thing here")
    require(not residual or channels is None or set(exported.channels) == set(channels), CheckpointError,
            f"'{path}' corrects the action groups {list(exported.channels)} and this run {list(channels or ())} "
            f"(--residual-channels): its network would mean another thing here")
    require(not residual or exported.on == on, CheckpointError,
            f"'{path}' corrects the controller's {exported.on} and this run its {on} (--residual-on): its network "
            f"would mean another thing here")
    has = exported.module.features_extractor.net.scaler is not None
    require(has == scaled, CheckpointError,
            f"'{path}' was trained {'with' if has else 'without'} observation scaling and this run "
            f"{'scales' if scaled else 'does not scale'} them (--normalise-observations): its network would mean "
            "another thing here")
    require(exported.wheel_actions == wheel_actions, CheckpointError,
            f"'{path}' was trained with {exported.wheel_actions} wheel actions and this run's are {wheel_actions} "
            f"(--wheel-actions): its network would mean another thing here")
    return exported


def _start_from_export(model, path: Path, imitation, residual: bool = False,
                       channels: tuple[str, ...] | None = None, on: str = "actions",
                       wheel_actions: str = "torque") -> dict:
    """Load an exported policy's actor and critic into a fresh SB3 model; returns what init.json records."""
    import torch

    exported = _check_init_export(path, residual, channels, on, model.policy.features_extractor.net.scaler is not None,
                                  wheel_actions)
    missing, unexpected = model.policy.load_state_dict(exported.module.state_dict(), strict=False)
    require(not unexpected and all(k == "log_std" or k.startswith(("pi_features_extractor.", "vf_features_extractor."))
                                   for k in missing), CheckpointError,
            f"'{path}' does not fit this run's network (missing {missing}, unexpected {unexpected})")
    with torch.no_grad():
        model.policy.log_std.fill_(imitation.log_std)
    source = exported.metadata.get("init") or {"kind": "random"}
    print(f"[train] first network from the exported policy {path} (lesson {exported.metadata.get('lesson')}, "
          f"{exported.metadata.get('num_timesteps')} steps), log sigma {imitation.log_std}", flush=True)
    return {**{k: v for k, v in source.items() if k != "kind"}, "kind": source.get("kind", "random"),
            "exported": str(path), "exported_lesson": exported.metadata.get("lesson"),
            "exported_timesteps": exported.metadata.get("num_timesteps"), "wall_s": source.get("wall_s", 0.0)}


def export_best(run_dir: Path, dest: Path = PACKAGE_POLICY_DIR, lesson: int | None = None,
                residual_channels: tuple[str, ...] | None = None) -> Path:
    """Publish the best policy of a run (default: of its latest lesson with one) with its metrics to ``dest``
    (``residual_channels``: a residual one correcting only these action groups, evaluated again)."""
    from xt28_policy.report import publish

    return publish(run_dir, dest, lesson, residual_channels)


def _parser() -> argparse.ArgumentParser:
    from xt28_policy.imitation import ImitationConfig

    p = argparse.ArgumentParser(prog="xt28-train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run-dir", type=Path, help="folder of the run (checkpoints, logs, metrics)")
    p.add_argument("--lessons", type=int, nargs="+", default=list(LESSONS), choices=list(LESSONS),
                   help="the curriculum's lessons, in order (default 1 2 3 4); fixed at the run's creation")
    p.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its latest checkpoint")
    p.add_argument("--publish", type=Path, default=None,
                   help="after each evaluation copy the best policy + metrics here (e.g. xt28_policy/xt28_policy/"
                        "data/policy)")
    p.add_argument("--init", default="random", metavar="random|classical|FILE.pt",
                   help="start of the first lesson's network: random (the paper's), classical (a behaviour-cloning "
                        "warm start on the classical controller, see xt28_policy.imitation and the --init-* options) "
                        "or an exported policy (e.g. the shipped xt28_policy/xt28_policy/data/policy/policy.pt, to "
                        "continue from it); fixed at the run's creation")
    p.add_argument("--stop-after-h", type=float, default=None, metavar="HOURS",
                   help="end this session at the first rollout boundary after HOURS of wall time, with the run's "
                        "state saved (for sessions that are killed after a fixed time; SIGINT/SIGTERM do the same "
                        "at any time)")
    p.add_argument("--stop-at-step", type=int, default=None, metavar="STEP",
                   help="end this session at the first rollout boundary at or after this step, state saved")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="the training envs in Ray actors instead of subprocesses (the same steps): without ADDRESS "
                        "Ray starts embedded on this machine; 'auto', 'ray://HOST:10001' or 'HOST:6379' joins a "
                        "cluster; may change on --resume")
    p.add_argument("--envs-per-actor", type=int, default=None, metavar="K",
                   help="with --ray: environments stepped in turn by one Ray actor (default: the envs spread evenly "
                        "over the cluster's CPUs, an actor per CPU)")
    p.add_argument("--ray-transport", choices=RAY_TRANSPORTS, default=DEFAULT_RAY_TRANSPORT,
                   help="with --ray: how the learner talks to the actors: 'socket' (default: a direct connection "
                        "to each, no core while idle), 'calls' (ordinary Ray calls, ~1 ms each) or 'compiled' (a "
                        "Ray Compiled Graph, whose idle readers busy-poll a core each)")
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--eval-workers", type=int, default=min(2, os.cpu_count() or 1), metavar="N",
                   help="local processes the evaluations' episodes are split over (the same episodes as in one; "
                        "default: up to 2, the cores of this machine); may change on --resume")
    p.add_argument("--export-best", type=Path, default=None, metavar="RUN_DIR",
                   help="only publish RUN_DIR's best policy (to --publish, default the package's data/policy); "
                        "with --residual-channels, a residual one correcting only those (evaluated again)")
    # every hyperparameter, from the config dataclasses (xt28_policy.config_cli)
    add_config_options(p.add_argument_group("PPO and network (PPOConfig; defaults: the paper's)"), PPOConfig,
                       resume_help=True)
    add_config_options(p.add_argument_group("the run's schedule and deviations (RunConfig)"), RunConfig,
                       resume_help=True)
    add_config_options(p.add_argument_group("the warm start of --init classical / FILE.pt (ImitationConfig)"),
                       ImitationConfig, prefix="init_")
    return p


def main(argv: list[str] | None = None) -> int:
    from xt28_policy.errors import Xt28PolicyError
    from xt28_policy.imitation import ImitationConfig
    from xt28_sim.errors import Xt28SimError

    p = _parser()
    a = p.parse_args(argv)
    if a.export_best is not None:
        channels = given(a, RunConfig).get("residual_channels")  # (--residual-channels: publish it correcting those)
        if channels is not None:
            print(f"publishing {a.export_best}'s best policy correcting {', '.join(channels)} only; evaluating it "
                  f"again on the run's evaluation episodes (about a minute)", flush=True)
        try:
            out = export_best(a.export_best, a.publish or PACKAGE_POLICY_DIR, residual_channels=channels)
        except (Xt28PolicyError, Xt28SimError, OSError) as e:
            print(f"xt28-train: error: {' '.join(str(e).split())}", file=sys.stderr)
            return 1
        print(f"published {out} and its metrics from {a.export_best}")
        return 0
    if a.run_dir is None:
        p.error("--run-dir is required (or --export-best RUN_DIR)")
    if a.stop_after_h is not None and not a.stop_after_h > 0:
        p.error(f"--stop-after-h must be a positive number of hours, got {a.stop_after_h}")
    stop = StopRequest(after_s=None if a.stop_after_h is None else 3600.0 * a.stop_after_h,
                       at_timesteps=a.stop_at_step)
    # the fields a resumed run may change go to train() by their names; the others make a new run's configs
    changes = {**given(a, PPOConfig, resume=True), **given(a, RunConfig, resume=True)}
    n_envs = changes.pop("n_envs", None)
    fixed = {**given(a, PPOConfig, resume=False), **given(a, RunConfig, resume=False)}
    warm = given(a, ImitationConfig)
    init = None if a.init == "random" else a.init
    if a.resume and (fixed or warm):
        names = ", ".join(sorted(fixed) + sorted(warm))
        p.error(f"--resume continues the run with the settings it was created with; {names} cannot change (start "
                "a new run, e.g. with --init RUN_DIR/lesson<L>/best_policy.pt)")
    if warm and not init:
        p.error(f"the warm-start options ({', '.join(sorted(warm))}) need --init classical or --init FILE.pt")
    if init not in (None, "classical") and not Path(init).is_file():
        p.error(f"--init: '{init}' is neither random, classical nor an exported policy file (.pt)")
    yielding = priority.give_way()  # (a niced run in a session of its own: its autogroup niced too)
    if yielding:
        print(f"[train] {yielding}", flush=True)
    try:
        if a.resume:
            ppo, run, imitation = None, None, None
        else:
            ppo = PPOConfig().replace(**{k: v for k, v in {**fixed, **changes}.items() if hasattr(PPOConfig, k)})
            run_fields = {k: v for k, v in {**fixed, **changes}.items() if hasattr(RunConfig, k)}
            run_fields.setdefault("torch_threads", min(RunConfig.torch_threads, os.cpu_count() or 1))
            run = RunConfig().replace(**run_fields)
            imitation = ImitationConfig(**warm) if init else None
        session = Session(n_envs=n_envs, ray=a.ray, envs_per_actor=a.envs_per_actor,
                          ray_transport=a.ray_transport, publish_dir=a.publish,
                          progress_bar=not a.no_progress_bar, stop=stop, eval_workers=a.eval_workers)
        train(a.run_dir, ppo, run, tuple(a.lessons), resume=a.resume, init=init, imitation=imitation,
              session=session, changes=changes if a.resume else None)
    except (Xt28PolicyError, Xt28SimError, OSError) as e:
        print(f"xt28-train: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
