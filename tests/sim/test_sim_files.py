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


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.bin"
    path.write_bytes(b"old")

    def broken(f):
        f.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_atomically(path, broken)
    assert path.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.bin"]
