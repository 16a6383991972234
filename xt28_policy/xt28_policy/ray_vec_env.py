"""Training environments in Ray actors: an SB3 ``VecEnv`` for one PPO learner fed from a cluster.

:class:`RayVecEnv` keeps ``n`` environments in Ray actors, ``envs_per_actor``
in each (one CPU per actor), and talks to them as ``SubprocVecEnv`` talks to its
processes: the same calls on every environment in the same order (step with
the auto-reset and ``terminal_observation``, reset with SB3's seeds and
options, ``get_attr``/``set_attr``/``env_method``), so a run through Ray takes
the same steps as one through subprocesses (tested) and everything around it
(curriculum, the run state and ``--resume``, export) is unchanged.

The steps are ordinary actor calls (one per actor and step, about 1 ms of Ray's
bookkeeping each: hence several environments per actor; the actors report no
task events, which only Ray's dashboard and state API read).  A Ray Compiled
Graph (``compiled=True``: one ``step`` per actor, compiled once into shared-memory
channels) saves Ray's per-call bookkeeping, but its readers busy-poll: each idle
actor and the driver while it waits hold a core at 100 % (measured: two idle
actors 0.94 core each; embedded on 2 cores the 4 envs stepped at 374 env steps/s
compiled against 462-476 with ordinary calls, ``benchmarks/bench_ray.py``).  So
it pays only where every actor and the learner own a core; where a graph cannot be
compiled (Ray Client ``ray://`` connections) the steps are ordinary calls
anyway.  The other calls (reset, attributes, methods) are always ordinary ones.

An actor that dies ends the run with an error (``ParallelError``); the run's
state of the last checkpoint is on disk and ``--resume`` continues from it.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices
from stable_baselines3.common.vec_env.patch_gym import _patch_env

from xt28_policy.parallel import ParallelError, connect


class _EnvHost:
    """A Ray actor's environments; each method acts on the environments it is given the local indices of."""

    def __init__(self, env_fns: list[Callable[[], gym.Env]]):
        self.envs = [_patch_env(fn()) for fn in env_fns]

    def spaces(self):
        return self.envs[0].observation_space, self.envs[0].action_space

    def node(self) -> str:
        """The Ray node this actor runs on."""
        import ray

        return ray.get_runtime_context().get_node_id()

    def step(self, actions: np.ndarray) -> bytes:
        """Step each environment (auto-reset as SB3's); the results pickled: a compiled graph's channel buffers
        are reused by its next execution, so no array may stay a view of one (the actions are copied for the
        same reason: wrappers keep them)."""
        out = []
        for env, action in zip(self.envs, np.array(actions, copy=True), strict=True):
            obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            reset_info: dict = {}
            if done:
                info["terminal_observation"] = obs
                obs, reset_info = env.reset()
            out.append((obs, reward, done, info, reset_info))
        return pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)

    def reset(self, seeds: list, options: list) -> list[tuple]:
        out = []
        for env, seed, opts in zip(self.envs, seeds, options, strict=True):
            out.append(env.reset(seed=seed, **({"options": opts} if opts else {})))
        return out

    def get_attr(self, name: str, local: list[int]) -> list:
        return [self.envs[i].get_wrapper_attr(name) for i in local]

    def has_attr(self, name: str, local: list[int]) -> list[bool]:
        found = []
        for i in local:
            try:
                self.envs[i].get_wrapper_attr(name)
                found.append(True)
            except AttributeError:
                found.append(False)
        return found

    def set_attr(self, name: str, value: Any, local: list[int]) -> None:
        for i in local:
            setattr(self.envs[i], name, value)

    def env_method(self, name: str, args: tuple, kwargs: dict, local: list[int]) -> list:
        return [self.envs[i].get_wrapper_attr(name)(*args, **kwargs) for i in local]

    def is_wrapped(self, wrapper_class: type, local: list[int]) -> list[bool]:
        from stable_baselines3.common.env_util import is_wrapped

        return [is_wrapped(self.envs[i], wrapper_class) for i in local]

    def close(self) -> None:
        for env in self.envs:
            env.close()


