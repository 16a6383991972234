"""The training callback: evaluation every N steps, best policy per lesson, checkpoints, metrics, publishing.

It acts at the start of each rollout (just after a PPO update), so each
checkpoint and evaluation sees a freshly updated policy, and at the end of the lesson.
A session may end early there too (:class:`~xt28_policy.stop.StopRequest`: a wall time, a step,
SIGINT or SIGTERM), with the run's state saved, so that ``--resume`` continues it exactly.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from xt28_policy import curriculum, run_state
from xt28_policy.actor import CLASSICAL
from xt28_policy.classical import config_dict
from xt28_policy.config import PPOConfig, RunConfig
from xt28_policy.cpu_time import TreeCpuMeter
from xt28_policy.envs import actor_wrappers, eval_terrain_seed, make_env
from xt28_policy.evaluate import LessonResult, network_episodes, run_episodes
from xt28_policy.export import NETWORK_KEYS, actor_state_dict, save_exported
from xt28_policy.report import append_metrics, plot_learning_curve, publish
from xt28_policy.stop import StopRequest


class CurriculumCallback(BaseCallback):
    """Evaluate, checkpoint and keep the best policy of one lesson of a run.

    Args:
        run_dir: the run directory (layout in :mod:`xt28_policy.curriculum`).
        state: the curriculum state at the start of this session's lesson.
        ppo, run: the configs (written into exports).
        n_envs: training environments.
        venv: the training envs (their episodes in progress are part of each checkpoint).
        info: the run's ``run.json`` content (part of each checkpoint).
        best_policy: the lesson's best policy so far (``{"lesson", "state_dict"}``), None if there is none yet.
        publish_dir: folder the best policy and metrics are copied to after each evaluation (None: not copied).
        init: the run's warm-start record (``init.json``), written into every export; None for a random start.
        evaluate_first: evaluate before the first update (a warm-started network is a candidate best policy).
        stop: when to end this session early (None: at the lesson's end only).
        eval_workers: processes the evaluation's episodes are split over (1: in this process; the same episodes
            either way, :func:`xt28_policy.evaluate.network_episodes`).
    """

    def __init__(self, run_dir: Path, state: curriculum.CurriculumState, ppo: PPOConfig, run: RunConfig, n_envs: int,
                 venv, info: dict, best_policy: dict | None = None, publish_dir: Path | None = None,
                 init: dict | None = None, evaluate_first: bool = False, stop: StopRequest | None = None,
                 eval_workers: int = 1):
        super().__init__()
        self.eval_workers = eval_workers
        self.init, self.evaluate_first = init, evaluate_first
        self.run_dir, self.state, self.ppo, self.run, self.n_envs = Path(run_dir), state, ppo, run, n_envs
        self.venv, self.info, self.best_policy = venv, info, best_policy
        #: the controller a residual run corrects, as its run.json records it (None: a plain run)
        self.controller_config = curriculum.run_controller(info, run_dir)
        self.publish_dir = publish_dir
        self.stop = stop or StopRequest()
        self.stopped: str | None = None  # why the session ended early
        self.lesson = state.lesson
        self.dir = curriculum.lesson_dir(self.run_dir, self.lesson)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._eval_env = None
        self._session_t0 = time.monotonic()
        self._wall0 = state.train_wall_s
        self._cpu_meter = TreeCpuMeter()
        self._session_cpu0, self._cpu0 = self._cpu_meter.read(), state.train_cpu_s
        self._last_ckpt = -1

    # ----------------------------------------------------------- bookkeeping
    def wall_s(self) -> float:
        """Training wall time of all sessions of this run so far [s]."""
        return self._wall0 + time.monotonic() - self._session_t0

    def cpu_s(self) -> float:
        """CPU time of all sessions of this run so far, from step ``state.cpu_from_timesteps`` [s]."""
        return self._cpu0 + self._cpu_meter.read() - self._session_cpu0

    def _save_state(self) -> None:
        self.state = self.state.with_(train_wall_s=self.wall_s(), train_cpu_s=self.cpu_s())
        curriculum.save_state(self.run_dir, self.state)

    def _on_training_start(self) -> None:
        self._t_start = self.model.num_timesteps
        if self.state.cpu_from_timesteps is None:  # (a run from before CPU time was counted: from now on)
            self.state = self.state.with_(cpu_from_timesteps=self.model.num_timesteps)
            print(f"[train] the state of {self.run_dir} holds no CPU time (a run from before it was counted): its "
                  f"CPU time counts from step {self.model.num_timesteps}", flush=True)
        self._last_ckpt = self.model.num_timesteps
        if self.evaluate_first:
            self.evaluate()

    def _on_step(self) -> bool:
        return self.stopped is None  # False ends learn() (the step just taken is not saved: the checkpoint was)

    def _on_rollout_start(self) -> None:
        t = self.model.num_timesteps
        evaluated = t - self.state.last_eval_timesteps >= self.run.eval_every_steps
        if evaluated:
            self.evaluate()
        stop = self.stop.reason(t)
        if evaluated or stop or t - self._last_ckpt >= self.run.checkpoint_every_steps:
            self.checkpoint()
        if stop:
            self.stopped = stop
            print(f"[train] {stop}: session ends at step {t}, state saved in {run_state.path(self.run_dir)}; "
                  f"continue with xt28-train --run-dir {self.run_dir} --resume", flush=True)

    def _on_training_end(self) -> None:
        if self.stopped is None and self.model.num_timesteps > self.state.last_eval_timesteps:
            self.evaluate()
        if self._eval_env is not None:
            self._eval_env.close()
            self._eval_env = None

    def checkpoint(self) -> Path:
        """Save the run's whole state (:mod:`xt28_policy.run_state`) and ``state.json``; replaces the last one."""
        self._last_ckpt = self.model.num_timesteps
        self._save_state()
        payload = run_state.capture(
            self.model, self.venv, curriculum.state_dict(self.state), self.info, self.best_policy
        )
        return run_state.save(self.run_dir, payload)

    # ------------------------------------------------------------ evaluation
    def _actor(self, obs: np.ndarray) -> np.ndarray:
        return self.model.predict(obs, deterministic=True)[0]

    def evaluate(self) -> LessonResult:
        """20 deterministic episodes on the lesson's held-out terrain; keeps the best policy; appends metrics.csv."""
        t0 = time.monotonic()
        ts = eval_terrain_seed(self.lesson, self.run.eval_terrain_seed_base)
        seeds, max_steps = list(range(self.run.eval_episodes)), self.run.eval_max_steps or None
        if self.eval_workers > 1:
            episodes = network_episodes({k: getattr(self.ppo, k) for k in NETWORK_KEYS},
                                        actor_state_dict(self.model.policy.state_dict()), self.lesson, ts, seeds,
                                        self.eval_workers, max_steps, self._actor_metadata())
        else:
            if self._eval_env is None:
                self._eval_env = actor_wrappers(make_env(self.lesson, ts, eval_patch=True, max_steps=max_steps),
                                                self.run.residual, self.run.residual_channels, self.run.residual_on,
                                                self.controller_config, self.run.wheel_actions)
            episodes = run_episodes(self._actor, self._eval_env, seeds)
        result = LessonResult(self.lesson, ts, tuple(episodes))
        t = self.model.num_timesteps
        summary = result.summary()
        summary.update(timesteps=t, lesson_timesteps=t - self.state.lesson_start_timesteps)
        prev = self.state.best.get(str(self.lesson))
        is_best = prev is None or curriculum.score(summary) > curriculum.score(prev)
        if is_best:
            self._save_best(summary)
        self.state = self.state.with_(last_eval_timesteps=t)
        self._save_state()
        buf = list(self.model.ep_info_buffer)
        train_nr = [e["normalised_return"] for e in buf if "normalised_return" in e]
        elapsed = max(time.monotonic() - self._session_t0, 1e-9)
        rate = (t - self._t_start) / elapsed
        row = dict(lesson=self.lesson, timesteps=t, lesson_timesteps=summary["lesson_timesteps"],
                   train_wall_s=f"{self.wall_s():.1f}", train_cpu_s=f"{self.cpu_s():.1f}", steps_per_s=f"{rate:.1f}",
                   success_rate=f"{result.success_rate:.4f}", normalised_return_mean=f"{result.return_mean:.4f}",
                   normalised_return_std=f"{result.return_std:.4f}", mean_steps=f"{summary['mean_steps']:.1f}",
                   reasons=";".join(f"{k}:{v}" for k, v in result.reasons.items()),
                   train_success_rate=_mean(self.model.ep_success_buffer),
                   train_normalised_return_mean=_mean(train_nr),
                   train_episode_return_mean=_mean([e["r"] for e in buf]), is_best=int(is_best))
        append_metrics(self.run_dir / "metrics.csv", row)
        plot_learning_curve(self.run_dir / "metrics.csv", self.run_dir / "learning_curve.png")
        for key in ("success_rate", "normalised_return_mean", "normalised_return_std", "mean_steps"):
            self.logger.record(f"eval/{key}", float(summary[key]))
        if self.publish_dir is not None:
            publish(self.run_dir, self.publish_dir)
        left = self.state.lesson_end_timesteps - t
        eta = f"{left / rate / 3600:.2f} h" if rate > 0 else "?"
        misses = f", misses at their closest {result.misses_text()}" if result.misses["n"] else ""
        print(f"[eval] lesson {self.lesson} step {t}: success {100 * result.success_rate:.0f} %, "
              f"return {result.return_mean:.3f} ± {result.return_std:.3f}, ends {result.reasons}{misses}"
              f"{' (new best)' if is_best else ''}; {rate:.0f} steps/s, lesson ETA {eta}, "
              f"eval took {time.monotonic() - t0:.1f} s", flush=True)
        return result

    def _actor_metadata(self) -> dict:
        """What an export of this run's network says of what its action passes through: the controller it corrects
        (a plain run: residual None) and, with speed commands, ``"wheel_actions": "speed"`` (absent: torques)."""
        speed = {"wheel_actions": "speed"} if self.run.wheel_actions == "speed" else {}
        if not self.run.residual:
            return {"residual": None, **speed}
        return {"residual": CLASSICAL, "residual_channels": list(self.run.residual_channels),
                "residual_on": self.run.residual_on, "classical_config": config_dict(self.controller_config)}

    def _save_best(self, summary: dict) -> None:
        t = summary["timesteps"]
        self.best_policy = dict(lesson=self.lesson, state_dict=run_state.policy_copy(self.model))
        network = {k: getattr(self.ppo, k) for k in NETWORK_KEYS}
        short = {k: v for k, v in summary.items() if k != "episodes"}
        save_exported(self.dir / "best_policy.pt", self.model.policy.state_dict(), network, dict(
            lesson=self.lesson, num_timesteps=t, train_wall_s=round(self.wall_s(), 1),
            train_cpu_s=round(self.cpu_s(), 1), cpu_from_timesteps=self.state.cpu_from_timesteps, n_envs=self.n_envs,
            cores=os.cpu_count(), hyperparameters=self.ppo.to_dict(), run=self.run.to_dict(), evaluation=short,
            **self._actor_metadata(),
            init=_init_summary(self.init)))
        (self.dir / "best.json").write_text(json.dumps(summary, indent=1) + "\n")
        best = dict(self.state.best)
        best[str(self.lesson)] = {k: short[k] for k in ("timesteps", "success_rate", "normalised_return_mean")}
        self.state = self.state.with_(best=best)


