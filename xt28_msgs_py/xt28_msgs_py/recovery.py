"""Recover every complete chunk of an unfinished MCAP file (a killed recorder) into a valid, finished file.

A killed writer leaves no summary and no footer, and possibly half a chunk at
the end: ordinary readers refuse such a file.  :func:`recover` reads it
sequentially, takes each chunk whole (length, decompression and CRC checked)
and stops at the first record that is cut off or damaged; every schema,
channel, message, metadata record and attachment before that point goes into
a new file, written with the same profile and channel metadata (QoS included),
so the result reads like any finished recording.

``xt28-mcap-recover BROKEN.mcap [-o FIXED.mcap]`` (default output
``BROKEN.recovered.mcap``) prints what it kept.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream
from mcap.writer import CompressionType, Writer

from xt28_msgs_py.mcap_record import DEFAULT_CHUNK_SIZE, RecordingError


class RecoveryError(RecordingError):
    """Nothing can be recovered: not an MCAP file, or output equals input."""


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover` kept.

    Attributes:
        messages: messages written to the output.
        chunks: complete chunks read.
        channels, schemas: channels and schemas written.
        finished: the input had its footer (it was a finished file).
        stopped_at: byte offset in the input where reading stopped (cut-off or damaged record), or None.
        reason: why it stopped there ('' for a finished input).
        counts: messages per topic.
    """

    messages: int
    chunks: int
    channels: int
    schemas: int
    finished: bool
    stopped_at: int | None
    reason: str
    counts: dict[str, int]


def _complete_chunk(chunk: Chunk) -> list:
    """The records of a chunk that arrived whole; raises ValueError/McapError for a cut-off or damaged one."""
    _, length = get_chunk_data_stream(chunk, validate_crc=True)
    if length != chunk.uncompressed_size:
        raise ValueError(f"chunk holds {length} of {chunk.uncompressed_size} bytes")
    return breakup_chunk(chunk, validate_crc=False)


def recover(src: str | Path, dst: str | Path, *, chunk_size: int = DEFAULT_CHUNK_SIZE) -> RecoveryReport:
    """Write every complete chunk (and record before the damage) of ``src`` to a finished MCAP ``dst``.

    Raises:
        RecoveryError: ``src`` does not start with the MCAP magic and header, or ``dst`` is ``src``.
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise RecoveryError(f"output {dst} is the input: give another output path")
    size = src.stat().st_size
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: dict[int, str] = {}
    counts: dict[str, int] = {}
    chunks = messages = 0
    finished = False
    stopped_at: int | None = None
    reason = ""
    writer: Writer | None = None

    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = StreamReader(f, skip_magic=False, emit_chunks=True, validate_crcs=False)
        records = reader.records
        position = 0

        def put(rec) -> None:
            nonlocal messages
            if isinstance(rec, Schema):
                if rec.id not in schema_ids:
                    schema_ids[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                if rec.id not in channel_ids:
                    sid = schema_ids.get(rec.schema_id, 0)
                    channel_ids[rec.id] = writer.register_channel(rec.topic, rec.message_encoding, sid,
                                                                  dict(rec.metadata))
                    topics[rec.id] = rec.topic
                    counts.setdefault(rec.topic, 0)
            elif isinstance(rec, Message):
                if rec.channel_id in channel_ids:  # (a message of an unknown channel cannot be decoded)
                    writer.add_message(channel_ids[rec.channel_id], rec.log_time, rec.data, rec.publish_time,
                                       rec.sequence)
                    counts[topics[rec.channel_id]] += 1
                    messages += 1
            elif isinstance(rec, Metadata):
                writer.add_metadata(rec.name, dict(rec.metadata))
            elif isinstance(rec, Attachment):
                writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)

        while True:
            try:
                rec = next(records)
                if isinstance(rec, Chunk):
                    inner = _complete_chunk(rec)
            except StopIteration:
                break
            except Exception as e:  # any cut-off or damaged record ends the readable part
                stopped_at = position
                reason = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
                if writer is None:
                    raise RecoveryError(f"{src} is not an MCAP file (no magic and header): {reason}") from e
                break
            position = f.tell()
            if isinstance(rec, Header):
                writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
                writer.start(profile=rec.profile, library=rec.library)
            elif writer is None:
                raise RecoveryError(f"{src}: the first record is {type(rec).__name__}, not a Header")
            elif isinstance(rec, Chunk):
                for r in inner:
                    put(r)
                chunks += 1
            elif isinstance(rec, DataEnd | Footer):
                finished = True  # the data section ended normally; the summary is rebuilt anyway
                break
            else:
                put(rec)
        if writer is None:
            raise RecoveryError(f"{src} is empty or not an MCAP file ({size} bytes)")
        writer.finish()
    return RecoveryReport(messages, chunks, len(channel_ids), len(schema_ids), finished, stopped_at, reason, counts)


def main(argv: list[str] | None = None) -> int:
    """``xt28-mcap-recover BROKEN.mcap [-o FIXED.mcap]``."""
    parser = argparse.ArgumentParser(prog="xt28-mcap-recover", description=__doc__.split("\n\n")[0])
    parser.add_argument("input", type=Path, help="the unfinished (or damaged) .mcap file")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="the recovered file (default: INPUT with suffix .recovered.mcap)")
    args = parser.parse_args(argv)
    out = args.output or args.input.with_suffix(".recovered.mcap")
    try:
        rep = recover(args.input, out)
    except (RecordingError, OSError) as e:
        print(f"xt28-mcap-recover: {e}", file=sys.stderr)
        return 2
    state = "finished input" if rep.finished else f"unfinished input, stopped at byte {rep.stopped_at} ({rep.reason})"
    print(f"{out}: {rep.messages} messages in {rep.chunks} chunks, {rep.channels} channels ({state})")
    for topic, n in sorted(rep.counts.items()):
        print(f"  {topic}: {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
