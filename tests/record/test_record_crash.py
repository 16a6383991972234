"""Crash safety: SIGKILL loses at most the chunk being filled, SIGTERM finishes the file, recovery of cut files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from record_helpers import stack_messages
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from xt28_msgs_py import conventions
from xt28_msgs_py.mcap_record import Recorder, finish_on_signals
from xt28_msgs_py.recovery import RecoveryError, recover
from xt28_msgs_py.recovery import main as recover_main

HERE = Path(__file__).parent
PER_STEP = len(stack_messages(0))


def _start(path: Path, mode: str, chunk: int = 4096) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(HERE / "writer_proc.py"), str(path), mode, str(chunk)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def _progress(line: str) -> tuple[int, int]:
    _, durable, _, written = line.split()
    return int(durable), int(written)


def _log_times(path: Path) -> list[int]:
    with open(path, "rb") as f:
        return [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]


def _refuses(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            make_reader(f).get_summary()
            list(make_reader(f).iter_messages())
    except Exception:
        return True
    return False


def test_sigkill_of_a_paused_recorder_keeps_exactly_its_finished_chunks(tmp_path: Path):
    path, fixed = tmp_path / "killed.mcap", tmp_path / "fixed.mcap"
    proc = _start(path, "pause")
    durable, written = _progress(proc.stdout.readline())
    proc.kill()
    proc.wait(timeout=10)
    assert 0 < durable < written == 60 * PER_STEP
    assert _refuses(path), "an unfinished file should not pass the normal reader"
    report = recover(path, fixed)
    assert not report.finished and report.messages == durable
    assert _log_times(fixed) == list(range(durable))  # a prefix, in order, nothing invented


def test_sigkill_mid_run_loses_at_most_the_last_chunk(tmp_path: Path):
    path, fixed = tmp_path / "killed.mcap", tmp_path / "fixed.mcap"
    proc = _start(path, "loop")
    durable = written = 0
    while durable < 300:
        durable, written = _progress(proc.stdout.readline())
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    report = recover(path, fixed)
    assert report.messages >= durable  # everything that had reached the file (it may have written more since)
    assert _log_times(fixed) == list(range(report.messages))
    with AnyReader([fixed], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        assert sum(1 for _ in reader.messages()) == report.messages
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert qos[conventions.TOPIC_CLOCK][0].reliability.name == "RELIABLE"  # channel metadata carried over


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_finishes_the_file(tmp_path: Path, signum: int):
    path = tmp_path / "stopped.mcap"
    proc = _start(path, "pause")
    _, written = _progress(proc.stdout.readline())
    proc.send_signal(signum)
    proc.wait(timeout=10)
    assert proc.returncode == 128 + signum  # SystemExit(143) / KeyboardInterrupt -> 130
    with open(path, "rb") as f:  # the normal reader: footer, summary and index
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == written
    assert _log_times(path) == list(range(written))


def test_recovery_of_a_file_cut_anywhere_keeps_every_complete_chunk(tmp_path: Path):
    whole = tmp_path / "whole.mcap"
    with Recorder(whole, chunk_size=2048) as rec:
        k = 0
        for i in range(30):
            for topic, msg, qos in stack_messages(i):
                rec.write(topic, msg, qos=qos, log_time_ns=k)
                k += 1
    with open(whole, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    data = whole.read_bytes()
    data_end = max(ci.chunk_start_offset + ci.chunk_length for ci in chunks)
    for cut in [*range(chunks[0].chunk_start_offset, data_end + 40, 997), len(data) - 1]:
        cut_file = tmp_path / "cut.mcap"
        cut_file.write_bytes(data[:cut])
        expected = sum(ci.message_end_time - ci.message_start_time + 1 for ci in chunks
                       if ci.chunk_start_offset + ci.chunk_length <= cut)
        report = recover(cut_file, tmp_path / "fixed.mcap")
        assert report.messages == expected, f"cut at byte {cut}"
        assert _log_times(tmp_path / "fixed.mcap") == list(range(expected))


def test_recovery_refuses_what_is_not_mcap_and_the_cli_reports(tmp_path: Path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecoveryError, match="junk.mcap is not an MCAP file"):
        recover(junk, tmp_path / "out.mcap")
    with pytest.raises(RecoveryError, match="is the input"):
        recover(junk, junk)
    assert recover_main([str(junk)]) == 2
    good = tmp_path / "good.mcap"
    with Recorder(good) as rec:
        for topic, msg, qos in stack_messages(0):
            rec.write(topic, msg, qos=qos)
    assert recover_main([str(good), "-o", str(tmp_path / "copy.mcap")]) == 0
    out = capsys.readouterr().out
    assert f"{PER_STEP} messages in 1 chunks" in out and "finished input" in out


def test_a_signal_during_a_write_waits_for_the_message_then_finishes(tmp_path: Path):
    path = tmp_path / "deferred.mcap"
    rec = Recorder(path)
    before = signal.getsignal(signal.SIGTERM)
    topic, msg, qos = stack_messages(0)[0]
    with pytest.raises(SystemExit) as stop, finish_on_signals(rec):
        rec._in_write = True  # as if the signal came in the middle of adding a message
        os.kill(os.getpid(), signal.SIGTERM)
        rec._in_write = False
        rec.write(topic, msg, qos=qos)  # the deferred signal is acted on once this message is in
    assert stop.value.code == 128 + signal.SIGTERM and rec.closed
    assert signal.getsignal(signal.SIGTERM) is before
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 1


def test_a_full_disk_is_one_error_and_leaves_the_finished_chunks(tmp_path):
    """A write that fails (ENOSPC: a full disk) is one RecordingError naming the file; nothing more is written,
    close() does not fail again, and the file holds every chunk finished before, for xt28-mcap-recover."""
    import errno

    from xt28_msgs_py.mcap_schema import RecordingError

    path = tmp_path / "full.mcap"

    class FullDisk:  # a file that takes 20 kB, then reports a full disk
        def __init__(self):
            self.f = open(path, "wb")  # noqa: SIM115

        def write(self, data):
            if self.f.tell() + len(data) > 20_000:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return self.f.write(data)

        def flush(self):
            self.f.flush()

    disk = FullDisk()
    rec = Recorder(disk, chunk_size=4096)
    with pytest.raises(RecordingError, match="writing the recording a stream failed after .* No space left on device"):
        for i in range(10_000):
            for topic, msg, _ in stack_messages(i):
                rec.write(topic, msg)
    assert rec.failed == "No space left on device" and 0 < rec.messages_durable < rec.messages_written
    with pytest.raises(RecordingError, match="failed earlier"):
        rec.write(*stack_messages(0)[0][:2])
    rec.close()  # (no summary is tried: nothing raises)
    disk.f.close()
    assert recover(path, tmp_path / "recovered.mcap").messages == rec.messages_durable
