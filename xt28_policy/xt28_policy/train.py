"""``xt28-train``: PPO over the four-lesson curriculum [SPEC section 7], resumable, publishing its best policy.

    xt28-train --run-dir runs/lesson1 --lessons 1 --n-envs 2 --publish xt28_policy/xt28_policy/data/policy
    xt28-train --run-dir runs/lesson1 --resume            # after an interruption: same lesson, steps continue
    xt28-train --export-best runs/lesson1                 # copy its best policy + metrics into data/policy

The loop, per lesson: build the lesson's envs (one terrain each) -> start from the
latest checkpoint of this lesson if there is one (resume), else from the previous
lesson's best policy, else a fresh network -> set the lesson's step size ->
``learn`` until the lesson's budget, evaluating every 25 k steps and keeping the
best policy -> next lesson.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from xt28_policy import curriculum as K
from xt28_policy.config import LESSONS, PPOConfig, RunConfig, config_from_dict
from xt28_policy.errors import CheckpointError, PolicyConfigError, require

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


def train(run_dir: Path, ppo: PPOConfig | None = None, run: RunConfig | None = None, lessons: tuple[int, ...] = LESSONS,
          resume: bool = False, publish_dir: Path | None = None, progress_bar: bool = True,
          n_envs: int | None = None, subprocess: bool = True, steps_per_lesson: int | None = None,
          update_dtype: str | None = None, torch_threads: int | None = None, init: str | None = None,
          imitation=None, target_kl: float | None = None, learning_rates: tuple | None = None,
          critic_warmup_steps: int | None = None):
    """Run (or resume) the curriculum in ``run_dir``; returns the last lesson's SB3 model.

    ``init="classical"`` starts the first lesson's fresh network from a behaviour-cloning warm start on the
    classical controller (:mod:`xt28_policy.imitation`, settings ``imitation``); the path of an exported
    policy (``.pt``) starts it from that policy's actor and critic (log sigma from ``imitation.log_std``,
    fresh Adam state); ``None`` from a random network.

    On resume the configs come from the run's ``run.json``; ``n_envs``, ``update_dtype``, ``torch_threads``
    and ``steps_per_lesson`` may be changed (the latter for the lessons not finished yet).

    Raises:
        CheckpointError: resume without a run there, or a new run where one already is.
    """
    import torch

    from xt28_policy.callbacks import CriticWarmupCallback, CurriculumCallback, TorchThreadsCallback
    from xt28_policy.envs import make_vec_env
    from xt28_policy.export import NETWORK_KEYS
    from xt28_policy.imitation import ImitationConfig, warm_start
    from xt28_policy.model import make_ppo, set_learning_rate, set_update_dtype

    run_dir = Path(run_dir)
    ppo, run = ppo or PPOConfig(), run or RunConfig()
    require(init in (None, "classical") or str(init).endswith(".pt"), PolicyConfigError,
            f"init must be None, 'classical' or an exported policy (.pt), got {init!r}")
    if resume:
        info = K.load_run_info(run_dir)
        init = info.get("init")
        imitation = config_from_dict(ImitationConfig, info["imitation"]) if info.get("imitation") else None
        ppo = config_from_dict(PPOConfig, info["ppo"])
        run = config_from_dict(RunConfig, info["run"])
        if torch_threads is not None:
            run = run.replace(torch_threads=int(torch_threads))
        state = K.load_state(run_dir)
        if steps_per_lesson is not None:  # a longer (or shorter) budget for the lessons not finished yet
            state = state.with_(steps_per_lesson=int(steps_per_lesson))
        n_envs = n_envs or info["n_envs"]
        changes = {k: v for k, v in dict(update_dtype=update_dtype, target_kl=target_kl,
                                         learning_rates=None if learning_rates is None else tuple(learning_rates),
                                         critic_warmup_steps=critic_warmup_steps).items()
                   if v is not None and v != getattr(ppo, k)}
        if changes:
            ppo = ppo.replace(**changes)
            K.save_run_info(run_dir, {**info, "ppo": ppo.to_dict()})
    else:
        require(not (run_dir / "state.json").exists(), CheckpointError,
                f"'{run_dir}' already holds a run; pass --resume to continue it or choose another --run-dir")
        lessons = tuple(lessons)
        require(len(lessons) > 0 and all(L in LESSONS for L in lessons), PolicyConfigError,
                f"lessons must be a non-empty sequence of {LESSONS}, got {lessons!r}")
        n_envs = n_envs or ppo.n_envs
        imitation = (imitation or ImitationConfig()) if init else None
        run_dir.mkdir(parents=True, exist_ok=True)
        state = K.CurriculumState(lessons=lessons, steps_per_lesson=run.steps_per_lesson)
        K.save_run_info(run_dir, dict(lessons=list(lessons), n_envs=n_envs, ppo=ppo.to_dict(), run=run.to_dict(),
                                      init=init, imitation=imitation.to_dict() if imitation else None,
                                      created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())))
        K.save_state(run_dir, state)
    torch.set_num_threads(run.torch_threads)
    model = None
    while not state.finished:
        lesson = state.lesson
        lr = ppo.learning_rate(lesson)
        ckpt = K.latest_checkpoint(run_dir, lesson)
        start = ckpt or K.start_policy(run_dir, state)
        # episode seeds differ per session: seed + the step this session starts at
        first_step = K.checkpoint_timesteps(ckpt) if ckpt else state.lesson_start_timesteps
        venv = make_vec_env(lesson, n_envs, seed=run.seed + first_step, subprocess=subprocess)
        try:
            warm = None
            if start is None:
                model = make_ppo(venv, ppo, lesson, seed=run.seed)
                if init == "classical":
                    network = {k: getattr(ppo, k) for k in NETWORK_KEYS}
                    warm = warm_start(model, lesson, imitation, n_envs, workers=os.cpu_count() or 1, seed=run.seed,
                                      network=network)
                    K.save_init(run_dir, warm)
                    state = state.with_(train_wall_s=state.train_wall_s + warm["wall_s"])
                    K.save_state(run_dir, state)
                elif init is not None:
                    warm = _start_from_export(model, Path(init), imitation)
                    K.save_init(run_dir, warm)
            else:
                model = _load_model(start, venv, lr)
                if ckpt is None:  # a new lesson from the previous one's best: the step count goes on
                    model.num_timesteps = state.lesson_start_timesteps
            set_learning_rate(model, lr)
            set_update_dtype(model, ppo.update_dtype)
            model.target_kl = ppo.target_kl
            model.set_logger(_logger(run_dir))
            print(f"[train] lesson {lesson} (lr {lr:g}, {n_envs} envs) from "
                  f"{start if start else 'a fresh network'} at step {model.num_timesteps}; "
                  f"lesson ends at step {state.lesson_end_timesteps}", flush=True)
            callback = CurriculumCallback(run_dir, state, ppo, run, n_envs, publish_dir, init=K.load_init(run_dir),
                                          evaluate_first=warm is not None)
            remaining = state.lesson_end_timesteps - model.num_timesteps
            if remaining > 0:
                callbacks = [callback, TorchThreadsCallback(run.torch_threads)]
                if state.index == 0 and ppo.critic_warmup_steps > 0:
                    callbacks.append(CriticWarmupCallback(state.lesson_start_timesteps + ppo.critic_warmup_steps))
                model.learn(remaining, callback=callbacks, reset_num_timesteps=False, progress_bar=progress_bar)
                state = callback.state
            state = state.next_lesson(model.num_timesteps).with_(train_wall_s=callback.wall_s())
            K.save_state(run_dir, state)
        finally:
            venv.close()
    return model


def _start_from_export(model, path: Path, imitation) -> dict:
    """Load an exported policy's actor and critic into a fresh SB3 model; returns what init.json records."""
    import torch

    from xt28_policy.export import load_exported

    exported = load_exported(path)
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


