"""Training and evaluation environments: one terrain per training env, the evaluation terrain kept apart.

Training env ``i`` of a lesson has ``terrain_seed = i`` (the paper's 10 different
terrains); the evaluation env of lesson ``L`` has ``terrain_seed = base + L``
(base 10 000) and, in lesson 4, one of the shipped *evaluation* scan patches
instead of a training one.
"""

from __future__ import annotations

import copy
import multiprocessing
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from xt28_policy.errors import PolicyConfigError, require
from xt28_policy.parallel import DEFAULT_RAY_TRANSPORT, forkserver, ignore_interrupts

#: at most this many training terrains, so that their seeds stay below the evaluation seeds
MAX_TRAIN_ENVS = 1000


def make_env(lesson: int, terrain_seed: int, eval_patch: bool = False, randomise: bool = False,
             max_steps: int | None = None, reward=None) -> gym.Env:
    """One ``Xt28Env`` of a lesson on the terrain of ``terrain_seed`` (lesson 4 + eval_patch: an eval scan).

    ``randomise``: friction and bunk load drawn anew every episode (``xt28_sim.env.DomainRandomisation``'s
    default ranges, mu 0.4-1.1, 0-10 t); else the paper's mu 0.7, unloaded.  ``max_steps``: the episodes'
    limit (None: the lesson's).  ``reward``: its ``xt28_sim.reward.RewardConfig`` (None: the paper's).
    """
    from xt28_sim.env import DomainRandomisation, Xt28Env
    from xt28_sim.reward import PAPER

    reward = PAPER if reward is None else reward

    if lesson == 4 and eval_patch:
        from pathlib import Path

        from xt28_sim.scan.shipped import load_shipped, manifest

        names = [Path(e["file"]).stem for e in manifest()["eval"]]
        name = names[int(np.random.default_rng(terrain_seed).integers(len(names)))]
        return Xt28Env(lesson=lesson, terrain=load_shipped(name), max_steps=max_steps, reward=reward)
    return Xt28Env(lesson=lesson, terrain_seed=terrain_seed, randomise=DomainRandomisation() if randomise else None,
                   max_steps=max_steps, reward=reward)


