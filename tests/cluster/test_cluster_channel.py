"""The direct connection between a training driver and its envs' Ray actors (``ray_vec_env._Channel``), without
Ray: framed messages both ways, a connection without the token refused, an ended connection noticed."""

from __future__ import annotations

import socket
import threading

import numpy as np
import pytest

from xt28_policy import ray_vec_env
from xt28_policy.ray_vec_env import _accept, _Channel


def _server() -> tuple[socket.socket, tuple[str, int]]:
    server = socket.create_server(("127.0.0.1", 0))
    return server, server.getsockname()


def _accept_in_thread(server: socket.socket, token: bytes) -> tuple[threading.Thread, list]:
    got: list = []
    thread = threading.Thread(target=lambda: got.append(_accept(server, token)), daemon=True)
    thread.start()
    return thread, got


def test_messages_go_both_ways_whole_large_or_small():
    server, address = _server()
    thread, got = _accept_in_thread(server, b"t" * 16)
    driver = _Channel.connect(address, b"t" * 16)
    thread.join(5)
    actor = _Channel(got[0])
    big = {"obs": np.arange(300_000, dtype=np.float32), "info": [{"reason": "target_reached"}]}  # 1.2 MB
    for message in ("step", big, (True, [1, 2.5, None])):
        driver.send(message)
        received = actor.recv()
        actor.send(received)
        back = driver.recv()
        if isinstance(message, dict):
            assert np.array_equal(back["obs"], message["obs"]) and back["info"] == message["info"]
        else:
            assert back == message
    driver.close()
    with pytest.raises(EOFError):
        actor.recv()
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
    driver = _Channel.connect(address, token)
    thread.join(5)
    assert got and got[0] is not None
    driver.send("hello")
    assert _Channel(got[0]).recv() == "hello"
    driver.close()
    server.close()


def test_an_actor_waits_only_so_long_for_its_driver(monkeypatch):
    monkeypatch.setattr(ray_vec_env, "CONNECT_TIMEOUT_S", 0.3)
    server, _ = _server()
    thread, got = _accept_in_thread(server, b"z" * 16)
    thread.join(5)
    assert got == [None]
    server.close()
