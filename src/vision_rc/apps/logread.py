"""The messages of chosen topics of a finished MCAP log, fast, and every topic's count.

``vision-rc report`` (and launch after a run) needs four small topics of a log whose
bytes are nearly all camera images. The mcap reader's ``iter_messages`` parses every
record of every chunk in one thread, image payloads included. :func:`read_topics` reads
the same chunks (every chunk holds images, so every chunk is decompressed), but on
:data:`WORKERS` threads a few chunks ahead (zstd and lz4 release the GIL, so the
decompression runs beside the caller's decoding), walks each chunk's records by their
headers and copies out only the messages of the chosen topics. It yields them in the
order ``iter_messages()`` does (log time, then position in the file) and counts every
topic's messages as that iteration would.

A log without a summary or chunk indexes (the reader's own linear fallback) is read
with ``iter_messages`` itself. Damage raises what the mcap reader raises
(:class:`~mcap.exceptions.McapError`, a decompressor's error), so callers handle both
paths alike.
"""

from __future__ import annotations

import os
import struct
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import IO, Any, TypeVar

from mcap.exceptions import EndOfFile, McapError, UnsupportedCompressionError
from mcap.opcode import Opcode
from mcap.records import ChunkIndex

__all__ = ["WORKERS", "TopicMessage", "read_topics"]

#: decompression threads (and chunks in flight: twice as many)
WORKERS = 2

_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len
_U64 = struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time

T = TypeVar("T")


@dataclass(frozen=True)
class TopicMessage:
    """One message of a chosen topic: its topic (as the file names it), log time, bytes."""

    topic: str
    log_time: int
    data: bytes


def read_topics(stream: IO[bytes], reader: Any, wanted: Callable[[str], bool],
                on_message: Callable[[TopicMessage], T]
                ) -> tuple[dict[str, int], list[tuple[TopicMessage, T]]]:
    """``(every topic's message count, [(message, on_message(message)), ...])`` for the
    messages of the topics ``wanted`` says yes to (it is given each channel's MCAP
    topic), the list in the order of ``reader.iter_messages()``.

    ``reader`` is the mcap ``SeekingReader`` over ``stream``. ``on_message`` (a decoder)
    is called once per message as its chunk arrives, so the decoding overlaps the
    decompression of the next chunks; only the list is in log-time order.
    """
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes:
        return _linear(reader, wanted, on_message)
    channels = {cid: ch.topic for cid, ch in summary.channels.items()}
    counts: dict[str, int] = {}
    keyed: list[tuple[tuple[int, int, int], TopicMessage, T]] = []
    for index, found, chunk_counts in _chunks(stream, summary.chunk_indexes, channels, wanted):
        for cid, k in chunk_counts.items():
            topic = channels[cid]  # KeyError: a channel the summary does not hold
            counts[topic] = counts.get(topic, 0) + k
        for pos, message in found:
            keyed.append(((message.log_time, index.chunk_start_offset, pos), message,
                          on_message(message)))
    keyed.sort(key=lambda item: item[0])
    return counts, [(message, result) for _, message, result in keyed]


def _linear(reader: Any, wanted: Callable[[str], bool], on_message: Callable[[TopicMessage], T]
            ) -> tuple[dict[str, int], list[tuple[TopicMessage, T]]]:
    counts: dict[str, int] = {}
    out: list[tuple[TopicMessage, T]] = []
    for _schema, channel, record in reader.iter_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if wanted(channel.topic):
            message = TopicMessage(channel.topic, record.log_time, bytes(record.data))
            out.append((message, on_message(message)))
    return counts, out


def _chunks(stream: IO[bytes], indexes: Iterable[ChunkIndex], channels: dict[int, str],
            wanted: Callable[[str], bool]
            ) -> Iterator[tuple[ChunkIndex, list[tuple[int, TopicMessage]], dict[int, int]]]:
    """Per chunk (in file order): its index, the wanted messages (position, message) and
    the message count per channel id; read and decompressed on worker threads."""
    fd = stream.fileno()
    wanted_ids = {cid for cid, topic in channels.items() if wanted(topic)}
    todo = iter(sorted(indexes, key=lambda ci: ci.chunk_start_offset))
    with ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="mcap-chunk") as pool:
        pending: deque[tuple[ChunkIndex, Future[Any]]] = deque()

        def submit() -> None:
            nxt = next(todo, None)
            if nxt is not None:
                pending.append((nxt, pool.submit(_read_chunk, fd, nxt, channels, wanted_ids)))

        for _ in range(2 * WORKERS):
            submit()
        while pending:
            index, future = pending.popleft()
            found, chunk_counts = future.result()
            submit()
            yield index, found, chunk_counts


def _read_chunk(fd: int, index: ChunkIndex, channels: dict[int, str], wanted_ids: set[int]
                ) -> tuple[list[tuple[int, TopicMessage]], dict[int, int]]:
    raw = os.pread(fd, index.chunk_length, index.chunk_start_offset)
    if len(raw) < index.chunk_length:
        raise EndOfFile()
    opcode, _length = _RECORD_HEAD.unpack_from(raw, 0)
    if opcode != Opcode.CHUNK:
        raise McapError(f"expected a chunk at byte {index.chunk_start_offset}, found opcode "
                        f"{opcode:#x}")
    _start, _end, size, _crc, name_len = _CHUNK_HEAD.unpack_from(raw, 9)
    at = 9 + _CHUNK_HEAD.size
    compression = raw[at:at + name_len].decode()
    at += name_len
    (data_len,) = _U64.unpack_from(raw, at)
    at += 8
    if at + data_len > len(raw):
        raise EndOfFile()
    data = _decompress(compression, raw[at:at + data_len], size)
    return _walk(data, channels, wanted_ids)


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    # as mcap.stream_reader.get_chunk_data_stream
    if compression == "zstd":
        import zstandard

        out: bytes = zstandard.decompress(data, size)
        return out
    if compression == "lz4":
        import lz4.frame

        out = lz4.frame.decompress(data)
        return out
    if compression == "":
        return data
    raise UnsupportedCompressionError(compression)


def _walk(data: bytes, channels: dict[int, str], wanted_ids: set[int]
          ) -> tuple[list[tuple[int, TopicMessage]], dict[int, int]]:
    """The records of one decompressed chunk, by their headers (as
    ``mcap.stream_reader.breakup_chunk``, which keeps channels and schemas too)."""
    found: list[tuple[int, TopicMessage]] = []
    counts: dict[int, int] = {}
    view = memoryview(data)
    end = len(data)
    pos = 0
    while pos < end:
        if pos + 9 > end:
            raise EndOfFile()
        opcode, length = _RECORD_HEAD.unpack_from(view, pos)
        body = pos + 9
        if body + length > end:
            raise EndOfFile()
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEAD.size:
                raise EndOfFile()
            cid, _seq, log_time, _publish = _MESSAGE_HEAD.unpack_from(view, body)
            counts[cid] = counts.get(cid, 0) + 1
            if cid in wanted_ids:
                payload = bytes(view[body + _MESSAGE_HEAD.size:body + length])
                found.append((pos, TopicMessage(channels[cid], log_time, payload)))
        pos = body + length
    return found, counts
