"""Atomic writes: whole or not at all, with the user's umask."""

from __future__ import annotations

import os

import pytest

from xt28_sim.files import user_file_mode, write_atomically


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o077])
def test_written_file_has_the_umask_mode(tmp_path, umask):
    old = os.umask(umask)
    try:
        path = write_atomically(tmp_path / "sub" / "a.txt", lambda f: f.write("hello"), binary=False)
        assert path.read_text() == "hello"
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask == user_file_mode()
    finally:
        os.umask(old)


def test_a_temporary_name_already_taken_is_drawn_again(tmp_path, monkeypatch):
    """Another writer's temporary beside the file (a name drawn twice) is left alone: a new name is drawn."""
    import secrets

    names = iter(["taken", "taken", "free"])
    monkeypatch.setattr(secrets, "token_hex", lambda n: next(names))
    (tmp_path / ".a.txt.taken.tmp").write_text("another writer's")
    write_atomically(tmp_path / "a.txt", lambda f: f.write("mine"), binary=False)
    assert (tmp_path / "a.txt").read_text() == "mine"
    assert (tmp_path / ".a.txt.taken.tmp").read_text() == "another writer's"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".a.txt.taken.tmp", "a.txt"]


def test_the_umask_is_read_without_proc_too(monkeypatch):
    """Where /proc/self/status cannot be read, the mode comes from setting the umask and back, which leaves it."""
    import builtins

    real_open = builtins.open

    def no_proc(file, *args, **kwargs):
        if str(file).startswith("/proc/"):
            raise OSError("no /proc here")
        return real_open(file, *args, **kwargs)

    old = os.umask(0o027)
    try:
        with_proc = user_file_mode()
        monkeypatch.setattr(builtins, "open", no_proc)
        assert user_file_mode() == with_proc == 0o640 and os.umask(0o027) == 0o027
    finally:
        os.umask(old)


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.bin"
    path.write_bytes(b"old")

    def broken(f):
        f.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_atomically(path, broken)
    assert path.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.bin"]


def test_a_terrain_spec_is_loaded_once_per_process_while_its_file_is_unchanged(tmp_path):
    """The route check, the simulator and the report of a one-process bring-up share one load of the terrain."""
    import os

    import numpy as np
    import pytest

    from xt28_sim.dem import Dem, save_dem
    from xt28_sim.terrain_spec import load_terrain_spec

    path = save_dem(tmp_path / "site.npz", Dem(np.zeros((50, 60)), 0.2, (0.0, 0.0)))
    first = load_terrain_spec(str(path))
    assert load_terrain_spec(str(path)) is first
    assert load_terrain_spec("forest_route") is load_terrain_spec("forest_route")
    with pytest.raises(ValueError):
        first.heights[0, 0] = 1.0  # (shared: read-only)
    save_dem(path, Dem(np.ones((50, 60)), 0.2, (0.0, 0.0)))
    os.utime(path, ns=(0, 10**9))  # (a new modification time, whatever the file system's resolution)
    second = load_terrain_spec(str(path))
    assert second is not first and second.heights.max() == 1.0
