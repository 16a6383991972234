"""Training and evaluation environments: one terrain per training env, the evaluation terrain kept apart.

Training env ``i`` of a lesson has ``terrain_seed = i`` (the paper's 10 different
terrains); the evaluation env of lesson ``L`` has ``terrain_seed = base + L``
(base 10 000) and, in lesson 4, one of the shipped *evaluation* scan patches
instead of a training one.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym

from xt28_policy.errors import PolicyConfigError, require

#: at most this many training terrains, so that their seeds stay below the evaluation seeds
MAX_TRAIN_ENVS = 1000


def make_env(lesson: int, terrain_seed: int, eval_patch: bool = False) -> gym.Env:
    """One ``Xt28Env`` of a lesson on the terrain of ``terrain_seed`` (lesson 4 + eval_patch: an eval scan)."""
    from xt28_sim.env import Xt28Env

    if lesson == 4 and eval_patch:
        from pathlib import Path

        import numpy as np

        from xt28_sim.scan.shipped import load_shipped, manifest

        names = [Path(e["file"]).stem for e in manifest()["eval"]]
        name = names[int(np.random.default_rng(terrain_seed).integers(len(names)))]
        return Xt28Env(lesson=lesson, terrain=load_shipped(name))
    return Xt28Env(lesson=lesson, terrain_seed=terrain_seed)


def _env_fn(lesson: int, terrain_seed: int) -> Callable[[], gym.Env]:
    def _make() -> gym.Env:
        return make_env(lesson, terrain_seed)

    return _make


def make_vec_env(lesson: int, n_envs: int, seed: int = 0, subprocess: bool = True):
    """``n_envs`` training envs (terrain seeds 0..n_envs-1) in a ``VecMonitor``; one process each if subprocess.

    Episode seeds: SB3 seeds env ``i`` with ``seed + i`` at the first reset.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    require(isinstance(n_envs, int) and 0 < n_envs <= MAX_TRAIN_ENVS, PolicyConfigError,
            f"n_envs must be an int in 1..{MAX_TRAIN_ENVS}, got {n_envs!r}")
    fns = [_env_fn(lesson, i) for i in range(n_envs)]
    venv = SubprocVecEnv(fns, start_method="forkserver") if subprocess and n_envs > 1 else DummyVecEnv(fns)
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=("normalised_return", "reason"))


def eval_terrain_seed(lesson: int, base: int = 10_000) -> int:
    """The terrain seed of a lesson's evaluation terrain (never one of the training seeds)."""
    require(base >= MAX_TRAIN_ENVS, PolicyConfigError,
            f"eval terrain seed base must be >= {MAX_TRAIN_ENVS} (training seeds), got {base}")
    return base + lesson