def default_envs_per_actor(n_envs: int, cpus: int) -> int:
    """The default grouping: ``n_envs`` spread evenly over ``cpus`` CPUs, an actor per CPU."""
    return -(-n_envs // max(1, cpus))


class RayVecEnv(VecEnv):
    """``len(env_fns)`` environments in Ray actors of ``envs_per_actor`` each; see the module docstring.

    Args:
        env_fns: one factory per environment (pickled to the actors with cloudpickle).
        address: "" (Ray embedded on this machine) or a cluster address (:func:`xt28_policy.parallel.connect`).
        envs_per_actor: environments stepped in turn by one actor (fewer, larger messages); None: as many as
            spread the environments evenly over the cluster's CPUs (an actor per CPU, so that a cluster can place
            every actor; the rates of each grouping: ``benchmarks/bench_ray.py``).
        compiled: step through a Ray Compiled Graph (module docstring: its readers busy-poll); False (the
            default): ordinary actor calls.
    """

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], address: str = "", envs_per_actor: int | None = None,
                 compiled: bool = False):
        if not (envs_per_actor is None or isinstance(envs_per_actor, int) and envs_per_actor >= 1):
            raise ParallelError(f"envs_per_actor must be None (automatic) or an int >= 1, got {envs_per_actor!r}")
        n = len(env_fns)
        # embedded: as many logical CPUs as actors (an explicit envs_per_actor may oversubscribe the cores)
        connect(address, os.cpu_count() if envs_per_actor is None else max(1, -(-n // envs_per_actor)))
        import ray

        if envs_per_actor is None:
            envs_per_actor = default_envs_per_actor(n, int(ray.cluster_resources().get("CPU", 1)))
        self.envs_per_actor = envs_per_actor

        self._ray = ray
        host = ray.remote(num_cpus=1, max_restarts=0, enable_task_events=False)(_EnvHost)
        #: per actor: the global indices of its environments
        self._slots = [list(range(i, min(i + envs_per_actor, n))) for i in range(0, n, envs_per_actor)]
        self._actors = [host.remote([env_fns[i] for i in slot]) for slot in self._slots]
        self._where = {i: (a, k) for a, slot in enumerate(self._slots) for k, i in enumerate(slot)}
        observation_space, action_space = self._get(self._actors[0].spaces.remote())
        super().__init__(n, observation_space, action_space)
        self._pending = None
        self.closed = False
        #: the compiled graph of one step of every actor, or None (ordinary calls)
        self._graph = self._compile_step() if compiled else None

    def _compile_step(self):
        from ray.dag import InputNode, MultiOutputNode

        try:
            with InputNode() as actions:
                graph = MultiOutputNode([actor.step.bind(actions[k]) for k, actor in enumerate(self._actors)])
            return graph.experimental_compile()
        except Exception as e:  # e.g. a Ray Client connection: ordinary calls do the same, slower
            print(f"[ray] the training envs' steps are ordinary Ray calls (no compiled graph here: "
                  f"{' '.join(str(e).split())[:160]})", flush=True)
            return None

    @property
    def compiled(self) -> bool:
        """Whether the steps go through a compiled graph."""
        return self._graph is not None

    # ---------------------------------------------------------------- Ray calls
    def _get(self, refs):
        """``ray.get(refs)`` (or ``refs()``, a callable that gets them), an actor's death as ``ParallelError``."""
        died = (self._ray.exceptions.RayActorError, self._ray.exceptions.RayChannelError)
        try:
            return refs() if callable(refs) else self._ray.get(refs)
        except died as e:
            raise ParallelError(f"a training env's Ray actor died: {' '.join(str(e).split())[:300]}") from e

    def _by_actor(self, indices: VecEnvIndices) -> list[tuple[int, list[int], list[int]]]:
        """(actor, its local indices, the global ones) for the requested environments, in index order."""
        groups: dict[int, tuple[list[int], list[int]]] = {}
        for i in self._get_indices(indices):
            a, k = self._where[i]
            local, glob = groups.setdefault(a, ([], []))
            local.append(k)
            glob.append(i)
        return [(a, local, glob) for a, (local, glob) in groups.items()]

    def _gather(self, indices: VecEnvIndices, call: Callable[[Any, list[int]], Any]) -> list:
        groups = self._by_actor(indices)
        parts = self._get([call(self._actors[a], local) for a, local, _ in groups])
        found = {}
        for (_, _, glob), values in zip(groups, parts, strict=True):
            found.update(zip(glob, values, strict=True))
        return [found[i] for i in self._get_indices(indices)]

    def nodes(self) -> list[str]:
        """The Ray node of each actor."""
        return self._get([actor.node.remote() for actor in self._actors])

    # ---------------------------------------------------------------- VecEnv
    def step_async(self, actions: np.ndarray) -> None:
        chunks = [actions[slot[0]:slot[-1] + 1] for slot in self._slots]
        if self._graph is not None:
            self._pending = self._get(lambda: self._graph.execute(*chunks))
        else:
            self._pending = [actor.step.remote(chunk) for actor, chunk in zip(self._actors, chunks, strict=True)]

    def step_wait(self):
        if self._graph is not None:  # no time limit (an auto-reset may build a terrain); a death still ends it
            parts = self._get(lambda: [ref.get(timeout=-1) for ref in self._pending])
        else:
            parts = self._get(self._pending)
        results = [r for part in parts for r in pickle.loads(part)]
        self._pending = None
        obs, rews, dones, infos, self.reset_infos = zip(*results, strict=True)
        return np.stack(obs), np.stack(rews), np.stack(dones), infos

    def reset(self):
        parts = self._get([actor.reset.remote([self._seeds[i] for i in slot], [self._options[i] for i in slot])
                           for actor, slot in zip(self._actors, self._slots, strict=True)])
        obs, self.reset_infos = zip(*[r for part in parts for r in part], strict=True)
        self._reset_seeds()
        self._reset_options()
        return np.stack(obs)

    def close(self) -> None:
        if self.closed:
            return
        try:
            if self._graph is not None:
                graph, self._graph = self._graph, None
                graph.teardown()
            self._get([actor.close.remote() for actor in self._actors])
        except ParallelError:
            pass  # an actor is dead already: the others are killed below
        finally:
            for actor in self._actors:
                self._ray.kill(actor)
            self.closed = True

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._gather(indices, lambda actor, local: actor.get_attr.remote(attr_name, local))

    def has_attr(self, attr_name: str) -> bool:
        return all(self._gather(None, lambda actor, local: actor.has_attr.remote(attr_name, local)))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._get([self._actors[a].set_attr.remote(attr_name, value, local) for a, local, _ in self._by_actor(indices)])

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._gather(indices, lambda actor, local: actor.env_method.remote(method_name, method_args,
                                                                                   method_kwargs, local))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._gather(indices, lambda actor, local: actor.is_wrapped.remote(wrapper_class, local))
