"""The actor's side of :class:`~xt28_policy.ray_vec_env.RayVecEnv`: the environments of one Ray actor, and the
direct connection it serves them on (the module docstring of :mod:`xt28_policy.ray_vec_env`).

Apart from the driver's VecEnv so that an actor imports only what its environments need: neither SB3 nor torch
(~1.5 CPU-s and ~195 MB a process, which an actor never uses: the learner is the driver's).
"""

from __future__ import annotations

import hmac
import pickle
import socket
import struct
import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

#: seconds the driver waits for one connection to an actor's port to be made
CONNECT_TIMEOUT_S = 10.0
#: seconds an actor's port stays open for the driver, from the actor's ``listen`` (the actors finish building
#: their envs at different times, and the driver connects once all have)
ACCEPT_WINDOW_S = 600.0
#: seconds a connection to an actor's port has to present the token before it is dropped
TOKEN_TIMEOUT_S = 5.0
#: bytes of the random token the driver proves itself with on an actor's port
TOKEN_BYTES = 16


class Channel:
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
    def connect(cls, address: tuple[str, int], token: bytes) -> Channel:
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
        return Channel._HEADER.pack(len(data)) + data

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


def accept(server: socket.socket, token: bytes) -> socket.socket | None:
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


def error_reply(error: Exception) -> bytes:
    """The encoded reply of a failed call: ``error`` itself where it survives pickling both ways, else a
    RuntimeError with its traceback's text."""
    try:
        pickle.loads(pickle.dumps(error, protocol=pickle.HIGHEST_PROTOCOL))
        return Channel.encode((False, error))
    except Exception:
        return Channel.encode((False, RuntimeError("".join(traceback.format_exception(error)).strip())))


class EnvHost:
    """A Ray actor's environments; each method acts on the environments it is given the local indices of."""

    def __init__(self, env_fns: list[Callable[[], gym.Env]]):
        self.envs = [_gymnasium(fn()) for fn in env_fns]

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
            conn = accept(server, token)
        if conn is None:  # no driver came (it uses ordinary calls)
            return
        channel = Channel(conn)
        try:
            while True:
                request, method = channel.recv_bytes(), None
                try:  # (a request that does not unpickle, a call that raises, a result that does not pickle:
                    # each answered as an error, the stream kept in step)
                    method, args = pickle.loads(request)
                    reply = Channel.encode((True, getattr(self, method)(*args)))
                except Exception as e:
                    reply = error_reply(e)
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


#: the title Ray gives an actor's process (``ray::`` and the actor's class), by which a check or a benchmark finds it
PROCESS_TITLE = f"ray::{EnvHost.__name__}"


def _gymnasium(env) -> gym.Env:
    """``env`` as a Gymnasium env: itself (as this package's are), else converted by SB3's own patch (which imports
    SB3 then), as ``SubprocVecEnv`` takes it."""
    if isinstance(env, gym.Env):
        return env
    from stable_baselines3.common.vec_env.patch_gym import _patch_env

    return _patch_env(env)

