"""``vision-rc log recover IN OUT``: salvage an unfinished or damaged MCAP run log.

A recorder killed with SIGKILL leaves a file without its summary and footer, possibly
ending in the middle of a chunk. ``recover`` reads it front to back, keeps every schema,
channel, metadata record and every chunk whose CRC checks out, skips a damaged chunk
(counted), stops at the first record that runs past the end, and writes the salvage as
a finished, indexed MCAP (lz4, CRCs on).

:func:`check_log` is the strict reader's front door: it reads a log front to back with
every CRC checked and raises :class:`~vision_rc.errors.DecodeError` naming the file, the
byte offset and what is wrong (truncated, a damaged chunk, not an MCAP at all), so a tool
can refuse a damaged log with a message instead of a decompressor's traceback.

A run's log may come in segments: a recorder that launch restarted after a crash
continues in ``run-1.mcap``, then ``run-2.mcap``, ... next to ``run.mcap`` (launch
replaces each crashed segment by its salvage, the raw file kept as ``<stem>.crashed.mcap``,
so every segment is a finished MCAP). :func:`segments` lists them and
:func:`segment_messages` reads them as one log; ``vision-rc report`` and ``vision-rc play``
given ``run.mcap`` read every segment.
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import struct
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Attachment, Channel, Chunk, DataEnd, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from vision_rc.apps.cli import describe
from vision_rc.errors import DecodeError

__all__ = ["CHUNK_ERRORS", "LogCheck", "RecoverStats", "check_log", "crashed_name",
           "damage_error", "main", "merge", "recover", "segment_messages", "segment_name",
           "segments", "source_compression"]

#: what a damaged chunk raises while it is decompressed and split into records (lz4
#: raises RuntimeError, zstandard its own ZstdError)
CHUNK_ERRORS = (McapError, ValueError, struct.error, RuntimeError, EOFError,
                zstandard.ZstdError)
#: the MCAP magic's length: the first record starts after it
MAGIC_SIZE = 8


def segment_name(first: Path, k: int) -> Path:
    """Segment ``k`` of the run log ``first`` (0: ``first`` itself; ``run-1.mcap``, ...)."""
    p = Path(first)
    return p if k == 0 else p.with_name(f"{p.stem}-{k}{p.suffix}")


def crashed_name(segment: Path) -> Path:
    """Where launch keeps the raw file of a crashed segment (``run.crashed.mcap``)."""
    p = Path(segment)
    return p.with_name(f"{p.stem}.crashed{p.suffix}")


def segments(first: Path) -> list[Path]:
    """The segments of the run log ``first``: itself, then ``<stem>-1``, ``<stem>-2``, ...
    as long as they exist (a restarted recorder's continuation)."""
    out = [Path(first)]
    while (nxt := segment_name(first, len(out))).is_file():
        out.append(nxt)
    return out


def segment_messages(first: Path) -> Iterator[tuple[Any, Any, Any]]:
    """``(schema, channel, message)`` of every segment of ``first``, in log-time order
    (the mcap reader's ``iter_messages`` over the whole run)."""
    from mcap.reader import make_reader

    with contextlib.ExitStack() as files:
        streams = []
        for k, path in enumerate(segments(first)):
            reader = make_reader(files.enter_context(open(path, "rb")))
            streams.append(((m.log_time, k, i, (s, c, m)) for i, (s, c, m)
                            in enumerate(reader.iter_messages(log_time_order=True))))
        for *_key, item in heapq.merge(*streams):
            yield item


@dataclass(frozen=True)
class LogCheck:
    messages: int
    chunks: int


def _damage(exc: BaseException, offset: int, size: int) -> str:
    """What is wrong with the record that starts at ``offset``, in words."""
    if isinstance(exc, InvalidMagic):
        return "not an MCAP file (it does not start or end with the MCAP magic bytes)"
    if isinstance(exc, (EndOfFile, EOFError, struct.error)):
        return (f"truncated: the record at byte {offset} runs past the end of the file "
                f"({size} bytes), so the log has no summary or footer (a recorder killed "
                "mid-run, or a copy cut short)")
    return f"damaged record at byte {offset} ({type(exc).__name__}: {exc})"


def damage_error(path: Path, exc: BaseException) -> DecodeError:
    """The DecodeError to raise for ``exc`` met while reading ``path``: ``check_log``'s
    diagnosis (file, byte offset, damage), or the reader's own words if it finds none."""
    try:
        check_log(path)
    except DecodeError as diagnosis:
        return diagnosis
    return DecodeError(f"{path}: cannot be read as MCAP ({type(exc).__name__}: {exc}); "
                       f"`vision-rc log recover {path} OUT.mcap` salvages what is whole")



def check_log(path: Path) -> LogCheck:
    """Read ``path`` front to back, every chunk and the data section CRC checked.

    Raises DecodeError naming the file, the byte offset and the damage, and saying that
    ``vision-rc log recover`` salvages what is whole.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        fin = open(p, "rb")  # noqa: SIM115 -- closed below
    except OSError as exc:
        raise DecodeError(f"{p}: cannot read: {exc.strerror or exc}") from None
    messages = chunks = 0
    offset = MAGIC_SIZE
    hint = f"`vision-rc log recover {p} OUT.mcap` salvages what is whole"
    with fin:
        reader = StreamReader(fin, emit_chunks=True, validate_crcs=True,
                              record_size_limit=1 << 31)
        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except CHUNK_ERRORS as exc:
                        what = ("its CRC does not match its contents"
                                if isinstance(exc, CRCValidationError)
                                else f"it does not decompress: {exc}")
                        raise DecodeError(f"{p}: the chunk at byte {offset} is damaged "
                                          f"({what}); {hint}") from None
                    chunks += 1
                    messages += sum(isinstance(r, Message) for r in inner)
                elif isinstance(record, Message):
                    messages += 1
                offset = fin.tell()
        except DecodeError:
            raise
        except CRCValidationError as exc:
            where = "data section" if isinstance(exc.record, DataEnd) else f"byte {offset}"
            raise DecodeError(f"{p}: the CRC of the {where} does not match: the file was "
                              f"changed after it was written; {hint}") from None
        except (McapError, ValueError, struct.error, EOFError) as exc:
            raise DecodeError(f"{p}: {_damage(exc, offset, size)}; {hint}") from None
    return LogCheck(messages, chunks)


@dataclass(frozen=True)
class RecoverStats:
    messages: int
    chunks: int
    bad_chunks: int
    complete: bool
    stopped: str


#: a chunk record's compression field -> the writer's
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "": CompressionType.NONE}


def source_compression(src: Path) -> CompressionType:
    """The compression of ``src``'s first readable chunk (ZSTD, the recorder's default,
    when it has none or its first chunk is unreadable)."""
    try:
        with open(src, "rb") as fin:
            reader = StreamReader(fin, emit_chunks=True, validate_crcs=False,
                                  record_size_limit=1 << 31)
            for record in reader.records:
                if isinstance(record, Chunk):
                    return _COMPRESSION.get(record.compression, CompressionType.ZSTD)
    except (McapError, struct.error, ValueError, EOFError, OSError):
        pass
    return CompressionType.ZSTD


def recover(src: Path, dst: Path) -> RecoverStats:
    """Copy what is whole from ``src`` into a finished MCAP ``dst``, compressed as
    ``src``'s chunks are (:func:`source_compression`)."""
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    pending_channels: dict[int, Channel] = {}
    messages = chunks = bad = 0
    complete = False
    stopped = "end of file"
    dst.parent.mkdir(parents=True, exist_ok=True)
    size = Path(src).stat().st_size
    offset = MAGIC_SIZE
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        writer = Writer(fout, compression=source_compression(src), enable_crcs=True,
                        enable_data_crcs=True)
        writer.start(profile="vision_rc", library="vision_rc log recover")

        def channel_id(cid: int) -> int | None:
            if cid not in channels and cid in pending_channels:
                ch = pending_channels[cid]
                if ch.schema_id != 0 and ch.schema_id not in schemas:
                    return None
                channels[cid] = writer.register_channel(
                    ch.topic, ch.message_encoding, schemas.get(ch.schema_id, 0), ch.metadata)
            return channels.get(cid)

        def handle(record: object) -> None:
            nonlocal messages
            if isinstance(record, Schema):
                if record.id not in schemas:
                    schemas[record.id] = writer.register_schema(record.name, record.encoding,
                                                                record.data)
            elif isinstance(record, Channel):
                pending_channels.setdefault(record.id, record)
            elif isinstance(record, Message):
                cid = channel_id(record.channel_id)
                if cid is not None:
                    writer.add_message(cid, record.log_time, record.data, record.publish_time,
                                       record.sequence)
                    messages += 1

        try:
            reader = StreamReader(fin, emit_chunks=True, validate_crcs=False,
                                  record_size_limit=1 << 31)
            for record in reader.records:
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except CHUNK_ERRORS as exc:
                        bad += 1
                        print(f"log recover: skipped the damaged chunk at byte {offset} "
                              f"({type(exc).__name__}: {exc})", file=sys.stderr)
                        offset = fin.tell()
                        continue
                    chunks += 1
                    for item in inner:
                        handle(item)
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, record.metadata)
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.create_time, record.log_time, record.name,
                                          record.media_type, record.data)
                else:
                    handle(record)
                offset = fin.tell()
            complete = True
        except (McapError, struct.error, ValueError, EOFError, OSError) as exc:
            stopped = _damage(exc, offset, size)
        writer.finish()  # type: ignore[no-untyped-call]
    return RecoverStats(messages, chunks, bad, complete, stopped)


