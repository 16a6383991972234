"""Training environments in Ray actors: an SB3 ``VecEnv`` for one PPO learner fed from a cluster.

:class:`RayVecEnv` keeps ``n`` environments in Ray actors, ``envs_per_actor``
in each (one CPU per actor), and talks to them as ``SubprocVecEnv`` talks to its
processes: the same calls on every environment in the same order (step with
the auto-reset and ``terminal_observation``, reset with SB3's seeds and
options, ``get_attr``/``set_attr``/``env_method``), so a run through Ray takes
the same steps as one through subprocesses (tested) and everything around it
(curriculum, the run state and ``--resume``, export) is unchanged.

How the driver talks to the actors (``transport``):

- ``"socket"`` (the default): each actor opens a TCP port on its node and the
  driver connects to it once (a random token proves it is the driver); every
  call after that (steps, resets, attributes, methods) is one length-prefixed
  pickle each way on that connection, as ``SubprocVecEnv``'s pipes carry them.
  Both ends wait in a blocking ``recv`` (no core while idle).  Ray places the
  actors, starts them with the envs and kills them; a killed actor closes its
  connection.  Where the driver cannot reach an actor's node (a Ray Client
  ``ray://`` driver outside the cluster) every call falls back to ordinary
  calls, saying so.
- ``"calls"``: ordinary actor calls, one per actor and step, about 1 ms of
  Ray's bookkeeping each (hence several environments per actor; the actors
  report no task events, which only Ray's dashboard and state API read).
- ``"compiled"``: the steps through a Ray Compiled Graph (one ``step`` per
  actor, compiled once into shared-memory channels), which saves Ray's per-call
  bookkeeping, but whose readers busy-poll: each idle actor and the driver while
  it waits hold a core at 100 %, so it pays only where every actor and the
  learner own a core; where a graph cannot be compiled (Ray Client) the steps
  are ordinary calls.

The rates of each: ``benchmarks/bench_ray.py``.

An actor that dies ends the run with an error (``ParallelError``); the run's
state of the last checkpoint is on disk and ``--resume`` continues from it.
The actor's side (its envs, the connection it serves) is
:mod:`xt28_policy.ray_env_host`, which imports neither SB3 nor torch: an actor
starts ~1.5 CPU-s sooner and ~195 MB smaller than with the learner's imports.
"""

from __future__ import annotations

