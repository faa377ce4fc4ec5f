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

:class:`LogTail` does the same for a log another process is still writing (launch follows
the recorder's file while the cell runs): every chunk completed so far, read once; the
read at the end takes those chunks from it (same file, same offset and length: the file
is only appended to) and reads only the rest.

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
from pathlib import Path
from typing import IO, Any, TypeVar

from mcap.exceptions import EndOfFile, McapError, UnsupportedCompressionError
from mcap.opcode import Opcode
from mcap.records import ChunkIndex

__all__ = ["WORKERS", "DoneChunk", "LogTail", "TopicMessage", "read_topics"]

#: decompression threads (and chunks in flight: twice as many)
WORKERS = 2

_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len
_U64 = struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHANNEL_HEAD = struct.Struct("<HHI")  # channel id, schema id, topic length
_MAGIC_SIZE = 8

T = TypeVar("T")


@dataclass(frozen=True)
class TopicMessage:
    """One message of a chosen topic: its topic (as the file names it), log time, bytes."""

    topic: str
    log_time: int
    data: bytes


#: a chunk read already: (its record's first bytes -- opcode, length, time range, size,
#: CRC --, [(position in the chunk, message, on_message(message)), ...], message count
#: per channel id)
DoneChunk = tuple[bytes, list[tuple[int, TopicMessage, Any]], dict[int, int]]
#: how much of a chunk record :data:`DoneChunk` keeps, to know it again
_HEAD_SIZE = 9 + _CHUNK_HEAD.size


def read_topics(stream: IO[bytes], reader: Any, wanted: Callable[[str], bool],
                on_message: Callable[[TopicMessage], T],
                done: dict[int, DoneChunk] | None = None
                ) -> tuple[dict[str, int], list[tuple[TopicMessage, T]]]:
    """``(every topic's message count, [(message, on_message(message)), ...])`` for the
    messages of the topics ``wanted`` says yes to (it is given each channel's MCAP
    topic), the list in the order of ``reader.iter_messages()``.

    ``reader`` is the mcap ``SeekingReader`` over ``stream``. ``on_message`` (a decoder)
    is called once per message as its chunk arrives, so the decoding overlaps the
    decompression of the next chunks; only the list is in log-time order. ``done``: the
    chunks of this very file read already, by offset (:meth:`LogTail.done`), with the
    results ``on_message`` gave.
    """
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes:
        return _linear(reader, wanted, on_message)
    channels = {cid: ch.topic for cid, ch in summary.channels.items()}
    counts: dict[str, int] = {}
    keyed: list[tuple[tuple[int, int, int], TopicMessage, T]] = []

    def count(chunk_counts: dict[int, int]) -> None:
        for cid, k in chunk_counts.items():
            topic = channels[cid]  # KeyError: a channel the summary does not hold
            counts[topic] = counts.get(topic, 0) + k

    done = done or {}
    todo = []
    fd = stream.fileno()
    for index in summary.chunk_indexes:
        had = done.get(index.chunk_start_offset)
        if had is None or os.pread(fd, _HEAD_SIZE, index.chunk_start_offset) != had[0]:
            todo.append(index)  # not read, or not this chunk: another file in its place
            continue
        _, found_done, chunk_counts = had
        count(chunk_counts)
        keyed += [((m.log_time, index.chunk_start_offset, pos), m, result)
                  for pos, m, result in found_done]
    for index, found, chunk_counts in _chunks(stream, todo, channels, wanted):
        count(chunk_counts)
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
                pending.append((nxt, pool.submit(_read_chunk, fd, nxt.chunk_start_offset,
                                                 nxt.chunk_length, channels, wanted_ids)))

        for _ in range(2 * WORKERS):
            submit()
        while pending:
            index, future = pending.popleft()
            found, chunk_counts = future.result()
            submit()
            yield index, found, chunk_counts


def _read_chunk(fd: int, offset: int, length: int, channels: dict[int, str],
                wanted_ids: set[int], learn: Callable[[int, str], None] | None = None
                ) -> tuple[list[tuple[int, TopicMessage]], dict[int, int]]:
    raw = os.pread(fd, length, offset)
    if len(raw) < length:
        raise EndOfFile()
    opcode, _length = _RECORD_HEAD.unpack_from(raw, 0)
    if opcode != Opcode.CHUNK:
        raise McapError(f"expected a chunk at byte {offset}, found opcode {opcode:#x}")
    _start, _end, size, _crc, name_len = _CHUNK_HEAD.unpack_from(raw, 9)
    at = 9 + _CHUNK_HEAD.size
    compression = raw[at:at + name_len].decode()
    at += name_len
    (data_len,) = _U64.unpack_from(raw, at)
    at += 8
    if at + data_len > len(raw):
        raise EndOfFile()
    data = _decompress(compression, raw[at:at + data_len], size)
    return _walk(data, channels, wanted_ids, learn)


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


def _walk(data: bytes, channels: dict[int, str], wanted_ids: set[int],
          learn: Callable[[int, str], None] | None = None
          ) -> tuple[list[tuple[int, TopicMessage]], dict[int, int]]:
    """The records of one decompressed chunk, by their headers (as
    ``mcap.stream_reader.breakup_chunk``, which keeps channels and schemas too);
    ``learn(id, topic)`` is told every channel record (a log without its summary yet)."""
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
        if opcode == Opcode.CHANNEL and learn is not None:
            cid, _schema, topic_len = _CHANNEL_HEAD.unpack_from(view, body)
            start = body + _CHANNEL_HEAD.size
            learn(cid, bytes(view[start:start + topic_len]).decode())
        elif opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEAD.size:
                raise EndOfFile()
            cid, _seq, log_time, _publish = _MESSAGE_HEAD.unpack_from(view, body)
            counts[cid] = counts.get(cid, 0) + 1
            if cid in wanted_ids:
                payload = bytes(view[body + _MESSAGE_HEAD.size:body + length])
                found.append((pos, TopicMessage(channels[cid], log_time, payload)))
        pos = body + length
    return found, counts


class LogTail:
    """The chunks of an MCAP file that another process is still writing, read as they
    are completed (:meth:`poll`), the messages of the ``wanted`` topics passed through
    ``on_message`` there and then.

    :meth:`done` hands them to :func:`read_topics` for the same file once it is
    finished; a chunk is taken from it only where the file holds that very chunk record
    (its header, times and CRC compared), so a file put in its place is read whole.
    Anything unexpected (the file replaced, a record it cannot parse) ends the following
    quietly: what was read stays valid, the rest is read at the end.
    """

    def __init__(self, path: Path, wanted: Callable[[str], bool],
                 on_message: Callable[[TopicMessage], Any]) -> None:
        self.path = Path(path)
        self._wanted = wanted
        self._on_message = on_message
        self._channels: dict[int, str] = {}
        self._wanted_ids: set[int] = set()
        self._done: dict[int, DoneChunk] = {}
        self._inode: int | None = None
        self._pos = _MAGIC_SIZE
        #: why the following ended early (None: it did not)
        self.stopped: str | None = None

    def _learn(self, cid: int, topic: str) -> None:
        self._channels[cid] = topic
        if self._wanted(topic):
            self._wanted_ids.add(cid)

    def poll(self) -> int:
        """Read every chunk completed since the last call; how many."""
        if self.stopped is not None:
            return 0
        before = len(self._done)
        try:
            with open(self.path, "rb") as f:
                self._read_new(f)
        except FileNotFoundError:
            pass  # not created yet
        except Exception as exc:  # never fails the run: the rest is read at the end
            self.stopped = f"{type(exc).__name__}: {exc}"
        return len(self._done) - before

    def _read_new(self, f: IO[bytes]) -> None:
        fd = f.fileno()
        st = os.fstat(fd)
        if self._inode is None:
            self._inode = st.st_ino
        elif st.st_ino != self._inode:
            self.stopped = "the file was replaced"
            return
        while self._pos + 9 <= st.st_size:
            opcode, length = _RECORD_HEAD.unpack(os.pread(fd, 9, self._pos))
            end = self._pos + 9 + length
            if end > st.st_size:
                return  # not complete yet
            if opcode == Opcode.CHUNK:
                found, counts = _read_chunk(fd, self._pos, 9 + length, self._channels,
                                            self._wanted_ids, self._learn)
                self._done[self._pos] = (os.pread(fd, _HEAD_SIZE, self._pos), [
                    (pos, message, self._on_message(message)) for pos, message in found],
                    counts)
            elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
                self.stopped = "the file is finished"
                return
            self._pos = end

    def done(self, stream: IO[bytes]) -> dict[int, DoneChunk]:
        """The chunks read, for :func:`read_topics` on ``stream`` (which takes only those
        it finds at their offsets in ``stream``, byte for byte) -- none if ``stream`` is
        not the file followed (a salvaged log replaces it)."""
        if self._inode is None or os.fstat(stream.fileno()).st_ino != self._inode:
            return {}
        return dict(self._done)