def merge(srcs: Sequence[Path], dst: Path) -> int:
    """Concatenate finished logs (the parts of a run whose recorder was restarted) into
    one finished MCAP ``dst``, in the order given; returns the messages written.

    Schemas and channels are shared by value; the metadata records come from the first
    part (the run's header). The parts must not overlap in time.
    """
    from mcap.reader import make_reader

    written = 0
    schemas: dict[tuple[str, str, bytes], int] = {}
    channels: dict[tuple[str, str, int, tuple[tuple[str, str], ...]], int] = {}
    dst.parent.mkdir(parents=True, exist_ok=True)
    with open(dst, "wb") as fout:
        writer = Writer(fout, compression=CompressionType.ZSTD, enable_crcs=True,
                        enable_data_crcs=True)
        writer.start(profile="vision_rc", library="vision_rc log merge")
        for k, src in enumerate(srcs):
            check_log(src)
            with open(src, "rb") as fin:
                reader = make_reader(fin)
                if k == 0:
                    for record in reader.iter_metadata():
                        writer.add_metadata(record.name, record.metadata)
                for schema, channel, message in reader.iter_messages(log_time_order=True):
                    sid = 0
                    if schema is not None:
                        skey = (schema.name, schema.encoding, bytes(schema.data))
                        if skey not in schemas:
                            schemas[skey] = writer.register_schema(*skey)
                        sid = schemas[skey]
                    ckey = (channel.topic, channel.message_encoding, sid,
                            tuple(sorted(channel.metadata.items())))
                    if ckey not in channels:
                        channels[ckey] = writer.register_channel(
                            channel.topic, channel.message_encoding, sid, channel.metadata)
                    writer.add_message(channels[ckey], message.log_time, message.data,
                                       message.publish_time, message.sequence)
                    written += 1
        writer.finish()  # type: ignore[no-untyped-call]
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="vision-rc log", description=describe(__doc__))
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("recover", help="salvage an unfinished MCAP into a finished one")
    rec.add_argument("src", type=Path, help="the unfinished or damaged MCAP log")
    rec.add_argument("dst", type=Path, help="where to write the recovered log (not SRC)")
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.src.resolve() == args.dst.resolve():
        print("vision-rc log recover: OUT must differ from IN", file=sys.stderr)
        return 2
    if not args.src.is_file():
        print(f"vision-rc log recover: {args.src} does not exist", file=sys.stderr)
        return 2
    stats = recover(args.src, args.dst)
    state = "the file was complete" if stats.complete else f"stopped at: {stats.stopped}"
    print(f"recovered {stats.messages} messages from {stats.chunks} chunks "
          f"({stats.bad_chunks} damaged chunks skipped; {state}) -> {args.dst}")
    return 0 if stats.messages or stats.complete else 1


if __name__ == "__main__":
    raise SystemExit(main())