def _init_summary(init: dict | None) -> dict:
    """What an export says about where its first network came from."""
    if init is None:
        return dict(kind="random")
    keys = ("teacher", "steps", "episodes", "teacher_success_rate", "teacher_return", "action_mse", "wall_s",
            "exported", "exported_lesson", "exported_timesteps")
    return dict(kind=init.get("kind", "behaviour_cloning"), **{k: init[k] for k in keys if k in init})


def _mean(values) -> str:
    values = list(values)
    return f"{float(np.mean(values)):.4f}" if values and not math.isnan(float(np.mean(values))) else ""


class CriticWarmupCallback(BaseCallback):
    """Freeze the shared CNN and the actor (mean and log sigma) until ``until_timesteps``: only the critic learns.

    The value clip is off meanwhile (why: ``docs/design_notes.md``, "PPO").
    """

    def __init__(self, until_timesteps: int):
        super().__init__()
        self.until = until_timesteps
        self.frozen = False
        self._clip_range_vf = None

    def _actor_parameters(self):
        policy = self.model.policy
        for module in (policy.features_extractor, policy.mlp_extractor.policy_net, policy.action_net):
            yield from module.parameters()
        yield policy.log_std

    def _set(self, frozen: bool) -> None:
        for p in self._actor_parameters():
            p.requires_grad_(not frozen)
        if frozen and not self.frozen:
            self._clip_range_vf, self.model.clip_range_vf = self.model.clip_range_vf, None
        elif not frozen and self.frozen:
            self.model.clip_range_vf = self._clip_range_vf
        if frozen != self.frozen:
            print(f"[train] critic warm-up {'on: actor and CNN frozen' if frozen else 'over: all parameters learn'} "
                  f"at step {self.model.num_timesteps}", flush=True)
        self.frozen = frozen

    def _on_rollout_end(self) -> None:  # just before the update
        self._set(self.model.num_timesteps < self.until)

    def _on_training_end(self) -> None:
        self._set(False)

    def _on_step(self) -> bool:
        return True


