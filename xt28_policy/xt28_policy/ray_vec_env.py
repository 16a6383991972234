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
"""

from __future__ import annotations

import hmac
import os
import pickle
import secrets
import socket
import struct
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices
from stable_baselines3.common.vec_env.patch_gym import _patch_env

from xt28_policy.parallel import DEFAULT_RAY_TRANSPORT, RAY_TRANSPORTS, ParallelError, connect

#: seconds the driver waits for one connection to an actor's port to be made
CONNECT_TIMEOUT_S = 10.0
#: seconds an actor's port stays open for the driver, from the actor's ``listen`` (the actors finish building
#: their envs at different times, and the driver connects once all have)
ACCEPT_WINDOW_S = 600.0
#: seconds a connection to an actor's port has to present the token before it is dropped
TOKEN_TIMEOUT_S = 5.0
_TOKEN_BYTES = 16


class _Channel:
    """Length-prefixed pickles over one TCP connection, one message each way per call.

    ``TCP_NODELAY`` (a step is one small message each way: no waiting for the last one's acknowledgement) and
    keep-alive probes (a node that vanishes without closing an idle connection is noticed within ~25 s).
    Messages are pickled before any byte is sent and read whole before they are unpickled, so that a message
    that does not pickle or unpickle leaves the stream in step."""

    _HEADER = struct.Struct("!Q")

    def __init__(self, sock: socket.socket):
        sock.settimeout(None)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
        for name, value in (("TCP_KEEPIDLE", 10), ("TCP_KEEPINTVL", 5), ("TCP_KEEPCNT", 3)):
            if hasattr(socket, name):  # (Linux)
                sock.setsockopt(socket.IPPROTO_TCP, getattr(socket, name), value)
        self.sock = sock

    @classmethod
    def connect(cls, address: tuple[str, int], token: bytes) -> _Channel:
        sock = socket.create_connection(address, timeout=CONNECT_TIMEOUT_S)
        try:
            sock.sendall(token)
        except OSError:
            sock.close()
            raise
        return cls(sock)

    @staticmethod
    def encode(obj: Any) -> bytes:
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        return _Channel._HEADER.pack(len(data)) + data

    def send_encoded(self, message: bytes) -> None:
        self.sock.sendall(message)

    def recv_bytes(self) -> bytes:
        """One whole message, still pickled."""
        (n,) = self._HEADER.unpack(self._exactly(self._HEADER.size))
        return self._exactly(n)

    def _exactly(self, n: int) -> bytes:
        buf = bytearray(n)
        view, got = memoryview(buf), 0
        while got < n:
            k = self.sock.recv_into(view[got:])
            if k == 0:
                raise EOFError("the connection was closed")
            got += k
        return bytes(buf)

    def close(self) -> None:
        self.sock.close()


def _accept(server: socket.socket, token: bytes) -> socket.socket | None:
    """The first connection to ``server`` that presents ``token`` within ACCEPT_WINDOW_S (None: none did); each
    connection has TOKEN_TIMEOUT_S to present it, so that a stray one (a port scan) cannot hold the port."""
    end = time.monotonic() + ACCEPT_WINDOW_S
    while (left := end - time.monotonic()) > 0:
        server.settimeout(left)
        try:
            conn, _ = server.accept()
        except OSError:  # (socket.timeout is one)
            return None
        try:
            conn.settimeout(TOKEN_TIMEOUT_S)
            got = b""
            while len(got) < len(token):
                part = conn.recv(len(token) - len(got))
                if not part:
                    break
                got += part
            if hmac.compare_digest(got, token):
                return conn
        except OSError:
            pass
        conn.close()  # not the driver: wait on
    return None


def _error_reply(error: Exception) -> bytes:
    """The encoded reply of a failed call: ``error`` itself where it survives pickling both ways, else a
    RuntimeError with its traceback's text."""
    try:
        pickle.loads(pickle.dumps(error, protocol=pickle.HIGHEST_PROTOCOL))
        return _Channel.encode((False, error))
    except Exception:
        return _Channel.encode((False, RuntimeError("".join(traceback.format_exception(error)).strip())))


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

    def listen(self, token: bytes) -> tuple[str, int]:
        """Open a port on this node's address for the driver's connection (the first that sends ``token``, within
        ACCEPT_WINDOW_S) and serve this actor's methods on it, one call after another, until it closes."""
        import ray

        host = ray.util.get_node_ip_address()
        server = socket.create_server((host, 0))
        threading.Thread(target=self._serve, args=(server, token), name="xt28-env-channel", daemon=True).start()
        return host, server.getsockname()[1]

    def _serve(self, server: socket.socket, token: bytes) -> None:
        with server:
            conn = _accept(server, token)
        if conn is None:  # no driver came (it uses ordinary calls)
            return
        channel = _Channel(conn)
        try:
            while True:
                request, method = channel.recv_bytes(), None
                try:  # (a request that does not unpickle, a call that raises, a result that does not pickle:
                    # each answered as an error, the stream kept in step)
                    method, args = pickle.loads(request)
                    reply = _Channel.encode((True, getattr(self, method)(*args)))
                except Exception as e:
                    reply = _error_reply(e)
                channel.send_encoded(reply)
                if method == "close":
                    return
        except (EOFError, OSError):  # the driver went
            return
        finally:
            channel.close()

    def step(self, actions: np.ndarray) -> bytes:
        """:meth:`step_results` pickled: a compiled graph's channel buffers are reused by its next execution, so
        no array may stay a view of one."""
        return pickle.dumps(self.step_results(actions), protocol=pickle.HIGHEST_PROTOCOL)

    def step_results(self, actions: np.ndarray) -> list[tuple]:
        """Step each environment (auto-reset as SB3's): (obs, reward, done, info, reset_info) each; the actions
        are copied (wrappers keep them, and a compiled graph reuses their buffer)."""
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
        return out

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
        host = ray.remote(num_cpus=1, max_restarts=0, enable_task_events=False)(_EnvHost)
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

    def _open_channels(self) -> list[_Channel] | None:
        """A connection to every actor's port (module docstring), or None where one cannot be made."""
        token = secrets.token_bytes(_TOKEN_BYTES)
        addresses = self._get([actor.listen.remote(token) for actor in self._actors])
        channels: list[_Channel] = []
        try:
            for address in addresses:
                channels.append(_Channel.connect(tuple(address), token))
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
        messages = [_Channel.encode((method, args)) for _, method, args in calls]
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