import os
import pickle
import secrets
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from xt28_policy.parallel import DEFAULT_RAY_TRANSPORT, RAY_TRANSPORTS, ParallelError, connect
from xt28_policy.ray_env_host import TOKEN_BYTES, Channel, EnvHost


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
        transport: how the driver talks to the actors (module docstring): "socket" (the default), "calls" or
            "compiled" (``parallel.RAY_TRANSPORTS``).  :attr:`transport` says which is in effect (a fallback says
            so).
    """

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], address: str = "", envs_per_actor: int | None = None,
                 transport: str = DEFAULT_RAY_TRANSPORT):
        if not (envs_per_actor is None or isinstance(envs_per_actor, int) and envs_per_actor >= 1):
            raise ParallelError(f"envs_per_actor must be None (automatic) or an int >= 1, got {envs_per_actor!r}")
        if transport not in RAY_TRANSPORTS:
            raise ParallelError(f"transport must be one of {', '.join(RAY_TRANSPORTS)}, got {transport!r}")
        n = len(env_fns)
        # embedded: as many logical CPUs as actors (an explicit envs_per_actor may oversubscribe the cores)
        connect(address, os.cpu_count() if envs_per_actor is None else max(1, -(-n // envs_per_actor)))
        import ray

        if envs_per_actor is None:
            envs_per_actor = default_envs_per_actor(n, int(ray.cluster_resources().get("CPU", 1)))
        self.envs_per_actor = envs_per_actor

        self._ray = ray
        host = ray.remote(num_cpus=1, max_restarts=0, enable_task_events=False)(EnvHost)
        #: per actor: the global indices of its environments
        self._slots = [list(range(i, min(i + envs_per_actor, n))) for i in range(0, n, envs_per_actor)]
        self._actors = [host.remote([env_fns[i] for i in slot]) for slot in self._slots]
        self._where = {i: (a, k) for a, slot in enumerate(self._slots) for k, i in enumerate(slot)}
        observation_space, action_space = self._get(self._actors[0].spaces.remote())
        super().__init__(n, observation_space, action_space)
        self._pending = None
        self.closed = False
        #: the compiled graph of one step of every actor, or None
        self._graph = self._compile_step() if transport == "compiled" else None
        #: one connection per actor, or None
        self._channels = self._open_channels() if transport == "socket" else None
        self._broken = False  # a call on the connections was cut off half way: they are out of step
        #: the transport in effect
        self.transport = "compiled" if self._graph is not None else ("socket" if self._channels else "calls")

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

    def _open_channels(self) -> list[Channel] | None:
        """A connection to every actor's port (module docstring), or None where one cannot be made."""
        token = secrets.token_bytes(TOKEN_BYTES)
        addresses = self._get([actor.listen.remote(token) for actor in self._actors])
        channels: list[Channel] = []
        try:
            for address in addresses:
                channels.append(Channel.connect(tuple(address), token))
        except OSError as e:  # (the actors that got no connection stop waiting after ACCEPT_WINDOW_S)
            for channel in channels:
                channel.close()
            print(f"[ray] the training envs' calls are ordinary Ray calls (no direct connection to the actor at "
                  f"{address[0]}:{address[1]}: {' '.join(str(e).split())[:160]})", flush=True)
            return None
        return channels

    # ---------------------------------------------------------------- calls to the actors
    def _get(self, refs):
        """``ray.get(refs)`` (or ``refs()``, a callable that gets them), an actor's death as ``ParallelError``."""
        died = (self._ray.exceptions.RayActorError, self._ray.exceptions.RayChannelError)
        try:
            return refs() if callable(refs) else self._ray.get(refs)
        except died as e:
            raise ParallelError(f"a training env's Ray actor died: {' '.join(str(e).split())[:300]}") from e

    def _send(self, calls: list[tuple[int, str, tuple]]):
        """Start ``method(*args)`` on actor ``a`` for each (a, method, args); :meth:`_receive` gets the results.
        Every request is pickled before the first is sent (one that does not pickle sends none)."""
        if self._channels is None:
            return [getattr(self._actors[a], method).remote(*args) for a, method, args in calls]
        self._usable()
        messages = [Channel.encode((method, args)) for _, method, args in calls]
        try:
            for (a, _, _), message in zip(calls, messages, strict=True):
                self._channels[a].send_encoded(message)
        except BaseException as e:  # (a connection half written to is out of step: no more calls on it)
            self._broken = True
            if isinstance(e, OSError):
                raise self._died(e) from e
            raise
        return [a for a, _, _ in calls]

    def _receive(self, started) -> list:
        """The results of :meth:`_send`'s calls, in order (every reply is read before an error is raised)."""
        if self._channels is None:
            return self._get(started)
        try:
            replies = [self._channels[a].recv_bytes() for a in started]
        except BaseException as e:  # (a reply half read, or the actor gone: no more calls on these connections)
            self._broken = True
            if isinstance(e, (EOFError, OSError)):
                raise self._died(e) from e
            raise
        values, error = [], None
        for reply in replies:
            try:
                ok, value = pickle.loads(reply)
            except Exception as e:  # (a result this process cannot unpickle: the stream stays in step)
                ok, value = False, e
            if not ok and error is None:
                error = value
            values.append(value)
        if error is not None:
            raise error
        return values

    def _usable(self) -> None:
        if self._broken:
            raise ParallelError("a training env's Ray actor connection broke off in an earlier call: close the "
                                "VecEnv and make a new one")

    def _call(self, calls: list[tuple[int, str, tuple]]) -> list:
        return self._receive(self._send(calls))

    @staticmethod
    def _died(e: BaseException) -> ParallelError:
        return ParallelError(f"a training env's Ray actor died: its connection ended ({type(e).__name__}: {e})")

    def _by_actor(self, indices: VecEnvIndices) -> list[tuple[int, list[int], list[int]]]:
        """(actor, its local indices, the global ones) for the requested environments, in index order."""
        groups: dict[int, tuple[list[int], list[int]]] = {}
        for i in self._get_indices(indices):
            a, k = self._where[i]
            local, glob = groups.setdefault(a, ([], []))
            local.append(k)
            glob.append(i)
        return [(a, local, glob) for a, (local, glob) in groups.items()]

    def _gather(self, indices: VecEnvIndices, method: str, *args) -> list:
        """``method(*args, local)`` on each actor of the ``indices``, the values in index order."""
        groups = self._by_actor(indices)
        parts = self._call([(a, method, (*args, local)) for a, local, _ in groups])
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
            self._pending = self._send([(a, "step_results" if self._channels else "step", (chunk,))
                                        for a, chunk in enumerate(chunks)])

    def step_wait(self):
        pending, self._pending = self._pending, None  # (taken whether or not the replies come)
        if self._graph is not None:  # no time limit (an auto-reset may build a terrain); a death still ends it
            parts = [pickle.loads(part) for part in self._get(lambda: [ref.get(timeout=-1) for ref in pending])]
        elif self._channels is not None:
            parts = self._receive(pending)
        else:
            parts = [pickle.loads(part) for part in self._get(pending)]
        results = [r for part in parts for r in part]
        obs, rews, dones, infos, self.reset_infos = zip(*results, strict=True)
        return np.stack(obs), np.stack(rews), np.stack(dones), infos

    def reset(self):
        parts = self._call([(a, "reset", ([self._seeds[i] for i in slot], [self._options[i] for i in slot]))
                            for a, slot in enumerate(self._slots)])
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
            if self._channels is not None and self._pending is not None and not self._broken:
                self._receive(self._pending)  # (a step still under way: its replies first, as SubprocVecEnv)
            if not self._broken:
                self._call([(a, "close", ()) for a in range(len(self._actors))])
        except Exception:
            pass  # an actor is dead already, or its envs failed to close: every actor is killed below
        finally:
            for channel in self._channels or ():
                channel.close()
            for actor in self._actors:
                self._ray.kill(actor)
            self.closed = True

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._gather(indices, "get_attr", attr_name)

    def has_attr(self, attr_name: str) -> bool:
        return all(self._gather(None, "has_attr", attr_name))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call([(a, "set_attr", (attr_name, value, local)) for a, local, _ in self._by_actor(indices)])

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._gather(indices, "env_method", method_name, method_args, method_kwargs)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._gather(indices, "is_wrapped", wrapper_class)