class EpisodeReplay(gym.Wrapper):
    """Remembers how the episode in progress began and the actions since, so that it can be rebuilt exactly.

    ``Xt28Env`` is deterministic given how an episode begins (the reset's seed, or the state of its
    random generator when reset without one) and the actions that follow, whatever episodes came before
    (tested bit for bit).  :meth:`snapshot` is that record (small: one action per control step of the
    current episode); :meth:`restore` in a fresh env replays it and returns the observation the
    interrupted env would have returned last.  A resumed training run uses it to continue the episodes
    that were in progress at its checkpoint (:mod:`xt28_policy.run_state`).
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._start: dict | None = None
        self._actions: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        rng = None if seed is not None else copy.deepcopy(self.env.unwrapped.np_random.bit_generator.state)
        self._start = dict(seed=seed, rng=rng, options=copy.deepcopy(options))
        self._actions = []
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self._actions.append(np.array(action, dtype=np.float32, copy=True))
        return self.env.step(action)

    def snapshot(self) -> dict:
        """How the current episode began and its actions so far (plain types and one float32 array)."""
        require(self._start is not None, PolicyConfigError, "snapshot before the first reset: no episode to record")
        actions = np.stack(self._actions) if self._actions else np.zeros((0, *self.action_space.shape), np.float32)
        return dict(self._start, actions=actions)

    def restore(self, snapshot: dict) -> np.ndarray:
        """Rebuild a :meth:`snapshot`'s episode in this env; returns its latest observation.

        Raises:
            PolicyConfigError: the snapshot's episode ends before its last action (it came from another env).
        """
        if snapshot["seed"] is None:
            self.env.unwrapped.np_random.bit_generator.state = copy.deepcopy(snapshot["rng"])
        obs, _ = self.reset(seed=snapshot["seed"], options=copy.deepcopy(snapshot["options"]))  # (records it anew)
        actions = np.asarray(snapshot["actions"], dtype=np.float32)
        for k, action in enumerate(actions):
            obs, _, terminated, truncated, _ = self.step(action)
            require(not (terminated or truncated), PolicyConfigError,
                    f"episode snapshot does not fit this env: it ended at action {k + 1} of {len(actions)}")
        return obs


class ActionRatePenalty(gym.Wrapper):
    """Training reward minus ``weight`` x the mean squared change of the action from the step before.

    Our deviation, from the authors' sim-to-real follow-up (Wiberg et al. 2023): it discourages the
    bang-bang actions a Gaussian policy samples.  Only the reward PPO learns from changes; ``info`` keeps the
    paper's return (``normalised_return``) and gets ``action_rate_penalty``, the step's penalty.
    """

    def __init__(self, env: gym.Env, weight: float):
        super().__init__(env)
        require(np.isfinite(weight) and weight >= 0, PolicyConfigError,
                f"action_rate_penalty must be a finite weight >= 0, got {weight!r}")
        self.weight = float(weight)
        self._previous: np.ndarray | None = None

    def reset(self, **kwargs):
        self._previous = None
        return self.env.reset(**kwargs)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        penalty = 0.0 if self._previous is None else self.weight * float(np.mean((a - self._previous) ** 2))
        self._previous = a.copy()
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["action_rate_penalty"] = penalty
        return obs, reward - penalty, terminated, truncated, info


class ActionDelay(gym.Wrapper):
    """The env applies the action of ``steps`` control steps before (the actuators' latency of a real machine).

    Our deviation, from Wiberg et al. 2023 (1-2 steps).  After a reset the first ``steps`` applied actions
    hold the vehicle as the reset left it (``Xt28Env.hold_action``).
    """

    def __init__(self, env: gym.Env, steps: int):
        super().__init__(env)
        require(isinstance(steps, int) and 0 <= steps <= 12, PolicyConfigError,
                f"action_delay_steps must be an int in 0..12 (one second), got {steps!r}")
        self.steps = steps
        self._queue: list[np.ndarray] = []

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        self._queue = [self.env.unwrapped.hold_action().astype(np.float32)] * self.steps
        return out

    def step(self, action):
        self._queue.append(np.array(action, dtype=np.float32, copy=True))
        return self.env.step(self._queue.pop(0))


class _OnLatestObservation(gym.Wrapper):
    """A wrapper that sends the env :meth:`_act` of the latest observation and the policy's action (the composition
    that is part of the actor, as its export does it): deterministic, so :class:`EpisodeReplay` outside it replays
    an episode exactly."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._obs: np.ndarray | None = None

    def _act(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        require(self._obs is not None, PolicyConfigError, "step before the first reset")
        obs, reward, terminated, truncated, info = self.env.step(self._act(self._obs, action))
        self._obs = obs
        return obs, reward, terminated, truncated, info


class ResidualOnClassical(_OnLatestObservation):
    """The env applies the classical controller's action for the latest observation plus the policy's, clipped
    to [-1, 1]: the policy learns a correction of the controller (residual RL; our deviation, the
    paper's policy acts alone), on the action groups ``channels`` (``xt28_policy.classical.RESIDUAL_CHANNELS``;
    on the others the controller's action alone).  ``config``: the controller's
    :class:`~xt28_policy.classical.ClassicalConfig` (None: today's defaults; a training run passes the one it
    recorded at its creation, ``run.json`` "classical_config").
    """

    def __init__(self, env: gym.Env, channels: tuple[str, ...] | None = None, on: str = "actions", config=None):
        super().__init__(env)
        from xt28_policy.classical import (
            RESIDUAL_CHANNELS,
            ClassicalConfig,
            ClassicalController,
            require_target,
            residual_mask,
        )

        self.controller = ClassicalController(config or ClassicalConfig())
        self.channels = tuple(RESIDUAL_CHANNELS if channels is None else channels)
        self.on = on
        residual_mask(self.channels)  # (a bad selection fails here, not at the first step)
        require_target(on)

    def _act(self, obs, action):
        return self.controller.corrected(obs, action, self.channels, self.on)


class WheelSpeedCommands(_OnLatestObservation):
    """The policy's wheel actions are speed commands, turned into torque actions for the latest observation by
    :func:`xt28_policy.wheel_speed.torque_actions` (our deviation, ``RunConfig.wheel_actions`` "speed"; the
    paper's are torques)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        from xt28_policy.wheel_speed import torque_actions

        self._law = torque_actions  # (imported once, not at every step)

    def _act(self, obs, action):
        return self._law(obs, action)


def actor_wrappers(env: gym.Env, residual: bool = False, residual_channels: tuple[str, ...] | None = None,
                   residual_on: str = "actions", classical_config=None, wheel_actions: str = "torque") -> gym.Env:
    """``env`` wrapped in what a run's policy acts through (``RunConfig``'s residual and wheel actions), as its
    export does it: the training envs (outside their delay and penalty) and the in-process evaluation."""
    if residual:
        env = ResidualOnClassical(env, residual_channels, residual_on, classical_config)
    if wheel_actions == "speed":
        env = WheelSpeedCommands(env)
    return env


def _env_fn(lesson: int, terrain_seed: int, randomise: bool, action_rate_penalty: float = 0.0,
            action_delay_steps: int = 0, residual: bool = False,
            residual_channels: tuple[str, ...] | None = None, residual_on: str = "actions",
            classical_config=None, reward=None, wheel_actions: str = "torque") -> Callable[[], gym.Env]:
    def _make() -> gym.Env:
        if multiprocessing.parent_process() is not None:
            # an env process: Ctrl-C reaches the whole process group, but only the trainer decides when to stop
            # (at a rollout boundary, state saved); the env processes end when it closes them
            ignore_interrupts()
        env = make_env(lesson, terrain_seed, randomise=randomise, reward=reward)
        if action_delay_steps:
            env = ActionDelay(env, action_delay_steps)
        if action_rate_penalty:
            env = ActionRatePenalty(env, action_rate_penalty)
        # (outside the delay and the penalty: they act on what the vehicle is sent)
        env = actor_wrappers(env, residual, residual_channels, residual_on, classical_config, wheel_actions)
        return EpisodeReplay(env)  # outermost: it records the actions the policy sent

    return _make


def make_vec_env(lesson: int, n_envs: int, seed: int = 0, subprocess: bool = True, randomise: bool = False,
                 action_rate_penalty: float = 0.0, action_delay_steps: int = 0, ray: str | None = None,
                 envs_per_actor: int | None = None, ray_transport: str = DEFAULT_RAY_TRANSPORT,
                 residual: bool = False,
                 residual_channels: tuple[str, ...] | None = None, residual_on: str = "actions",
                 classical_config=None, reward=None, wheel_actions: str = "torque"):
    """``n_envs`` training envs (terrain seeds 0..n_envs-1) in a ``VecMonitor``; one process each if subprocess,
    or in Ray actors of ``envs_per_actor`` each with ``ray`` ("": embedded, else a cluster address), the driver
    talking to them by ``ray_transport`` (:class:`~xt28_policy.ray_vec_env.RayVecEnv`: "socket", "calls" or
    "compiled").

    ``randomise``: domain randomisation in every env (see :func:`make_env`); ``action_rate_penalty``,
    ``action_delay_steps``: :class:`ActionRatePenalty`, :class:`ActionDelay` (0: off, the paper's);
    ``residual``: :class:`ResidualOnClassical` on ``residual_channels`` (None: all), correcting ``residual_on``
    of the controller configured by ``classical_config`` (None: today's defaults) (off: the paper's);
    ``wheel_actions``: "speed" wraps each in :class:`WheelSpeedCommands` ("torque": the paper's);
    ``reward``: the envs' ``xt28_sim.reward.RewardConfig`` (None: the paper's).

    Episode seeds: SB3 seeds env ``i`` with ``seed + i`` at the first reset.  Each env is wrapped in
    :class:`EpisodeReplay` (``venv.env_method("snapshot")`` / ``"restore"``).
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    require(isinstance(n_envs, int) and 0 < n_envs <= MAX_TRAIN_ENVS, PolicyConfigError,
            f"n_envs must be an int in 1..{MAX_TRAIN_ENVS}, got {n_envs!r}")
    fns = [_env_fn(lesson, i, randomise, action_rate_penalty, action_delay_steps, residual, residual_channels,
                   residual_on, classical_config, reward, wheel_actions) for i in range(n_envs)]
    if ray is not None:
        from xt28_policy.ray_vec_env import RayVecEnv

        venv = RayVecEnv(fns, ray, envs_per_actor, transport=ray_transport)
    elif subprocess and n_envs > 1:
        forkserver()  # (its server preloads what the envs' processes import)
        venv = SubprocVecEnv(fns, start_method="forkserver")
    else:
        venv = DummyVecEnv(fns)
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=("normalised_return", "reason"))


def eval_terrain_seed(lesson: int, base: int = 10_000) -> int:
    """The terrain seed of a lesson's evaluation terrain (never one of the training seeds)."""
    require(base >= MAX_TRAIN_ENVS, PolicyConfigError,
            f"eval terrain seed base must be >= {MAX_TRAIN_ENVS} (training seeds), got {base}")
    return base + lesson
