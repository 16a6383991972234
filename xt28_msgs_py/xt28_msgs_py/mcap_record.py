"""Recording ROS 2 messages to MCAP in the ROS 2 profile (pure core: no rclpy node).

What a file written by :class:`Recorder` holds, so that rosbag2 (``ros2 bag
info/play`` on the bare ``.mcap``), ``rosbags`` and ``mcap_ros2`` read it:

* header profile ``ros2``;
* one schema per message type, named ``pkg/msg/Type``, encoding ``ros2msg``:
  the type's ``.msg`` text from ``<prefix>/share/<pkg>/msg/`` with every
  dependent definition appended after a line of 80 ``=`` and ``MSG: pkg/Type``
  (:func:`message_definition`; rclpy's classes carry no definition text);
* one channel per topic, message encoding ``cdr``, metadata
  ``offered_qos_profiles`` (the publishers' QoS in rosbag2's YAML format,
  metadata version 9: :func:`qos_profiles_yaml`) and, where the type's
  ``.json`` description is installed, ``topic_type_hash`` (RIHS01);
* zstd-compressed chunks of at most ``chunk_size`` uncompressed bytes.

Crash safety: the file is opened unbuffered, so every finished chunk is in the
operating system's hands the moment the writer emits it; a killed recorder
loses only the chunk it was filling (``chunk_size`` bytes at most: about
:data:`DEFAULT_CHUNK_SIZE` / 65 kB/s = 0.5 s of the stack's full-rate streams)
and :mod:`xt28_msgs_py.recovery` turns what is left into a valid file.
:meth:`Recorder.close` (also on ``with`` exit and, under
:func:`finish_on_signals`, on SIGINT/SIGTERM) writes the summary and footer.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO

from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer

from xt28_msgs_py.mcap_schema import (
    DEFINITION_SEPARATOR,
    RecordingError,
    SchemaError,
    full_type_name,
    message_definition,
    qos_profiles_yaml,
    qos_text,
    share_dirs,
    type_hash,
    type_name_of,
)

#: Uncompressed bytes per chunk: the most a killed recorder loses (about 0.5 s at the stack's full rates).
DEFAULT_CHUNK_SIZE = 32 * 1024
LIBRARY = "xt28_msgs_py.mcap_record"
__all__ = [
    "DEFAULT_CHUNK_SIZE", "DEFINITION_SEPARATOR", "Recorder", "RecordingError", "SchemaError", "finish_on_signals",
    "full_type_name", "message_definition", "qos_profiles_yaml", "qos_text", "share_dirs", "type_hash", "type_name_of",
]
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def recover_hint(path: str | Path) -> str:
    """What to do with an unfinished recording (one home for the words)."""
    return f"xt28-mcap-recover {path} makes its finished chunks readable"


# ------------------------------------------------------------------ output stream
class _ChunkStream:
    """What the MCAP writer writes to: straight to the file descriptor (no user-space buffer), counting writes.

    The writer only writes whole records (header, finished chunks with their indexes, the summary),
    so after each write the file holds complete records: a SIGKILL loses nothing already written.
    (Not an ``io.RawIOBase``: the writer would wrap that in a buffer.)
    """

    def __init__(self, target: str | Path | BinaryIO, fsync: bool):
        self._own = isinstance(target, str | Path)
        self.name = str(target) if self._own else "a stream"
        #: the error that made a write fail (a full disk): nothing more is written; the file may end in a partial
        #: record after its finished chunks, which xt28-mcap-recover reads
        self.failed: str | None = None
        if self._own:
            path = Path(target)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                self._f: Any = open(path, "wb", buffering=0)  # noqa: SIM115 (closed in close())
            except OSError as e:
                raise RecordingError(f"cannot write the recording {path}: {e.strerror or e}") from None
        else:
            self._f = target
        self._fsync = fsync and self._own
        self.position = 0
        self.writes = 0

    def write(self, data: Any) -> int:
        view = memoryview(data)
        done = 0
        try:
            while done < len(view):
                n = self._f.write(view[done:])
                done += len(view) - done if n is None else n
            if self._fsync:
                os.fsync(self._f.fileno())
        except OSError as e:  # (a full disk, a lost mount): nothing more is written
            self.failed = e.strerror or str(e)
            self.position += done
            raise RecordingError(f"writing the recording {self.name} failed after {self.position} bytes: "
                                 f"{self.failed}") from None
        self.position += done
        self.writes += 1
        return done

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        if hasattr(self._f, "flush"):
            self._f.flush()

    def close(self) -> None:
        if self._own and not self._f.closed:
            try:
                self._f.close()
            except OSError:  # (a write that failed already said why)
                pass


# ------------------------------------------------------------------ recorder
class Recorder:
    """Write ROS 2 messages to an MCAP file (ROS 2 profile); see the module docstring.

    Args:
        output: a file path (parent folders are created) or a writable binary stream (``BytesIO``).
        chunk_size: uncompressed bytes per chunk (> 0): the most a killed recorder loses.
        compression: ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
        fsync: ``os.fsync`` after every chunk (also survives a power cut; costs a disk flush per chunk).
        metadata: key/values written as an MCAP metadata record named ``xt28`` (e.g. terrain, route).
        share: the ``share`` folders to look for ``.msg`` files in; default :func:`share_dirs`.

    ``write`` registers a topic's schema and channel the first time it sees the topic.  Use it as a
    context manager, or call :meth:`close`; a recorder that is never closed leaves a file without footer.
    """

    def __init__(self, output: str | Path | BinaryIO, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "zstd", fsync: bool = False, metadata: dict[str, str] | None = None,
                 share: Sequence[Path] | None = None):
        if not (isinstance(chunk_size, int) and chunk_size > 0):
            raise RecordingError(f"chunk_size must be a positive number of bytes, got {chunk_size!r}")
        if compression not in _COMPRESSION:
            raise RecordingError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        self.path = Path(output) if isinstance(output, str | Path) else None
        self._share = tuple(share) if share is not None else share_dirs()
        self._stream = _ChunkStream(output, fsync)
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._writer.start(profile=Profile.ROS2, library=LIBRARY)
        if metadata:
            self._writer.add_metadata("xt28", {str(k): str(v) for k, v in metadata.items()})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self.message_counts: dict[str, int] = {}
        self.messages_written = 0
        #: messages already in finished chunks on disk (what survives a SIGKILL now)
        self.messages_durable = 0
        self.closed = False
        self._in_write = False
        self._deferred_signal: int | None = None

    # -------------------------------------------------------------- topics
    def add_topic(self, topic: str, type_name: str, qos: Any = None) -> int:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``) with its offered QoS; the channel id.

        ``qos``: an rclpy ``QoSProfile``, a list of them (one per publisher), ready YAML text, or None.
        Registering a topic again with the same type returns its channel; another type raises.
        """
        self._check_open()
        full = full_type_name(type_name)
        if topic in self._channels:
            channel_id, known = self._channels[topic]
            if known != full:
                raise RecordingError(f"topic '{topic}' is recorded as {known}, not {full}")
            return channel_id
        if full not in self._schemas:
            text = message_definition(full, self._share)
            self._schemas[full] = self._writer.register_schema(full, SchemaEncoding.ROS2, text.encode("utf-8"))
        meta = {"offered_qos_profiles": qos_text(qos)}
        digest = type_hash(full, self._share)
        if digest:
            meta["topic_type_hash"] = digest
        channel_id = self._writer.register_channel(topic, MessageEncoding.CDR, self._schemas[full], meta)
        self._channels[topic] = (channel_id, full)
        self.message_counts[topic] = 0
        return channel_id

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics and their ``pkg/msg/Type``."""
        return {t: full for t, (_, full) in self._channels.items()}

    # -------------------------------------------------------------- messages
    def write(self, topic: str, message: Any, *, type_name: str | None = None, qos: Any = None,
              log_time_ns: int | None = None, publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Record one message on ``topic``.

        Args:
            message: an rclpy message (serialised here with ``rclpy.serialization``) or its CDR bytes.
            type_name: ``pkg/msg/Type``; needed with bytes on a topic not registered yet.
            qos: offered QoS used if this registers the topic (see :meth:`add_topic`).
            log_time_ns: receive time [ns]; default the system time now.
            publish_time_ns: publication time [ns]; default ``log_time_ns``.
        """
        self._check_open()
        if isinstance(message, bytes | bytearray | memoryview):
            data = bytes(message)
        else:
            from rclpy.serialization import serialize_message

            type_name = type_name or type_name_of(message)
            data = serialize_message(message)
        if topic not in self._channels:
            if type_name is None:
                raise RecordingError(f"topic '{topic}': serialized bytes of an unregistered topic need type_name")
            self.add_topic(topic, type_name, qos)
        channel_id = self._channels[topic][0]
        t = time.time_ns() if log_time_ns is None else int(log_time_ns)
        writes = self._stream.writes
        self._in_write = True
        try:
            self._writer.add_message(channel_id, t, data, t if publish_time_ns is None else int(publish_time_ns),
                                     sequence)
            self.messages_written += 1
            self.message_counts[topic] += 1
            if self._stream.writes != writes:
                self.messages_durable = self.messages_written
        finally:
            self._in_write = False
        if self._deferred_signal is not None:  # a signal arrived under finish_on_signals during the write
            self.close()
            _raise_for_signal(self._deferred_signal)

    @property
    def bytes_written(self) -> int:
        """Bytes handed to the file so far (finished chunks, then the summary on close)."""
        return self._stream.position

    # -------------------------------------------------------------- closing
    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file if the recorder opened it. Idempotent."""
        if self.closed:
            return
        self.closed = True
        if self._stream.failed:  # no summary or footer can be written: the finished chunks are what it holds
            self._stream.close()
            return
        try:
            self._writer.finish()
            self.messages_durable = self.messages_written
            self._stream.flush()
        finally:
            self._stream.close()

    @property
    def failed(self) -> str | None:
        """Why writing the file failed (a full disk), None while it has not: then it has no summary or footer."""
        return self._stream.failed

    def _check_open(self) -> None:
        if self.closed:
            raise RecordingError(f"recorder of {self.path or 'a stream'} is closed")
        if self._stream.failed:  # (nothing reaches the stream after a failed write: it is refused here)
            raise RecordingError(f"writing the recording {self._stream.name} failed earlier: {self._stream.failed}")

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------ signals
def _raise_for_signal(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise SystemExit(128 + signum)


@contextmanager
def finish_on_signals(recorder: Recorder, signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Within the block, SIGINT/SIGTERM finish ``recorder`` (summary + footer), then end the program.

    SIGINT ends in ``KeyboardInterrupt``, SIGTERM in ``SystemExit(128 + 15)``.  A signal that arrives
    while a message is being added waits until the message is in (the file stays consistent).
    The previous handlers are restored on exit.  Main thread only (Python's rule for signal handlers).
    """
    def handler(signum: int, frame: object) -> None:
        if recorder._in_write:
            recorder._deferred_signal = signum
            return
        recorder.close()
        _raise_for_signal(signum)

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        recorder.close()
        for s, h in previous.items():
            signal.signal(s, h)
