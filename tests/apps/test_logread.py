"""``apps.logread``: the chosen topics of a log, as the mcap reader gives them, faster."""

from __future__ import annotations

from pathlib import Path

import pytest
import zstandard
from mcap.reader import make_reader
from mcap.writer import Writer

from vision_rc.apps.logread import LogTail, TopicMessage, read_topics
from vision_rc.services.recorder import McapRecorder
from vision_rc.wire.messages import TOPICS

LOG = Path(__file__).parents[1] / "data" / "cell_n12.mcap"
CHOSEN = {"/truth/error", "/tracker/error", "/truth/marker_pose", "/scene"}


def _chosen(topic: str) -> bool:
    return topic in CHOSEN


def _by_the_reader(path: Path) -> tuple[dict[str, int], list[tuple[str, int, bytes]]]:
    counts: dict[str, int] = {}
    out = []
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic in CHOSEN:
                out.append((channel.topic, message.log_time, bytes(message.data)))
    return counts, out


def _by_logread(path: Path) -> tuple[dict[str, int], list[tuple[str, int, bytes]]]:
    with open(path, "rb") as f:
        counts, found = read_topics(f, make_reader(f), _chosen, lambda m: m.topic)
    assert all(m.topic == topic for m, topic in found)  # each message with its own result
    return counts, [(m.topic, m.log_time, m.data) for m, _ in found]


def _copy(src: Path, dst: Path, compression: str, chunk_size: int = 1 << 20) -> None:
    """The messages of ``src`` re-recorded by the recorder with ``compression``; the log
    times reversed in pairs, so the file is not in log-time order."""
    names = {t.mcap_topic: name for name, t in TOPICS.items()}
    with open(src, "rb") as f:
        items = [(names[c.topic], bytes(m.data), m.log_time)
                 for _s, c, m in make_reader(f).iter_messages(log_time_order=False)]
    for k in range(0, len(items) - 1, 2):
        (a, pa, ta), (b, pb, tb) = items[k], items[k + 1]
        items[k], items[k + 1] = (a, pa, tb), (b, pb, ta)
    with open(dst, "wb") as out:
        rec = McapRecorder(out, compression=compression, chunk_size=chunk_size)
        for item in items:
            rec.write(*item)
        rec.finish()


def test_the_chosen_topics_come_in_the_readers_order_and_every_topic_is_counted() -> None:
    counts, messages = _by_logread(LOG)
    assert (counts, messages) == _by_the_reader(LOG)
    assert {topic for topic, _, _ in messages} == CHOSEN


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_every_compression_and_an_unordered_log_read_as_the_reader_reads_them(
        tmp_path: Path, compression: str) -> None:
    path = tmp_path / "copy.mcap"
    _copy(LOG, path, compression, chunk_size=4096)  # many chunks, overlapping in time
    assert _by_logread(path) == _by_the_reader(path)


def test_a_log_without_chunk_indexes_is_read_linearly(tmp_path: Path) -> None:
    path = tmp_path / "flat.mcap"
    with open(path, "wb") as f:
        writer = Writer(f, use_chunking=False)
        writer.start()
        channel = writer.register_channel("/truth/error", "protobuf", 0)
        other = writer.register_channel("/camera/rgb", "protobuf", 0)
        for k in range(5):
            writer.add_message(channel, log_time=10 - k, data=bytes([k]), publish_time=0)
            writer.add_message(other, log_time=k, data=b"image", publish_time=0)
        writer.finish()  # type: ignore[no-untyped-call]
    with open(path, "rb") as f:
        counts, found = read_topics(f, make_reader(f), _chosen, lambda m: m.log_time)
    assert counts == {"/truth/error": 5, "/camera/rgb": 5}
    assert [m.data for m, _ in found] == [bytes([k]) for k in reversed(range(5))]  # log time
    assert all(isinstance(m, TopicMessage) and m.log_time == t for m, t in found)
    assert _by_logread(path) == _by_the_reader(path)


def test_a_damaged_chunk_raises_what_the_reader_raises(tmp_path: Path) -> None:
    path = tmp_path / "damaged.mcap"
    data = bytearray(LOG.read_bytes())
    with open(LOG, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    index = summary.chunk_indexes[1]
    middle = index.chunk_start_offset + index.chunk_length // 2
    data[middle:middle + 64] = bytes(64)  # zeros inside the compressed data
    path.write_bytes(bytes(data))
    with pytest.raises(zstandard.ZstdError):
        _by_the_reader(path)
    with pytest.raises(zstandard.ZstdError), open(path, "rb") as f:
        read_topics(f, make_reader(f), _chosen, lambda m: None)


def _grow(src: Path, dst: Path, tail: LogTail, step: int) -> None:
    """``src`` written to ``dst`` ``step`` bytes at a time, the tail polled after each."""
    data = src.read_bytes()
    with open(dst, "wb") as f:
        for at in range(0, len(data), step):
            f.write(data[at:at + step])
            f.flush()
            tail.poll()


def test_a_log_followed_while_it_is_written_reads_the_same_without_reading_it_again(
        tmp_path: Path) -> None:
    path = tmp_path / "growing.mcap"
    _copy(LOG, tmp_path / "copy.mcap", "zstd", chunk_size=4096)
    seen: list[str] = []
    tail = LogTail(path, _chosen, lambda m: seen.append(m.topic) or m.topic)
    tail.poll()  # before the file exists: nothing
    _grow(tmp_path / "copy.mcap", path, tail, step=1000)  # records cut anywhere
    assert tail.stopped == "the file is finished"
    followed = len(seen)
    assert followed > 0
    with open(path, "rb") as f:
        done = tail.done(f)
        counts, found = read_topics(f, make_reader(f), _chosen, lambda m: seen.append(m.topic)
                                    or m.topic, done)
    assert len(seen) == followed  # nothing decoded twice
    assert (counts, [(m.topic, m.log_time, m.data) for m, _ in found]) == _by_the_reader(path)


def test_a_replaced_or_unreadable_log_is_read_whole_at_the_end(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    tail = LogTail(path, _chosen, lambda m: m.topic)
    with open(LOG, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    cut = summary.chunk_indexes[len(summary.chunk_indexes) // 2].chunk_start_offset + 100
    path.write_bytes(LOG.read_bytes()[:cut])  # a recorder that crashed on the way
    assert tail.poll() > 0
    path.unlink()
    _copy(LOG, path, "lz4", chunk_size=4096)  # a salvaged log in its place: another file
    tail.poll()
    with open(path, "rb") as f:
        counts, found = read_topics(f, make_reader(f), _chosen, lambda m: m.topic,
                                    tail.done(f))
    assert (counts, [(m.topic, m.log_time, m.data) for m, _ in found]) == _by_the_reader(path)
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"\x89MCAP0\r\n" + b"\x06" + (64).to_bytes(8, "little") + b"\xff" * 64)
    broken = LogTail(garbage, _chosen, lambda m: m.topic)
    assert broken.poll() == 0 and broken.stopped is not None  # said, not raised
