"""The direct connection between a training driver and its envs' Ray actors (``ray_env_host.Channel``, the actor's
serving loop), without Ray: framed messages both ways, a connection without the token refused and a silent one
not holding the port, an ended connection noticed, failed requests answered with the stream kept in step."""

from __future__ import annotations

import pickle
import socket
import threading

import numpy as np
import pytest

from xt28_policy import ray_env_host
from xt28_policy.ray_env_host import Channel, EnvHost, accept


def _send(channel: Channel, obj) -> None:
    channel.send_encoded(Channel.encode(obj))


def _recv(channel: Channel):
    return pickle.loads(channel.recv_bytes())


def _server() -> tuple[socket.socket, tuple[str, int]]:
    server = socket.create_server(("127.0.0.1", 0))
    return server, server.getsockname()


def _accept_in_thread(server: socket.socket, token: bytes) -> tuple[threading.Thread, list]:
    got: list = []
    thread = threading.Thread(target=lambda: got.append(accept(server, token)), daemon=True)
    thread.start()
    return thread, got


def test_messages_go_both_ways_whole_large_or_small():
    server, address = _server()
    thread, got = _accept_in_thread(server, b"t" * 16)
    driver = Channel.connect(address, b"t" * 16)
    thread.join(5)
    actor = Channel(got[0])
    messages = ["step", {"obs": np.arange(300_000, dtype=np.float32), "info": [{"reason": "target_reached"}]},
                (True, [1, 2.5, None])]  # (the second 1.2 MB)
    echo = threading.Thread(target=lambda: [_send(actor, _recv(actor)) for _ in messages], daemon=True)
    echo.start()
    for message in messages:
        _send(driver, message)
        back = _recv(driver)
        if isinstance(message, dict):
            assert np.array_equal(back["obs"], message["obs"]) and back["info"] == message["info"]
        else:
            assert back == message
    echo.join(5)
    driver.close()
    with pytest.raises(EOFError):
        _recv(actor)
    actor.close()
    server.close()


def test_a_connection_without_the_token_is_refused_and_the_driver_still_gets_in():
    server, address = _server()
    token = b"k" * 16
    thread, got = _accept_in_thread(server, token)
    stranger = socket.create_connection(address)
    stranger.sendall(b"x" * 16)
    stranger.settimeout(5)
    assert stranger.recv(1) == b""  # closed on it
    stranger.close()
    driver = Channel.connect(address, token)
    thread.join(5)
    assert got and got[0] is not None
    _send(driver, "hello")
    assert _recv(Channel(got[0])) == "hello"
    driver.close()
    server.close()


def test_an_actor_waits_only_so_long_for_its_driver(monkeypatch):
    monkeypatch.setattr(ray_env_host, "ACCEPT_WINDOW_S", 0.3)
    server, _ = _server()
    thread, got = _accept_in_thread(server, b"z" * 16)
    thread.join(5)
    assert got == [None]
    server.close()


def test_a_stray_connection_that_says_nothing_does_not_hold_the_port(monkeypatch):
    monkeypatch.setattr(ray_env_host, "TOKEN_TIMEOUT_S", 0.3)
    server, address = _server()
    token = b"s" * 16
    thread, got = _accept_in_thread(server, token)
    stray = socket.create_connection(address)  # (a port scan: connects, sends nothing)
    driver = Channel.connect(address, token)
    thread.join(5)
    assert got and got[0] is not None
    _send(driver, "in")
    assert _recv(Channel(got[0])) == "in"
    for sock in (stray, driver, server):
        sock.close()


class _Env:
    """What an actor's env is asked for: an attribute, one that does not pickle."""

    def get_wrapper_attr(self, name):
        return (lambda: None) if name == "unpicklable" else 7

    def close(self):
        pass


def test_an_actor_answers_every_request_even_one_that_fails_and_stays_in_step():
    """A call that raises, a result that does not pickle, a request that does not unpickle: each answered with its
    error, and the next call answered as usual; close ends the actor's thread."""
    host = EnvHost.__new__(EnvHost)
    host.envs = [_Env()]
    server, address = _server()
    token = b"e" * 16
    serving = threading.Thread(target=host._serve, args=(server, token), daemon=True)
    serving.start()
    driver = Channel.connect(address, token)
    driver.sock.settimeout(10)

    def ask(request):
        driver.send_encoded(request if isinstance(request, bytes) else Channel.encode(request))
        return _recv(driver)

    assert ask(("get_attr", ("x", [0]))) == (True, [7])
    ok, error = ask(("get_attr", ("unpicklable", [0])))
    assert not ok and isinstance(error, Exception)
    garbage = b"no pickle"
    ok, error = ask(len(garbage).to_bytes(8, "big") + garbage)
    assert not ok and isinstance(error, Exception)
    ok, error = ask(("no_such_method", ()))
    assert not ok and isinstance(error, AttributeError)
    assert ask(("get_attr", ("x", [0]))) == (True, [7])
    assert ask(("close", ())) == (True, None)
    serving.join(5)
    assert not serving.is_alive()
    driver.close()


def test_an_actor_imports_neither_sb3_nor_torch():
    """What a Ray actor imports to host a training env (its class, unpickled by reference as Ray sends it, and the
    training's own env factory): not the learner's SB3 and torch, ~1.5 CPU-s and ~195 MB a process."""
    import subprocess
    import sys

    probe = ("import sys, cloudpickle; host, fns = cloudpickle.loads(sys.stdin.buffer.read()); host(fns).close(); "
             "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))")
    import cloudpickle

    from xt28_policy.envs import _env_fn

    sent = cloudpickle.dumps((EnvHost, [_env_fn(1, 0, True)]))
    out = subprocess.run([sys.executable, "-c", probe], input=sent, capture_output=True, check=True, timeout=120)
    assert out.stdout.decode().split("\n")[-2] == "[]", out.stdout + out.stderr