class ObservationScalerCallback(BaseCallback):
    """With ``PPOConfig.normalise_observations``: the network's :class:`~xt28_policy.networks.ObservationScaler`
    takes in each rollout's proprioceptive observations after the update on that rollout, at the next rollout's
    start (before the evaluation and checkpoint there: put first in the callbacks) or at the lesson's end, so
    that a rollout and its update see one scaling and a saved state holds nothing pending."""

    def __init__(self):
        super().__init__()
        self._pending = None

    def _on_rollout_end(self) -> None:  # (before the update: the buffer holds the rollout's raw observations)
        from xt28_msgs_py.observation import N_PROPRIOCEPTIVE

        obs = self.model.rollout_buffer.observations
        self._pending = np.array(obs.reshape(-1, obs.shape[-1])[:, :N_PROPRIOCEPTIVE], dtype=np.float64)

    def _take_in(self) -> None:
        if self._pending is not None:
            self.model.policy.features_extractor.net.scaler.update(self._pending)
            self._pending = None

    def _on_rollout_start(self) -> None:
        self._take_in()

    def _on_training_end(self) -> None:
        self._take_in()

    def _on_step(self) -> bool:
        return True


class TorchThreadsCallback(BaseCallback):
    """One torch thread while collecting rollouts, ``update_threads`` for the PPO update.

    During rollouts the env processes need the cores and the policy sees a batch of
    ``n_envs`` observations: torch's thread pool then costs more than it gains
    (``docs/design_notes.md``, "PPO").
    """

    def __init__(self, update_threads: int):
        super().__init__()
        self.update_threads = update_threads

    def _on_rollout_start(self) -> None:
        import torch

        torch.set_num_threads(1)

    def _on_rollout_end(self) -> None:
        import torch

        torch.set_num_threads(self.update_threads)

    def _on_step(self) -> bool:
        return True


class TargetToleranceCallback(BaseCallback):
    """The training envs' target criterion, set at every rollout's start from the run's curriculum on it
    (:meth:`xt28_policy.config.RunConfig.target_tolerance`, counted from the lesson's first step), so that a
    resumed run sets the one an uninterrupted run has there.  The evaluation's envs keep the paper's."""

    def __init__(self, run: RunConfig, lesson_start_timesteps: int):
        super().__init__()
        self.run, self.lesson_start = run, lesson_start_timesteps
        self.tolerance: tuple[float, float] | None = None  # the one the envs have (None: not set yet)

    def _on_rollout_start(self) -> None:
        tolerance = self.run.target_tolerance(self.model.num_timesteps - self.lesson_start)
        if tolerance != self.tolerance:
            self.training_env.env_method("set_target_tolerance", *tolerance)
            self.tolerance = tolerance

    def _on_step(self) -> bool:
        return True