def export_best(run_dir: Path, dest: Path = PACKAGE_POLICY_DIR, lesson: int | None = None) -> Path:
    """Publish the best policy of a run (default: of its latest lesson with one) with its metrics to ``dest``."""
    from xt28_policy.report import publish

    return publish(run_dir, dest, lesson)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="xt28-train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run-dir", type=Path, help="folder of the run (checkpoints, logs, metrics)")
    p.add_argument("--lessons", type=int, nargs="+", default=list(LESSONS), choices=list(LESSONS))
    p.add_argument("--steps-per-lesson", type=int, default=None,
                   help=f"budget per lesson [control steps] (default {RunConfig.steps_per_lesson}; "
                        "with --resume: changes the budget of the unfinished lessons)")
    p.add_argument("--n-envs", type=int, default=None,
                   help=f"parallel environments, one process each (default {PPOConfig.n_envs}, the paper's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its latest checkpoint")
    p.add_argument("--publish", type=Path, default=None,
                   help="after each evaluation copy the best policy + metrics here (e.g. xt28_policy/xt28_policy/"
                        "data/policy)")
    p.add_argument("--eval-every", type=int, default=RunConfig.eval_every_steps)
    p.add_argument("--eval-episodes", type=int, default=RunConfig.eval_episodes)
    p.add_argument("--checkpoint-every", type=int, default=RunConfig.checkpoint_every_steps)
    p.add_argument("--threads", type=int, default=None,
                   help=f"torch threads of the PPO update (default min({RunConfig.torch_threads}, cores); "
                        "1 is faster when other jobs share the cores)")
    p.add_argument("--n-steps", type=int, default=None, help="override the horizon per env (tests, benchmarks)")
    p.add_argument("--batch-size", type=int, default=None, help="override the minibatch size")
    p.add_argument("--n-epochs", type=int, default=None, help="override the epochs per update")
    p.add_argument("--update-dtype", choices=["float32", "bfloat16"], default=None,
                   help="precision of the height-map CNN in PPO updates (default float32; bfloat16: ~3x faster "
                        "updates on AVX-512 BF16 CPUs, see PPOConfig.update_dtype); may change on --resume")
    p.add_argument("--init", default="random", metavar="random|classical|FILE.pt",
                   help="start of the first lesson's network: random (the paper's), classical (a behaviour-cloning "
                        "warm start on the classical controller, see xt28_policy.imitation) or an exported policy "
                        "(e.g. the shipped xt28_policy/xt28_policy/data/policy/policy.pt, to continue from it); fixed "
                        "at the run's creation")
    p.add_argument("--init-steps", type=int, default=None,
                   help="control steps of classical demonstrations for --init classical "
                        "(default ImitationConfig.steps)")
    p.add_argument("--init-lessons", type=int, nargs="+", default=None, choices=list(LESSONS),
                   help="lessons whose training terrains the warm start's demonstrations come from (default: the "
                        "first lesson of the run)")
    p.add_argument("--init-log-std", type=float, default=None,
                   help="log sigma of the policy after the warm start (default ImitationConfig.log_std)")
    p.add_argument("--target-kl", type=float, default=None,
                   help="early stop of an update's epochs at 1.5 x this approximate KL (default: none, the paper's "
                        "silence = SB3's default); may change on --resume")
    p.add_argument("--learning-rates", type=float, nargs=4, default=None, metavar=("L1", "L2", "L3", "L4"),
                   help="Adam step size per lesson (default the paper's 2.5e-4 1e-4 1e-4 1e-5); may change on --resume")
    p.add_argument("--critic-warmup", type=int, default=None, metavar="STEPS",
                   help="control steps at the start of the first lesson in which only the critic learns "
                        "(default 0); may change on --resume")
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--export-best", type=Path, default=None, metavar="RUN_DIR",
                   help="only publish RUN_DIR's best policy (to --publish, default the package's data/policy)")
    a = p.parse_args(argv)
    if a.export_best is not None:
        out = export_best(a.export_best, a.publish or PACKAGE_POLICY_DIR)
        print(f"published {out} and its metrics from {a.export_best}")
        return 0
    if a.run_dir is None:
        p.error("--run-dir is required (or --export-best RUN_DIR)")
    overrides = {k: v for k, v in dict(n_steps=a.n_steps, batch_size=a.batch_size, n_epochs=a.n_epochs).items()
                 if v is not None}
    # PPOConfig fields that a resume may change too (train() takes them by the same names)
    changeable = {k: v for k, v in dict(update_dtype=a.update_dtype, target_kl=a.target_kl,
                                        learning_rates=tuple(a.learning_rates) if a.learning_rates else None,
                                        critic_warmup_steps=a.critic_warmup).items() if v is not None}
    if not a.resume:
        overrides.update(changeable)
    ppo = PPOConfig().replace(**overrides)
    run = RunConfig(steps_per_lesson=a.steps_per_lesson or RunConfig.steps_per_lesson,
                    eval_every_steps=a.eval_every, eval_episodes=a.eval_episodes,
                    checkpoint_every_steps=a.checkpoint_every, seed=a.seed,
                    torch_threads=a.threads or min(RunConfig.torch_threads, os.cpu_count() or 1))
    from xt28_policy.imitation import ImitationConfig

    init = None if a.init == "random" else a.init
    if init not in (None, "classical") and not Path(init).is_file():
        p.error(f"--init: '{init}' is neither random, classical nor an exported policy file (.pt)")
    warm = {k: v for k, v in dict(steps=a.init_steps, log_std=a.init_log_std,
                                  lessons=tuple(a.init_lessons) if a.init_lessons else None).items() if v is not None}
    imitation = ImitationConfig(**warm) if init else None
    train(a.run_dir, ppo, run, tuple(a.lessons), resume=a.resume, publish_dir=a.publish, init=init,
          imitation=imitation,
          progress_bar=not a.no_progress_bar, n_envs=a.n_envs,
          steps_per_lesson=a.steps_per_lesson if a.resume else None, torch_threads=a.threads if a.resume else None,
          **(changeable if a.resume else {}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
